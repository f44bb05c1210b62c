// The streaming operator client: runs sessions with a remote_server and reconnects with backoff.
//
// Layout (operator_client/src/net/):
//   transport.hpp       one byte stream (plain TCP today; the seam where TLS goes)
//   connection.*        a session's sockets: connect, handshake, read messages, the control write queue
//   frame_assembly.*    region chunks → parallel decoding → SyncBuffer → whole frames
//   run_stats.*         the JSON statistics lines and the run's summary
//   task_scorer.*       the score of a scripted teleoperation run
//   frame_dump.*        PCD/PLY dumps of released frames, on their own thread
//   client.cpp          this file: the session on top of a Connection (gaze, clock pings, robot
//                       commands out; manifests, pongs, robot states in), the output of each frame
// Every source and output is made before the first connection (a bad one is an InputError from
// the constructor), except the scripted gaze, which needs the Welcome's scene box and cannot fail.
// One io thread runs everything but the decoders and the dump writer; an exception escaping a
// coroutine ends the run and is rethrown by run().
#include "fovea/client/net/client.hpp"

#include <spdlog/fmt/ranges.h>
#include <spdlog/spdlog.h>

#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio.hpp>
#include <boost/asio/co_spawn.hpp>
#include <chrono>
#include <mutex>

#include "connection.hpp"
#include "fovea/client/progress.hpp"
#include "fovea/client/teleop/controller.hpp"
#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/client/teleop/udp_controller.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/protocol/clock_offset.hpp"
#include "fovea/common/protocol/dispersion.hpp"
#include "frame_assembly.hpp"
#include "frame_dump.hpp"
#include "run_stats.hpp"
#include "task_scorer.hpp"

namespace fovea::client {

namespace asio = boost::asio;
using namespace fovea::protocol;
using asio::awaitable;
using asio::use_awaitable;
using net::Connection;

namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

/// Monotonic, for intervals measured on this machine only (the dispersion measure).
std::int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

/// A problem retrying cannot fix (version, key, profile): the run ends with it.
struct Fatal : std::runtime_error {
  using std::runtime_error::runtime_error;
};

awaitable<void> sleep_until(asio::steady_timer& t, std::chrono::steady_clock::time_point when) {
  t.expires_at(when);
  boost::system::error_code ec;
  co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
}

}  // namespace

struct Client::Impl : std::enable_shared_from_this<Client::Impl> {
  ClientConfig cfg;
  Key key;
  std::shared_ptr<const ::fovea::net::TlsContext> tls;  ///< every socket's TLS (null: plain TCP)
  std::unique_ptr<GazeSource> gaze;
  asio::io_context ioc;
  asio::signal_set signals{ioc};
  asio::steady_timer backoff_timer{ioc};
  asio::steady_timer duration_timer{ioc};
  net::RunStats stats;
  net::FrameAssembly assembly;
  std::unique_ptr<net::FrameDumper> dumper;
  std::shared_ptr<Connection> conn;
  std::uint64_t socket_bytes_before = 0;  ///< of the connections before the current one
  bool stopping = false;
  std::exception_ptr error;  ///< what escaped a coroutine, rethrown by run()

  // This session's view of the server.
  std::string profile;
  std::vector<RegionSummary> last_regions;
  Samples feedback_m2p;  ///< motion-to-photon since the last rate feedback
  protocol::DispersionMeter dispersion;  ///< the frames' arrival rate, for the rate feedback
  ClockOffsetEstimator clock;  ///< operator − server, from this session's ping round trips
  std::optional<robot::RobotState> robot_state;

  mutable std::mutex profile_mutex;
  std::string wanted_profile;
  bool profile_dirty = false;
  std::vector<std::string> server_profiles;  ///< under profile_mutex

  std::uint64_t gaze_seq = 0;
  std::array<std::pair<std::uint64_t, std::int64_t>, 4096> gaze_sent{};  // seq → send time, ring
  std::array<Gaze, 4096> gaze_samples{};                                  // seq → the sample, same ring
  std::function<void(const FrameOut&)> on_frame;

