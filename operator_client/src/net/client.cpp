#include "fovea/client/net/client.hpp"

#include <spdlog/spdlog.h>

#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio.hpp>
#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <chrono>
#include <deque>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/protocol/asio_framing.hpp"
#include "fovea/common/protocol/auth.hpp"
#include "fovea/common/protocol/clock_offset.hpp"
#include "fovea/common/protocol/send_queue.hpp"
#include "fovea/common/protocol/socket_counters.hpp"
#include "fovea/common/robot/panda.hpp"
#include "fovea/client/handoff/frame_export.hpp"
#include "fovea/client/progress.hpp"
#include "fovea/client/teleop/controller.hpp"
#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/client/teleop/udp_controller.hpp"

namespace fovea::client {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace fovea::protocol;
using asio::awaitable;
using asio::use_awaitable;

namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

nlohmann::json pct(const Samples& s) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"mean", s.empty() ? nlohmann::json(nullptr) : num(s.mean())},
          {"p50", num(s.percentile(50))},
          {"p95", num(s.percentile(95))},
          {"p99", num(s.percentile(99))}};
}

/// One connection: control socket, region sockets, the control write queue.
struct Conn {
  explicit Conn(asio::io_context& ioc) : control(ioc) {}
  tcp::socket control;
  std::vector<std::unique_ptr<tcp::socket>> streams;
  SendQueue queue;  // the control session's writes (one in flight), the protocol's drop rule
  bool writing = false, alive = true;
  /// Chunks handed to the decoders and not yet back; beyond kMaxDecoding a chunk is dropped
  /// (counted): a stream that outruns the decoders must not queue without bound.
  std::shared_ptr<std::atomic<int>> decoding = std::make_shared<std::atomic<int>>(0);
  static constexpr int kMaxDecoding = 64;
  std::string profile;
  std::vector<RegionSummary> last_regions;
  std::uint64_t closed_socket_bytes = 0;  ///< the kernel's received-byte count when it closed

  /// Bytes the kernel received on this connection's sockets (TCP_INFO), so far.
  std::uint64_t socket_bytes() {
    if (!alive) return closed_socket_bytes;
    std::uint64_t n = 0;
    auto add = [&](tcp::socket& s) {
      if (s.is_open()) n += protocol::tcp_counters(s.native_handle()).bytes_received;
    };
    add(control);
    for (auto& s : streams) add(*s);
    return n;
  }

  void close() {
    if (alive) closed_socket_bytes = socket_bytes();
    alive = false;
    boost::system::error_code ec;
    control.shutdown(tcp::socket::shutdown_both, ec);
    control.close(ec);
    for (auto& s : streams) {
      s->shutdown(tcp::socket::shutdown_both, ec);
      s->close(ec);
    }
  }
};

struct Fatal : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace

struct Client::Impl : std::enable_shared_from_this<Client::Impl> {
  ClientConfig cfg;
  Key key;
  std::unique_ptr<GazeSource> gaze;
  asio::io_context ioc;
  asio::thread_pool decoders;
  asio::signal_set signals{ioc};
  asio::steady_timer backoff_timer{ioc};
  asio::steady_timer duration_timer{ioc};
  SyncBuffer sync;
  RunSummary sum;
  std::uint64_t socket_bytes_before = 0;  ///< of the connections before the current one
  nlohmann::json server_stages;           ///< the server's latest read / fusion / ray-cast means (ms)
  std::chrono::steady_clock::time_point first_frame, last_frame;  ///< releases of the run's first and last frames
  std::shared_ptr<Conn> conn;
  bool stopping = false;
  std::chrono::steady_clock::time_point start;

  std::mutex profile_mutex;
  std::string wanted_profile;
  bool profile_dirty = false;

  std::uint64_t gaze_seq = 0;
  std::array<std::pair<std::uint64_t, std::int64_t>, 4096> gaze_sent{};  // seq → send time, ring
  std::array<Gaze, 4096> gaze_samples{};                                  // seq → the sample, same ring

  ClockOffsetEstimator clock;  // operator − server, from this session's ping round trips