  // Robot teleoperation (when cfg.controller is set).
  std::unique_ptr<teleop::ControllerSource> controller;
  teleop::TraceControllerSource* trace = nullptr;  // = controller when it is a trace
  std::unique_ptr<teleop::Teleoperator> teleoperator;
  std::unique_ptr<net::TaskScorer> scorer;
  std::uint64_t last_acked_command = 0;

  Impl(ClientConfig c, std::unique_ptr<GazeSource> g)
      : cfg(std::move(c)),
        gaze(std::move(g)),
        stats(cfg),
        assembly(ioc, cfg.decode_threads, SyncConfig{cfg.sync_deadline_ms, 16}) {
    if (!cfg.auth_key_file.empty()) key = load_key_file(cfg.auth_key_file);
    if (cfg.tls.enabled()) {
      tls = ::fovea::net::TlsContext::make(cfg.tls, ::fovea::net::TlsSide::client);
      spdlog::info("tls: {}", tls->describe());
    }
    wanted_profile = cfg.profile;
    if (!gaze && !gaze_needs_scene(cfg.gaze)) {
      gaze = make_gaze_source(cfg.gaze, {});
      spdlog::info("gaze source: {}", gaze->describe());
    }
    if (!cfg.dump_pcd_dir.empty())
      dumper = std::make_unique<net::FrameDumper>(cfg.dump_pcd_dir, cfg.dump_format, cfg.dump_every, "output.dump_pcd_dir");
    if (!cfg.controller.empty()) make_teleop();
    assembly.on_region = [this](const DecodedRegion& r) { stats.sum.decode_ms.add(r.decode_ms); };
    assembly.on_frame = [this](const AssembledFrame& f) { on_released(f); };
  }

  void make_teleop() {
    teleop::TeleopConfig tc;
    tc.command_rate_hz = cfg.command_rate_hz;
    tc.motion_scale = cfg.motion_scale;
    teleoperator = std::make_unique<teleop::Teleoperator>(tc);
    if (cfg.controller.rfind("trace:", 0) == 0) {
      // Trace time 0 is set when the first connection is welcomed (see session).
      auto t = std::make_unique<teleop::TraceControllerSource>(teleop::load_controller_trace(cfg.controller.substr(6)), 0);
      trace = t.get();
      controller = std::move(t);
    } else if (cfg.controller.rfind("udp:", 0) == 0) {
      int port = 0;
      try {
        std::size_t used = 0;
        port = std::stoi(cfg.controller.substr(4), &used);
        if (used != cfg.controller.size() - 4) port = 0;
      } catch (const std::exception&) {
      }
      if (port < 1 || port > 65535) throw_input_error("teleop.controller", "bad UDP port in '" + cfg.controller + "' (1-65535)");
      controller = std::make_unique<teleop::UdpControllerReceiver>(ioc, "127.0.0.1", static_cast<std::uint16_t>(port), now_ns);
    } else {
      throw_input_error("teleop.controller", "unknown controller '" + cfg.controller + "' (trace:FILE, udp:PORT)");
    }
    scorer = std::make_unique<net::TaskScorer>(cfg.teleop_targets.empty() ? std::vector<teleop::TaskTarget>{}
                                                                          : teleop::load_task_targets(cfg.teleop_targets));
  }

  /// A connection problem: warned, and kept as the run's last one (why a run got no frame).
  void problem(const std::string& what) {
    spdlog::warn("{}", what);
    stats.sum.last_problem = what;
  }

  awaitable<void> main_loop() {
    auto self = shared_from_this();
    double backoff = cfg.reconnect_initial_s;
    while (!stopping) {
      bool welcomed = false;
      try {
        co_await session(welcomed);
      } catch (const Fatal& e) {
        stats.sum.fatal_error = e.what();
        spdlog::error("{}", e.what());
        break;
      }
      if (stopping) break;
      if (welcomed) backoff = cfg.reconnect_initial_s;
      spdlog::info("reconnecting in {:.1f} s", backoff);
      co_await sleep_until(backoff_timer, std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int>(backoff * 1000)));
      backoff = std::min(backoff * 2, cfg.reconnect_max_s);
    }
    finish();
  }

  awaitable<void> session(bool& welcomed) {
    auto self = shared_from_this();
    if (conn) socket_bytes_before += conn->socket_bytes();
    auto c = conn = std::make_shared<Connection>(ioc, cfg, key, tls);
    c->on_problem = [this](const std::string& what) { problem(what); };
    std::string requested;
    {
      std::lock_guard lk(profile_mutex);
      requested = wanted_profile;
      profile_dirty = false;
    }
    net::OpenResult opened = co_await c->open(requested);
    if (opened.kind == net::OpenResult::Kind::fatal) {
      c->close();
      throw Fatal(opened.what);
    }
    if (opened.kind == net::OpenResult::Kind::problem) {
      problem(opened.what);
      co_return;
    }
    const Welcome& w = opened.welcome;
    welcomed = true;
    ++stats.sum.connects;
    new_session();
    profile = w.profile;
    spdlog::info("connected to '{}' at {}: session {}, profile {}, {} region streams", w.server_name, cfg.server,
                 w.session_id, w.profile, w.region_ports.size());
    if (!w.profiles.empty()) spdlog::info("server profiles: {}", fmt::join(w.profiles, " "));
    {
      std::lock_guard lk(profile_mutex);
      server_profiles = w.profiles;
    }
    if (!gaze) {
      ScriptedGazeConfig sc;
      sc.scene.min_m = {w.scene_min_m[0], w.scene_min_m[1], w.scene_min_m[2]};
      sc.scene.max_m = {w.scene_max_m[0], w.scene_max_m[1], w.scene_max_m[2]};
      sc.seed = cfg.gaze_seed;
      gaze = make_gaze_source(cfg.gaze, sc);
      spdlog::info("gaze source: {}", gaze->describe());
    }
    for (std::size_t k = 0; k < c->region_streams(); ++k) spawn(region_reader(c, k));
    if (teleoperator) {
      c->send(RobotControl{true});
      if (trace && !scorer->started_ns()) {
        scorer->start(now_ns());
        *trace = teleop::TraceControllerSource(trace->trace(), scorer->started_ns());
      }
      spawn(command_loop(c));
    }
    spawn(gaze_loop(c));
    spawn(ping_loop(c));
    spawn(feedback_loop(c));
    spawn(poll_loop(c));
    if (c->has_probe()) spawn(probe_reader(c));

    while (c->alive()) {
      ReadResult r = co_await c->read_control();
      if (!r.ok()) {
        if (c->alive() && !stopping) spdlog::warn("control session ended: {}", r.error());
        break;
      }
      stats.add_bytes(r.bytes);
      const Message& m = std::get<Message>(r.value);
      if (const auto* fm = std::get_if<FrameManifest>(&m)) {
        if (c == conn) dispersion.on_manifest(fm->frame_id, steady_ns());
        profile = fm->profile;
        last_regions = fm->regions;
        stats.manifest(*fm);
      } else if (const auto* pong = std::get_if<ClockPong>(&m)) {
        clock.add_round_trip(pong->t1_ns, pong->t2_ns, pong->t3_ns, now_ns());
        stats.sum.clock_offset_ns = clock.offset_ns();
      } else if (const auto* st = std::get_if<RobotStateMsg>(&m)) {
        on_robot_state(*st);
      } else if (const auto* e = std::get_if<Error>(&m)) {
        spdlog::warn("server: {}", e->reason);
      } else if (const auto* g = std::get_if<Goodbye>(&m)) {
        spdlog::info("server said goodbye: {}", g->reason);
        break;
      } else if (const auto* s = std::get_if<Statistics>(&m)) {
        stats.server_statistics(s->json);
      }
    }
    c->close();
  }

  /// Runs a coroutine of this session; whatever escapes it ends the run (rethrown by run()).
  void spawn(awaitable<void> a) {
    asio::co_spawn(ioc, std::move(a), [self = shared_from_this()](std::exception_ptr e) {
      if (e) self->fail(e);
    });
  }
  void fail(std::exception_ptr e) {
    if (!error) error = e;
    stopping = true;
    if (conn) conn->close();
    ioc.stop();
  }

  awaitable<void> region_reader(std::shared_ptr<Connection> c, std::size_t k) {
    auto self = shared_from_this();
    while (c->alive()) {
      ReadResult r = co_await c->read_region(k);
      if (!r.ok()) {
        if (c->alive() && !stopping) {
          spdlog::warn("region stream {}: {}", k, r.error());
          c->close();  // a broken region stream ends the session; the client reconnects
        }
        co_return;
      }
      Message& msg = std::get<Message>(r.value);
      if (const auto* u = std::get_if<RegionUnchanged>(&msg)) {
        stats.add_bytes(r.bytes);
        if (c == conn) dispersion.on_message(u->frame_id, r.bytes, steady_ns());
        if (c == conn) assembly.add_unchanged(*u);
        continue;
      }
      auto* chunk = std::get_if<RegionChunk>(&msg);
      if (!chunk) continue;
      stats.add_bytes(r.bytes);
      if (c == conn) dispersion.on_message(chunk->frame_id, r.bytes, steady_ns());
      if (c == conn) assembly.add_chunk(std::move(*chunk), r.bytes);
    }
  }

  /// The probe stream: each padding train's measure goes back at once. Its end (a server without
  /// the probe refuses it) does not end the session.
  awaitable<void> probe_reader(std::shared_ptr<Connection> c) {
    auto self = shared_from_this();
    while (c->alive()) {
      net::ProbeRead r = co_await c->read_probe();
      if (!r.error.empty()) {
        if (c->alive() && !stopping) spdlog::info("probe stream: {}; streaming on without the capacity probe", r.error);
        co_return;
      }
      stats.probe(r.measure ? static_cast<double>(r.measure->bytes) / (static_cast<double>(r.measure->span_ns) * 1e-9) : 0.0);
      if (r.measure && c == conn) c->send(ProbeReport{r.padding->probe_id, static_cast<std::uint32_t>(r.measure->bytes), r.measure->span_ns});
    }
  }

  /// A new session's frame ids start again at 1 and its clock may be another: forget what belongs
  /// to the previous one (frames in assembly, the last released id, clock samples, robot state).
  void new_session() {
    assembly.new_session();
    dispersion.reset();
    clock.reset();
    robot_state.reset();
  }

  void on_released(const AssembledFrame& f) {
    const std::int64_t ready = now_ns();
    FrameOut out;
    out.frame = &f;
    out.profile = profile;
    out.robot = robot_state;
    const auto& sent = gaze_sent[f.gaze_sequence % gaze_sent.size()];
    const bool known = sent.first == f.gaze_sequence && f.gaze_sequence;
    out.motion_to_photon_ms = known ? (ready - sent.second) / 1e6 : std::nan("");
    if (known) out.gaze = gaze_samples[f.gaze_sequence % gaze_samples.size()];
    out.capture_to_ready_ms = (ready - clock.to_operator(f.capture_time_ns)) / 1e6;
    double decode_ms = 0;  // CPU time of this frame's regions (decoded in parallel)
    for (const auto& reg : f.regions) {
      if (!reg) continue;
      if (reg->frame_id == f.frame_id) decode_ms += reg->decode_ms;
      out.points += reg->points.size();
    }
    stats.frame(out, decode_ms, f.complete);
    feedback_m2p.add(out.motion_to_photon_ms);
    if (cfg.max_frames && stats.sum.frames == cfg.max_frames) asio::post(ioc, [self = shared_from_this()] { self->request_stop(); });
    // The output stage (handoff, viewer, bridge) converts to its own frame, and says how long Eq. 3 took.
    if (on_frame) on_frame(out);
    if (dumper) dumper->offer(f);
  }

  awaitable<void> gaze_loop(std::shared_ptr<Connection> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / gaze->rate_hz()));
    const auto start = stats.start;
    auto next = std::chrono::steady_clock::now();
    while (c->alive()) {
      {
        std::lock_guard lk(profile_mutex);
        if (profile_dirty) {
          c->send(ProfileSwitch{wanted_profile});
          profile_dirty = false;
        }
      }
      const double ts = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      if (const auto g = gaze->at(ts)) {
        GazeSample s;
        s.sequence = ++gaze_seq;
        s.operator_time_ns = now_ns();
        s.head_position_cm = {g->head_position_cm.x(), g->head_position_cm.y(), g->head_position_cm.z()};
        s.head_orientation_xyzw = {g->head_orientation.x(), g->head_orientation.y(), g->head_orientation.z(), g->head_orientation.w()};
        s.gaze_direction = {g->direction.x(), g->direction.y(), g->direction.z()};
        gaze_sent[s.sequence % gaze_sent.size()] = {s.sequence, s.operator_time_ns};
        gaze_samples[s.sequence % gaze_samples.size()] = *g;
        c->send(s);
      }
      co_await sleep_until(t, next += period);
    }
  }

  awaitable<void> command_loop(std::shared_ptr<Connection> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / cfg.command_rate_hz));
    auto next = std::chrono::steady_clock::now();
    while (c->alive()) {
      const std::int64_t now = now_ns();
      if (const auto sample = controller->poll(now)) {
        if (sample->engage) scorer->engaged(now);
        teleoperator->on_controller(*sample);
      }
      if (const auto cmd = teleoperator->tick(now)) c->send(*cmd);
      co_await sleep_until(t, next += period);
    }
  }

  void on_robot_state(const robot::RobotState& st) {
    const std::int64_t now = now_ns();
    robot_state = st;
    stats.sum.holding_robot = st.flags & robot::state_flags::kHoldingControl;
    if (!teleoperator) return;
    teleoperator->on_robot_state(st, now);
    // The first state that reflects a new command closes that command's round trip.
    if (st.last_command_sequence > last_acked_command && st.last_command_operator_timestamp_ns > 0) {
      last_acked_command = st.last_command_sequence;
      stats.command_round_trip((now - st.last_command_operator_timestamp_ns) / 1e6);
    }
    scorer->on_state(st, now, stats.sum);
  }

  awaitable<void> ping_loop(std::shared_ptr<Connection> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    while (c->alive()) {
      c->send(ClockPing{now_ns()});
      co_await sleep_until(t, std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int>(cfg.clock_ping_interval_s * 1000)));
    }
  }

  /// Rate control's feedback, five times a second: what arrived and the latency since the last one
  /// (a server without rate control ignores it).
  awaitable<void> feedback_loop(std::shared_ptr<Connection> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    while (c->alive()) {
      co_await sleep_until(t, std::chrono::steady_clock::now() + std::chrono::milliseconds(200));
      if (!c->alive()) break;
      const double p50 = feedback_m2p.empty() ? 0.0 : feedback_m2p.percentile(50);
      feedback_m2p.clear();
      const auto& sync = assembly.counters();
      const double dispersion_Bps = cfg.dispersion_feedback ? dispersion.take_Bps() : 0.0;
      stats.dispersion(dispersion_Bps);
      c->send(RateFeedback{stats.sum.bytes, sync.frames_released, sync.frames_complete, static_cast<float>(p50),
                           static_cast<float>(dispersion_Bps / 1e6)});
    }
  }

  awaitable<void> poll_loop(std::shared_ptr<Connection> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    while (c->alive()) {
      assembly.poll(now_ns());
      co_await sleep_until(t, std::chrono::steady_clock::now() + std::chrono::milliseconds(2));
    }
  }

  awaitable<void> stats_loop() {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    auto last = std::chrono::steady_clock::now();
    while (!stopping) {
      co_await sleep_until(t, std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int>(cfg.stats_interval_s * 1000)));
      if (stopping) break;
      const auto now = std::chrono::steady_clock::now();
      const double dt = std::chrono::duration<double>(now - last).count();
      last = now;
      write_stats(dt, false);
    }
  }

  void write_stats(double dt, bool summary) {
    const std::uint64_t socket_bytes = summary ? socket_bytes_before + (conn ? conn->socket_bytes() : 0) : 0;
    stats.write(dt, summary,
                net::StatsContext{assembly.counters(), assembly.decode_dropped(), conn ? profile : std::string(), last_regions,
                                  clock.offset_ns(), robot_state, teleoperator != nullptr, socket_bytes});
  }

  void request_stop() {
    if (stopping) return;
    stopping = true;
    backoff_timer.cancel();
    duration_timer.cancel();
    if (conn) {
      conn->send(Goodbye{"operator leaving"});
      // Give the goodbye a moment on the wire, then close.
      auto t = std::make_shared<asio::steady_timer>(ioc, std::chrono::milliseconds(50));
      t->async_wait([c = conn, t](boost::system::error_code) { c->close(); });
    }
  }

  void finish() {
    auto& sum = stats.sum;
    sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - stats.start).count();
    sum.sync = assembly.counters();
    sum.gaze_samples = gaze_seq;
    write_stats(sum.seconds, true);
    boost::system::error_code ec;
    signals.cancel(ec);
    ioc.stop();
  }
};