  // This interval's figures (reset by each stats line).
  std::uint64_t i_frames = 0, i_bytes = 0, i_complete = 0;
  Samples i_m2p, i_c2r;
  std::size_t last_points = 0;
  std::ofstream stats_file;
  ClientProgress progress{cfg.progress_interval_s};  // the line for a person, every few seconds
  std::function<void(const FrameOut&)> on_frame;
  std::function<void(const std::string&)> on_stats;
  std::vector<float> converted;  // U-frame xyz (cm) of the last frame, reused
  std::uint64_t released = 0;
  std::atomic<std::uint64_t> decode_dropped{0};  ///< chunks dropped because the decoders were behind

  // Robot teleoperation (when cfg.controller is set).
  std::unique_ptr<teleop::ControllerSource> controller;
  teleop::TraceControllerSource* trace = nullptr;  // = controller when it is a trace
  std::unique_ptr<teleop::Teleoperator> teleoperator;
  std::vector<teleop::TaskTarget> targets;
  std::size_t next_target = 0;
  std::int64_t trace_start_ns = 0, first_engage_ns = 0;
  std::optional<robot::RobotState> robot_state;
  std::uint64_t last_acked_command = 0;
  Samples i_cmd_to_state;

  Impl(ClientConfig c, std::unique_ptr<GazeSource> g)
      : cfg(std::move(c)), gaze(std::move(g)), decoders(cfg.decode_threads), sync(SyncConfig{cfg.sync_deadline_ms, 16}) {
    if (!cfg.auth_key_file.empty()) key = load_key_file(cfg.auth_key_file);
    wanted_profile = cfg.profile;
    if (!cfg.stats_out.empty()) {
      stats_file.open(cfg.stats_out);
      if (!stats_file) throw_input_error(cfg.stats_out, "cannot open stats output");
    }
    if (!cfg.dump_pcd_dir.empty()) std::filesystem::create_directories(cfg.dump_pcd_dir);
    if (!cfg.controller.empty()) {
      teleop::TeleopConfig tc;
      tc.command_rate_hz = cfg.command_rate_hz;
      tc.motion_scale = cfg.motion_scale;
      teleoperator = std::make_unique<teleop::Teleoperator>(tc);
      if (cfg.controller.rfind("trace:", 0) == 0) {
        // Trace time 0 is set when the first connection is welcomed (see start_trace).
        auto t = std::make_unique<teleop::TraceControllerSource>(teleop::load_controller_trace(cfg.controller.substr(6)), 0);
        trace = t.get();
        controller = std::move(t);
      } else {
        int port = 0;
        try {
          port = std::stoi(cfg.controller.substr(4));
        } catch (const std::exception&) {
        }
        if (port < 1 || port > 65535) throw_input_error("teleop.controller", "bad UDP port in '" + cfg.controller + "'");
        controller = std::make_unique<teleop::UdpControllerReceiver>(ioc, "127.0.0.1", static_cast<std::uint16_t>(port), now_ns);
      }
      if (!cfg.teleop_targets.empty()) targets = teleop::load_task_targets(cfg.teleop_targets);
    }
  }

  /// A connection problem: warned, and kept as the run's last one (why a run got no frame).
  void problem(const std::string& what) {
    spdlog::warn("{}", what);
    sum.last_problem = what;
  }

  void send(const std::shared_ptr<Conn>& c, const Message& m) {
    if (!c->alive) return;
    // A server that does not read its control session must not grow the client: stale kinds are
    // dropped, and when even the others pile up the connection is closed (and made again).
    if (c->queue.push(std::make_shared<std::vector<std::uint8_t>>(encode(m)), droppable(type_of(m))) == SendQueue::Push::overflow) {
      problem(fmt::format("the server at {} does not read its control session ({} messages queued), reconnecting", cfg.server, c->queue.size()));
      return c->close();
    }
    if (!c->writing) write_next(c);
  }
  void write_next(const std::shared_ptr<Conn>& c) {
    if (c->queue.empty() || !c->alive) return;
    c->writing = true;
    asio::async_write(c->control, asio::buffer(*c->queue.front()), [self = shared_from_this(), c](boost::system::error_code ec, std::size_t) {
      c->writing = false;
      c->queue.pop_front();
      if (ec) return c->close();
      self->write_next(c);
    });
  }