Client::Client(ClientConfig cfg, std::unique_ptr<GazeSource> gaze) : impl_(std::make_shared<Impl>(std::move(cfg), std::move(gaze))) {}

Client::~Client() { impl_->assembly.join(); }

RunSummary Client::run(bool handle_signals) {
  auto impl = impl_;
  impl->stats.start = std::chrono::steady_clock::now();
  if (handle_signals) {
    impl->signals.add(SIGINT);
    impl->signals.add(SIGTERM);
    impl->signals.async_wait([impl](boost::system::error_code ec, int) {
      if (!ec) impl->request_stop();
    });
  }
  if (impl->cfg.duration_s > 0) {
    impl->duration_timer.expires_after(std::chrono::milliseconds(static_cast<std::int64_t>(impl->cfg.duration_s * 1000)));
    impl->duration_timer.async_wait([impl](boost::system::error_code ec) {
      if (!ec) impl->request_stop();
    });
  }
  impl->spawn(impl->main_loop());
  impl->spawn(impl->stats_loop());
  impl->ioc.run();
  impl->assembly.wait();
  if (impl->error) std::rethrow_exception(impl->error);
  return impl->stats.sum;
}

void Client::stop() {
  auto impl = impl_;
  asio::post(impl->ioc, [impl] { impl->request_stop(); });
}

void Client::request_profile(const std::string& name) {
  std::lock_guard lk(impl_->profile_mutex);
  impl_->wanted_profile = name;
  impl_->profile_dirty = true;
}

std::vector<std::string> Client::server_profiles() const {
  std::lock_guard lk(impl_->profile_mutex);
  return impl_->server_profiles;
}

void Client::record_conversion_ms(double ms) { impl_->stats.sum.conversion_ms.add(ms); }

void Client::set_frame_callback(std::function<void(const FrameOut&)> cb) { impl_->on_frame = std::move(cb); }

void Client::set_stats_callback(std::function<void(const std::string&)> cb) { impl_->stats.on_line = std::move(cb); }

}  // namespace fovea::client