  awaitable<ReadResult> read_control(const std::shared_ptr<Conn>& c, std::vector<std::uint8_t>& buf) {
    return async_read_message(c->control, 1u << 20, buf);
  }

  awaitable<bool> connect(tcp::socket& s, const tcp::resolver::results_type& eps) {
    asio::steady_timer timer(ioc);
    timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.connect_timeout_s * 1000)));
    timer.async_wait([&s](boost::system::error_code ec) {
      if (!ec) {
        boost::system::error_code ignored;
        s.close(ignored);
      }
    });
    boost::system::error_code ec;
    co_await asio::async_connect(s, eps, asio::redirect_error(use_awaitable, ec));
    timer.cancel();
    if (ec) co_return false;
    s.set_option(tcp::no_delay(true), ec);
    co_return true;
  }

  awaitable<void> main_loop() {
    auto self = shared_from_this();
    double backoff = cfg.reconnect_initial_s;
    while (!stopping) {
      bool welcomed = false;
      try {
        co_await session(welcomed);
      } catch (const Fatal& e) {
        sum.fatal_error = e.what();
        spdlog::error("{}", e.what());
        break;
      }
      if (stopping) break;
      if (welcomed) backoff = cfg.reconnect_initial_s;
      spdlog::info("reconnecting in {:.1f} s", backoff);
      backoff_timer.expires_after(std::chrono::milliseconds(static_cast<int>(backoff * 1000)));
      boost::system::error_code ec;
      co_await backoff_timer.async_wait(asio::redirect_error(use_awaitable, ec));
      backoff = std::min(backoff * 2, cfg.reconnect_max_s);
    }
    finish();
  }

  awaitable<void> session(bool& welcomed) {
    auto self = shared_from_this();
    const auto colon = cfg.server.rfind(':');
    const std::string host = cfg.server.substr(0, colon), port = cfg.server.substr(colon + 1);
    tcp::resolver resolver(ioc);
    boost::system::error_code ec;
    const auto eps = co_await resolver.async_resolve(host, port, asio::redirect_error(use_awaitable, ec));
    if (ec) {
      problem(fmt::format("cannot resolve {}: {}", cfg.server, ec.message()));
      co_return;
    }
    auto c = std::make_shared<Conn>(ioc);
    if (conn) socket_bytes_before += conn->socket_bytes();
    conn = c;
    if (!co_await connect(c->control, eps)) {
      problem(fmt::format("cannot connect to {}", cfg.server));
      co_return;
    }
    std::vector<std::uint8_t> buf;
    {
      std::string profile;
      {
        std::lock_guard lk(profile_mutex);
        profile = wanted_profile;
        profile_dirty = false;
      }
      // Named buffers, not temporaries, across co_await: GCC 12 destroys such temporaries wrongly.
      const auto hello = encode(Hello{kProtocolVersion, cfg.name, 0, profile});
      co_await asio::async_write(c->control, asio::buffer(hello), asio::redirect_error(use_awaitable, ec));
    }
    ReadResult r = co_await read_control(c, buf);
    Nonce nonce{};  // the session's challenge; zeros without authentication
    if (r.ok() && std::holds_alternative<AuthChallenge>(std::get<Message>(r.value))) {
      if (!key.enabled()) throw Fatal("the server requires authentication and no auth_key_file is configured");
      const auto& ch = std::get<AuthChallenge>(std::get<Message>(r.value));
      nonce = ch.nonce;
      const auto response = encode(AuthResponse{auth_mac(key, ch.nonce, cfg.name)});
      co_await asio::async_write(c->control, asio::buffer(response), asio::redirect_error(use_awaitable, ec));
      r = co_await read_control(c, buf);
    }
    if (!r.ok()) {
      problem(fmt::format("handshake with {} failed: {}", cfg.server, r.error()));
      c->close();
      co_return;
    }
    const Message& first = std::get<Message>(r.value);
    if (const auto* e = std::get_if<Error>(&first)) {
      c->close();
      if (e->code == ErrorCode::auth_failed || e->code == ErrorCode::version_mismatch || e->code == ErrorCode::unknown_profile)
        throw Fatal("server refused the connection: " + e->reason);
      problem("server refused the connection: " + e->reason);
      co_return;
    }
    const auto* w = std::get_if<Welcome>(&first);
    if (!w) {
      c->close();
      problem("expected welcome, got " + std::string(to_string(type_of(first))));
      co_return;
    }
    if (w->version != kProtocolVersion) throw Fatal("server speaks protocol " + std::to_string(w->version));
    welcomed = true;
    ++sum.connects;
    new_session();
    c->profile = w->profile;
    spdlog::info("connected to '{}' at {}: session {}, profile {}, {} region streams", w->server_name, cfg.server,
                 w->session_id, w->profile, w->region_ports.size());
    if (!gaze) {
      ScriptedGazeConfig sc;
      sc.scene.min_m = {w->scene_min_m[0], w->scene_min_m[1], w->scene_min_m[2]};
      sc.scene.max_m = {w->scene_max_m[0], w->scene_max_m[1], w->scene_max_m[2]};
      sc.seed = cfg.gaze_seed;
      gaze = make_gaze_source(cfg.gaze, sc);
      spdlog::info("gaze source: {}", gaze->describe());
    }
    for (std::size_t k = 0; k < w->region_ports.size(); ++k) {
      auto s = std::make_unique<tcp::socket>(ioc);
      const std::string region_port = std::to_string(w->region_ports[k]);
      const auto reps = co_await resolver.async_resolve(host, region_port, asio::redirect_error(use_awaitable, ec));
      if (ec || !co_await connect(*s, reps)) {
        spdlog::warn("cannot connect region stream {} (port {})", k, w->region_ports[k]);
        c->close();
        co_return;
      }
      const auto k8 = static_cast<std::uint8_t>(k);
      const auto stream_hello = encode(StreamHello{w->session_id, k8, stream_token(key, nonce, w->stream_secret, w->session_id, k8)});
      co_await asio::async_write(*s, asio::buffer(stream_hello), asio::redirect_error(use_awaitable, ec));
      c->streams.push_back(std::move(s));
    }
    for (std::size_t k = 0; k < c->streams.size(); ++k) asio::co_spawn(ioc, region_reader(c, k), asio::detached);
    if (teleoperator) {
      send(c, RobotControl{true});
      if (trace && !trace_start_ns) {
        trace_start_ns = now_ns();
        *trace = teleop::TraceControllerSource(trace->trace(), trace_start_ns);
      }
      asio::co_spawn(ioc, command_loop(c), asio::detached);
    }
    asio::co_spawn(ioc, gaze_loop(c), asio::detached);
    asio::co_spawn(ioc, ping_loop(c), asio::detached);
    asio::co_spawn(ioc, poll_loop(c), asio::detached);

    while (c->alive) {
      r = co_await read_control(c, buf);
      if (!r.ok()) {
        if (c->alive && !stopping) spdlog::warn("control session ended: {}", r.error());
        break;
      }
      sum.bytes += r.bytes;
      i_bytes += r.bytes;
      const Message& m = std::get<Message>(r.value);
      if (const auto* fm = std::get_if<FrameManifest>(&m)) {
        c->profile = fm->profile;
        c->last_regions = fm->regions;
        sum.partition_ms.add(fm->partition_ms);
        sum.sampling_ms.add(fm->sampling_ms);
        sum.encoding_ms.add(fm->encoding_ms);
        double bytes = 0;
        for (const auto& reg : fm->regions) bytes += reg.bytes;
        sum.frame_bytes.add(bytes);
      } else if (const auto* pong = std::get_if<ClockPong>(&m)) {
        on_pong(*pong);
      } else if (const auto* st = std::get_if<RobotStateMsg>(&m)) {
        on_robot_state(*st);
      } else if (const auto* e = std::get_if<Error>(&m)) {
        spdlog::warn("server: {}", e->reason);
      } else if (const auto* g = std::get_if<Goodbye>(&m)) {
        spdlog::info("server said goodbye: {}", g->reason);
        break;
      } else if (const auto* s = std::get_if<Statistics>(&m)) {
        // Server-side counters, once a second; its stage means go into the summary's components.
        spdlog::debug("server stats: {}", s->json);
        const auto j = nlohmann::json::parse(s->json, nullptr, /*allow_exceptions=*/false);
        if (j.is_object() && j.contains("stages_ms") && j["stages_ms"].is_object()) server_stages = j["stages_ms"];
      }
    }
    c->close();
  }

  awaitable<void> region_reader(std::shared_ptr<Conn> c, std::size_t k) {
    auto self = shared_from_this();
    std::vector<std::uint8_t> buf;
    while (c->alive) {
      ReadResult r = co_await async_read_message(*c->streams[k], cfg.max_message_bytes, buf);
      if (!r.ok()) {
        if (c->alive && !stopping) {
          spdlog::warn("region stream {}: {}", k, r.error());
          c->close();  // a broken region stream ends the session; the client reconnects
        }
        co_return;
      }
      auto* chunk = std::get_if<RegionChunk>(&std::get<Message>(r.value));
      if (!chunk) continue;
      sum.bytes += r.bytes;
      i_bytes += r.bytes;
      if (c->decoding->load() >= Conn::kMaxDecoding) {
        ++decode_dropped;
        continue;
      }
      ++*c->decoding;
      auto region = std::make_shared<DecodedRegion>();
      region->frame_id = chunk->frame_id;
      region->index = chunk->region_index;
      region->count = chunk->region_count;
      region->capture_time_ns = chunk->capture_time_ns;
      region->gaze_sequence = chunk->gaze_sequence;
      region->voxel_size_m = chunk->voxel_size_m;
      region->wire_bytes = r.bytes;
      region->arrival_ns = now_ns();
      asio::post(decoders, [self, c, region, data = std::move(chunk->data), limit = chunk->point_count]() mutable {
        struct Done {
          std::atomic<int>& n;
          ~Done() { --n; }
        } done{*c->decoding};
        const auto t0 = std::chrono::steady_clock::now();
        codec::DecodeResult d;
        try {  // the decoder thread's error boundary: a chunk that breaks the codec is one bad chunk
          d = codec::decode(data, codec::DecodeLimits{std::max<std::uint32_t>(limit, 1)});
        } catch (const std::exception& e) {
          d.ok = false;
          d.error = e.what();
        }
        region->decode_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        if (!d.ok) {
          asio::post(self->ioc, [c, e = d.error, i = region->index] {
            spdlog::warn("region {}: undecodable chunk: {}", i, e);
          });
          return;
        }
        region->points = std::move(d.points);
        asio::post(self->ioc, [self, c, region] { self->on_region(c, region); });
      });
    }
  }

  /// A new session's frame ids start again at 1 and its clock may be another: forget what belongs
  /// to the previous one (frames in assembly, the last released id, clock samples, robot state).
  void new_session() {
    sync.reset_session();
    clock.reset();
    robot_state.reset();
  }

  void on_region(const std::shared_ptr<Conn>& c, std::shared_ptr<const DecodedRegion> r) {
    if (c != conn) return;
    sum.decode_ms.add(r->decode_ms);
    for (const auto& f : sync.add(std::move(r), now_ns())) on_released(c, f);
  }

  void on_released(const std::shared_ptr<Conn>& c, const AssembledFrame& f) {
    const std::int64_t ready = now_ns();
    FrameOut out;
    out.frame = &f;
    out.profile = c->profile;
    out.robot = robot_state;
    const auto& sent = gaze_sent[f.gaze_sequence % gaze_sent.size()];
    out.motion_to_photon_ms = (sent.first == f.gaze_sequence && f.gaze_sequence) ? (ready - sent.second) / 1e6 : std::nan("");
    if (sent.first == f.gaze_sequence && f.gaze_sequence) out.gaze = gaze_samples[f.gaze_sequence % gaze_samples.size()];
    out.capture_to_ready_ms = (ready - clock.to_operator(f.capture_time_ns)) / 1e6;
    // Eq. 3 for every point: the map frame O (metres) into Unreal's U (centimetres).
    const auto t0 = std::chrono::steady_clock::now();
    const Eigen::Matrix3f M = (frames::basis_U_from_O() * frames::kCentimetresPerMetre).cast<float>();
    converted.clear();
    double decode_ms = 0;  // CPU time of this frame's regions (decoded in parallel)
    for (const auto& reg : f.regions) {
      if (!reg) continue;
      if (reg->frame_id == f.frame_id) decode_ms += reg->decode_ms;
      out.points += reg->points.size();
      for (const Point& p : reg->points) {
        const Eigen::Vector3f u = M * Eigen::Vector3f(p.x, p.y, p.z);
        converted.insert(converted.end(), {u.x(), u.y(), u.z()});
      }
    }
    out.conversion_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    sum.conversion_ms.add(out.conversion_ms);
    sum.frame_decode_ms.add(decode_ms);
    ++sum.frames;
    (sum.frames == 1 ? first_frame : last_frame) = std::chrono::steady_clock::now();
    if (cfg.max_frames && sum.frames == cfg.max_frames) asio::post(ioc, [self = shared_from_this()] { self->request_stop(); });
    if (f.complete) ++sum.complete_frames, ++i_complete;
    ++i_frames;
    sum.motion_to_photon_ms.add(out.motion_to_photon_ms);
    sum.capture_to_ready_ms.add(out.capture_to_ready_ms);
    sum.points_per_frame.add(static_cast<double>(out.points));
    i_m2p.add(out.motion_to_photon_ms);
    i_c2r.add(out.capture_to_ready_ms);
    last_points = out.points;
    sum.profile = out.profile;
    if (on_frame) on_frame(out);
    if (!cfg.dump_pcd_dir.empty() && released++ % cfg.dump_every == 0) {
      const std::string stem = cfg.dump_pcd_dir + "/frame_" + std::to_string(f.frame_id);
      if (cfg.dump_format == "ply") {
        handoff::write_frame_ply(stem + ".ply", f);
      } else {
        Cloud all;
        for (const auto& reg : f.regions)
          if (reg) all.insert(all.end(), reg->points.begin(), reg->points.end());
        save_pcd(stem + ".pcd", all);
      }
    }
  }

  awaitable<void> gaze_loop(std::shared_ptr<Conn> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / gaze->rate_hz()));
    auto next = std::chrono::steady_clock::now();
    while (c->alive) {
      {
        std::lock_guard lk(profile_mutex);
        if (profile_dirty) {
          send(c, ProfileSwitch{wanted_profile});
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
        send(c, s);
      }
      next += period;
      t.expires_at(next);
      boost::system::error_code ec;
      co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
    }
  }

  awaitable<void> command_loop(std::shared_ptr<Conn> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / cfg.command_rate_hz));
    auto next = std::chrono::steady_clock::now();
    while (c->alive) {
      const std::int64_t now = now_ns();
      if (const auto sample = controller->poll(now)) {
        if (sample->engage && !first_engage_ns) first_engage_ns = now;
        teleoperator->on_controller(*sample);
      }
      if (const auto cmd = teleoperator->tick(now)) send(c, *cmd);
      next += period;
      t.expires_at(next);
      boost::system::error_code ec;
      co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
    }
  }

  void on_robot_state(const robot::RobotState& st) {
    const std::int64_t now = now_ns();
    robot_state = st;
    sum.holding_robot = st.flags & robot::state_flags::kHoldingControl;
    if (teleoperator) {
      teleoperator->on_robot_state(st, now);
      // The first state that reflects a new command closes that command's round trip.
      if (st.last_command_sequence > last_acked_command && st.last_command_operator_timestamp_ns > 0) {
        last_acked_command = st.last_command_sequence;
        const double ms = (now - st.last_command_operator_timestamp_ns) / 1e6;
        sum.command_to_state_ms.add(ms);
        i_cmd_to_state.add(ms);
      }
      // Score the task targets whose time has come (trace time, from the trace's start).
      while (next_target < targets.size() && trace_start_ns &&
             (now - trace_start_ns) / 1e9 >= targets[next_target].time_s) {
        robot::JointVector q;
        for (int i = 0; i < robot::kPandaJoints; ++i) q[i] = st.q_rad[i];
        const Eigen::Vector3d tcp = robot::panda_forward_kinematics(q).translation();
        const auto& tg = targets[next_target];
        sum.targets.push_back({tg.name, (tcp - tg.position_base_m).norm() * 1000.0});
        spdlog::info("target {}: TCP error {:.2f} mm", tg.name, sum.targets.back().error_mm);
        if (first_engage_ns) sum.task_time_s = (now - first_engage_ns) / 1e9;
        ++next_target;
      }
    }
  }

  awaitable<void> ping_loop(std::shared_ptr<Conn> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    while (c->alive) {
      send(c, ClockPing{now_ns()});
      t.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.clock_ping_interval_s * 1000)));
      boost::system::error_code ec;
      co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
    }
  }

  awaitable<void> poll_loop(std::shared_ptr<Conn> c) {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    while (c->alive) {
      for (const auto& f : sync.poll(now_ns())) on_released(c, f);
      t.expires_after(std::chrono::milliseconds(2));
      boost::system::error_code ec;
      co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
    }
  }

  awaitable<void> stats_loop() {
    auto self = shared_from_this();
    asio::steady_timer t(ioc);
    auto last = std::chrono::steady_clock::now();
    while (!stopping) {
      t.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.stats_interval_s * 1000)));
      boost::system::error_code ec;
      co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
      if (stopping) break;
      const auto now = std::chrono::steady_clock::now();
      const double dt = std::chrono::duration<double>(now - last).count();
      last = now;
      write_stats(dt, false);
    }
  }

  void on_pong(const ClockPong& p) {
    clock.add_round_trip(p.t1_ns, p.t2_ns, p.t3_ns, now_ns());
    sum.clock_offset_ns = clock.offset_ns();
  }

  nlohmann::json stats_json(double dt, const Samples& m2p, const Samples& c2r, std::uint64_t frames, std::uint64_t bytes) const {
    nlohmann::json regions = nlohmann::json::array();
    if (conn)
      for (const auto& r : conn->last_regions) regions.push_back({{"points", r.points}, {"bytes", r.bytes}, {"voxel_size_m", r.voxel_size_m}});
    const auto& sc = sync.counters();
    return {{"t_s", std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()},
            {"frames", frames},
            {"fps", dt > 0 ? frames / dt : 0.0},
            {"bytes", bytes},
            {"bandwidth_MBps", dt > 0 ? bytes / dt / 1e6 : 0.0},
            {"motion_to_photon_ms", pct(m2p)},
            {"capture_to_ready_ms", pct(c2r)},
            {"points_per_frame", last_points},
            {"regions", regions},
            {"late_chunks", sc.late_chunks},
            {"out_of_order_chunks", sc.out_of_order_chunks},
            {"dropped_frames", sc.dropped_frames},
            {"filled_regions", sc.filled_regions},
            {"decode_dropped", decode_dropped.load()},
            {"profile", conn ? conn->profile : std::string()},
            {"clock_offset_ms", clock.offset_ns() / 1e6},
            {"robot", robot_json()},
            {"connects", sum.connects}};
  }

  nlohmann::json robot_json() const {
    if (!robot_state) return nullptr;
    const auto& st = *robot_state;
    return {{"holding_control", bool(st.flags & robot::state_flags::kHoldingControl)},
            {"watchdog_tripped", bool(st.flags & robot::state_flags::kWatchdogTripped)},
            {"emergency_stop", bool(st.flags & robot::state_flags::kEmergencyStop)},
            {"q_rad", st.q_rad},
            {"gripper_width_m", st.gripper_width_m},
            {"clamped", st.clamped_count},
            {"dropped_stale", st.dropped_stale_count},
            {"dropped_out_of_order", st.dropped_out_of_order_count}};
  }

  void write_stats(double dt, bool summary) {
    nlohmann::json j = summary ? stats_json(dt, sum.motion_to_photon_ms, sum.capture_to_ready_ms, sum.frames, sum.bytes)
                               : stats_json(dt, i_m2p, i_c2r, i_frames, i_bytes);
    if (teleoperator) j["cmd_to_state_ms"] = pct(summary ? sum.command_to_state_ms : i_cmd_to_state);
    j["complete_frames"] = summary ? sum.complete_frames : i_complete;
    if (summary) {
      sum.socket_bytes = socket_bytes_before + (conn ? conn->socket_bytes() : 0);
      j["summary"] = true;
      j["socket_bytes"] = sum.socket_bytes;
      j["decode_ms"] = pct(sum.decode_ms);
      auto mean = [](const Samples& x) { return x.empty() ? nlohmann::json(nullptr) : nlohmann::json(x.mean()); };
      j["components_ms"] = {{"partition", mean(sum.partition_ms)},   {"sampling", mean(sum.sampling_ms)},
                            {"encoding", mean(sum.encoding_ms)},     {"decoding", mean(sum.frame_decode_ms)},
                            {"conversion", mean(sum.conversion_ms)}};
      for (const char* k : {"read", "fusion", "ray_cast"})
        j["components_ms"][k] = server_stages.is_object() && server_stages.contains(k) && server_stages[k].is_number()
                                    ? server_stages[k]
                                    : nlohmann::json(nullptr);
      j["bytes_per_frame"] = mean(sum.frame_bytes);
      // The rate while frames flow (first to last frame), without the connection's set-up.
      const double flow_s = sum.frames > 1 ? std::chrono::duration<double>(last_frame - first_frame).count() : 0;
      j["streaming_fps"] = flow_s > 0 ? nlohmann::json((sum.frames - 1) / flow_s) : nlohmann::json(nullptr);
      j["mean_points_per_frame"] = sum.points_per_frame.empty() ? 0.0 : sum.points_per_frame.mean();
      if (teleoperator) {
        nlohmann::json t = nlohmann::json::array();
        for (const auto& r : sum.targets) t.push_back({{"name", r.name}, {"error_mm", r.error_mm}});
        j["teleop"] = {{"targets", t},
                       {"task_time_s", sum.task_time_s},
                       {"cmd_to_state_ms", pct(sum.command_to_state_ms)},
                       {"cmd_to_state_p99_ms", sum.command_to_state_ms.empty() ? nlohmann::json(nullptr)
                                                                               : nlohmann::json(sum.command_to_state_ms.percentile(99))}};
      }
      if (!sum.fatal_error.empty()) j["error"] = sum.fatal_error;
    }
    const std::string line = j.dump();
    if (stats_file.is_open()) {
      stats_file << line << "\n";
      stats_file.flush();
    }
    if (on_stats) on_stats(line);
    spdlog::debug("{}", summary ? "summary " + line : line);
    if (summary)
      spdlog::info("{}", summary_line(j));
    else if (const auto human = progress.add(j, sum.complete_frames))
      spdlog::info("{}", *human);
    i_frames = i_bytes = i_complete = 0;
    i_cmd_to_state.clear();
    i_m2p.clear();
    i_c2r.clear();
  }

  void request_stop() {
    if (stopping) return;
    stopping = true;
    backoff_timer.cancel();
    duration_timer.cancel();
    if (conn) {
      send(conn, Goodbye{"operator leaving"});
      // Give the goodbye a moment on the wire, then close.
      auto t = std::make_shared<asio::steady_timer>(ioc, std::chrono::milliseconds(50));
      t->async_wait([c = conn, t](boost::system::error_code) { c->close(); });
    }
  }

  void finish() {
    sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    sum.sync = sync.counters();
    sum.gaze_samples = gaze_seq;
    write_stats(sum.seconds, true);
    boost::system::error_code ec;
    signals.cancel(ec);
    ioc.stop();
  }
};

Client::Client(ClientConfig cfg, std::unique_ptr<GazeSource> gaze) : impl_(std::make_shared<Impl>(std::move(cfg), std::move(gaze))) {}

Client::~Client() {
  impl_->decoders.join();
}

RunSummary Client::run(bool handle_signals) {
  auto impl = impl_;
  impl->start = std::chrono::steady_clock::now();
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
  asio::co_spawn(impl->ioc, impl->main_loop(), asio::detached);
  asio::co_spawn(impl->ioc, impl->stats_loop(), asio::detached);
  impl->ioc.run();
  impl->decoders.wait();
  return impl->sum;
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

void Client::set_frame_callback(std::function<void(const FrameOut&)> cb) { impl_->on_frame = std::move(cb); }

void Client::set_stats_callback(std::function<void(const std::string&)> cb) { impl_->on_stats = std::move(cb); }

}  // namespace fovea::client
