// The streaming daemon's wiring (server.hpp): acceptors with back-off, the signal set, the stats and
// robot-state timers, the encoder pool, the operators' pipeline threads, and shutdown.
//
// Layout of the server (remote_server/src/net/):
//   transport.hpp          the transport seam: sessions are templates over their Stream
//   control_session.hpp    ControlSession<Stream>: hello, auth, gaze, profile, clock, robot commands
//   region_stream.hpp      RegionStream<Stream> (one write in flight, latest wins) + its stream hello
//   operator_registry.*    the operators and the interfaces the sessions reach each other by
//   operator_pipeline.*    one operator's frame loop over the FramePipeline (no Asio)
//   server_context.hpp     what the sessions share: config, key, map, profiles, operators, robot
// and, outside net/: profile_registry.* (load, validate, SIGHUP reload), frame_pipeline.* (the
// per-frame stages, shared with --once), robot/robot_service.* (the injected RobotDriver).
// Threads: one io thread (run()), one pipeline thread per operator, the encoder pool
// (pipeline.encode_threads) that every operator's regions and the codec's inner loops run on.
#include "fovea/server/net/server.hpp"

#include <spdlog/spdlog.h>

#include <nlohmann/json.hpp>

#include "fovea/common/clock.hpp"
#include "control_session.hpp"
#include "operator_pipeline.hpp"
#include "region_stream.hpp"
#include "server_context.hpp"
#include "transport.hpp"
#include "fovea/server/progress.hpp"

namespace fovea::server {

using namespace net;

ServerContext::ServerContext(ServerConfig c, std::shared_ptr<MapSource> m, std::unique_ptr<robot::RobotService> r)
    : cfg(std::move(c)),
      map(std::move(m)),
      key(cfg.auth_key_file.empty() ? protocol::Key{} : protocol::load_key_file(cfg.auth_key_file)),
      transport{cfg.tls.enabled() ? ::fovea::net::TlsContext::make(cfg.tls, ::fovea::net::TlsSide::server) : nullptr,
                std::chrono::milliseconds(static_cast<std::int64_t>(cfg.handshake_timeout_s * 1000))},
      profiles(cfg.profiles_dir, cfg.codec, cfg.max_regions, cfg.profile),
      robot(std::move(r)),
      operators([this](Operator& op) {
        // The watchdog stops a pilot's robot when its session goes.
        if (auto* a = arbiter()) a->operator_disconnected(op.robot_id, system_now_ns());
      }) {
  if (transport.tls) spdlog::info("tls: {}", transport.tls->describe());
}

struct Server::Impl final : ServerContext, std::enable_shared_from_this<Server::Impl> {
  // The transport of every session: TlsStream when tls.* is set (transport.tls), else PlainStream.

  asio::io_context ioc;
  asio::thread_pool encoders;
  ParallelFor encode_on_pool;  ///< the encoder pool as the pipelines' and the codec's executor
  /// The map nodes' envelopes every operator's frames share (pipeline.part_cache_mb; null: off).
  std::shared_ptr<PartCache> part_cache;
  tcp::acceptor control_acceptor{ioc};
  std::vector<std::unique_ptr<tcp::acceptor>> region_acceptors;
  asio::signal_set signals{ioc};
  asio::steady_timer stats_timer{ioc};
  asio::steady_timer robot_timer{ioc};
  std::vector<std::weak_ptr<ControlLink>> sessions;  // io thread only
  Handshaking handshaking;                           // io thread only
  asio::steady_timer control_accept_backoff{ioc};
  std::vector<std::unique_ptr<asio::steady_timer>> region_accept_backoff;
  unsigned control_accept_streak = 0;
  std::vector<unsigned> region_accept_streak;
  std::atomic<bool> running{false};
  ServerProgress progress{cfg.progress_interval_s, map};  // the line for a person (stats timer)

  Impl(ServerConfig c, std::shared_ptr<MapSource> m, std::unique_ptr<robot::RobotService> r)
      : ServerContext(std::move(c), std::move(m), std::move(r)), encoders(cfg.encode_threads) {
    encode_on_pool = parallel_for_on([this](std::function<void()> task) { asio::post(encoders, std::move(task)); },
                                     cfg.encode_threads);
    if (cfg.part_cache_mb > 0) part_cache = std::make_shared<PartCache>(std::size_t{cfg.part_cache_mb} << 20, cfg.part_min_points);
  }

  void bind(tcp::acceptor& a, std::uint16_t port) {
    const tcp::endpoint ep(asio::ip::make_address(cfg.listen_address), port);
    a.open(ep.protocol());
    a.set_option(tcp::acceptor::reuse_address(true));
    a.bind(ep);
    a.listen();
  }
  SocketOptions socket_options() const { return {cfg.socket_send_buffer_bytes, cfg.notsent_lowat_bytes, cfg.tcp_congestion}; }

  template <class Stream>
  void start_control(Stream s) {
    auto session = std::make_shared<ControlSession<Stream>>(std::move(s), shared_from_this());
    sessions.push_back(session);
    session->start();
  }
  void start();
  void arm_signals();
  void accept_control();
  void accept_region(std::uint8_t k);
  /// After an accept error: logs it, waits (100 ms, doubling to 2 s while errors repeat: EMFILE
  /// clears when descriptors are released) and calls `retry`. Never gives up while serving.
  void accept_failed(const char* what, const boost::system::error_code& ec, asio::steady_timer& timer, unsigned& streak,
                     std::function<void()> retry);
  void start_pipeline(const std::shared_ptr<Operator>& op) override;
  void publish_stats();
  void publish_robot_state();
  void shutdown();
};

void Server::Impl::start() {
  bind(control_acceptor, cfg.port);
  for (unsigned k = 0; k < cfg.max_regions; ++k) {
    region_acceptors.push_back(std::make_unique<tcp::acceptor>(ioc));
    bind(*region_acceptors.back(), static_cast<std::uint16_t>(cfg.port + 1 + k));
  }
  if (cfg.rate_control == "auto" && cfg.capacity_probe && !region_acceptors.empty()) {
    // The streams' congestion control: the configured one, or the system's default as a fresh
    // socket has it.
    stream_congestion = cfg.tcp_congestion;
    if (stream_congestion.empty()) {
      tcp::socket probe_of_default(ioc);
      probe_of_default.open(tcp::v4());
      char name[32] = {};
      socklen_t len = sizeof name - 1;
      if (::getsockopt(probe_of_default.native_handle(), IPPROTO_TCP, TCP_CONGESTION, name, &len) == 0) stream_congestion = name;
    }
    static constexpr char kReno[] = "reno";
    if (stream_congestion.empty() ||
        ::setsockopt(region_acceptors[0]->native_handle(), IPPROTO_TCP, TCP_CONGESTION, kReno, sizeof kReno - 1) != 0) {
      spdlog::warn("capacity probe off: cannot set reno on region 0's listener");
      stream_congestion.clear();
    }
  }
  region_accept_streak.assign(cfg.max_regions, 0);
  for (unsigned k = 0; k < cfg.max_regions; ++k) region_accept_backoff.push_back(std::make_unique<asio::steady_timer>(ioc));
  accept_control();
  for (unsigned k = 0; k < cfg.max_regions; ++k) accept_region(static_cast<std::uint8_t>(k));
  stats_timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.stats_interval_s * 1000)));
  stats_timer.async_wait([self = shared_from_this()](boost::system::error_code ec) {
    if (!ec) self->publish_stats();
  });
  if (robot) publish_robot_state();
}

void Server::Impl::publish_robot_state() {
  // Poll faster than the publication rate; the arbiter hands out a state when one is due.
  if (auto st = arbiter()->poll_state(system_now_ns())) {
    for (auto& [id, op] : operators.all())
      if (auto c = op->control.lock()) c->send(fovea::robot::state_for_recipient(*st, op->robot_id));
  }
  if (stopping) return;
  robot_timer.expires_after(std::chrono::microseconds(static_cast<int>(250'000 / cfg.robot.state_rate_hz)));
  robot_timer.async_wait([self = shared_from_this()](boost::system::error_code ec) {
    if (!ec) self->publish_robot_state();
  });
}

void Server::Impl::accept_failed(const char* what, const boost::system::error_code& ec, asio::steady_timer& timer,
                                 unsigned& streak, std::function<void()> retry) {
  ++defences.accept_errors;
  const auto delay = std::chrono::milliseconds(std::min(2000, 100 << std::min(streak, 5u)));
  if (streak < 3 || streak % 50 == 0)  // an error that repeats is logged, but not a line per retry
    spdlog::error("accept on the {} port failed: {} (retrying in {} ms; {} in a row)", what, ec.message(), delay.count(),
                  streak + 1);
  ++streak;
  timer.expires_after(delay);
  timer.async_wait([self = shared_from_this(), retry = std::move(retry)](boost::system::error_code e) {
    if (!e && !self->stopping) retry();
  });
}

void Server::Impl::accept_control() {
  control_acceptor.async_accept([self = shared_from_this()](boost::system::error_code ec, tcp::socket s) {
    if (self->stopping || ec == asio::error::operation_aborted || !self->control_acceptor.is_open()) return;
    if (ec) return self->accept_failed("control", ec, self->control_accept_backoff, self->control_accept_streak,
                                       [self] { self->accept_control(); });
    if (self->control_accept_streak) spdlog::info("accepting on the control port again");
    self->control_accept_streak = 0;
    configure_socket(s, self->socket_options());
    if (self->transport.tls)
      self->start_control(make_stream(std::move(s), *self->transport.tls));
    else
      self->start_control(make_stream(std::move(s)));
    self->accept_control();
  });
}

void Server::Impl::accept_region(std::uint8_t k) {
  region_acceptors[k]->async_accept([self = shared_from_this(), k](boost::system::error_code ec, tcp::socket s) {
    if (self->stopping || ec == asio::error::operation_aborted || !self->region_acceptors[k]->is_open()) return;
    if (ec) return self->accept_failed("region stream", ec, *self->region_accept_backoff[k], self->region_accept_streak[k],
                                       [self, k] { self->accept_region(k); });
    self->region_accept_streak[k] = 0;
    SocketOptions o = self->socket_options();
    if (k == 0 && self->probe_listener()) o.congestion.clear();  // reno until its hello says which stream it is
    configure_socket(s, o);
    if (self->transport.tls)
      asio::co_spawn(self->ioc,
                     attach_region_stream<TlsStream>(self, self->handshaking, make_stream(std::move(s), *self->transport.tls), k),
                     asio::detached);
    else
      asio::co_spawn(self->ioc, attach_region_stream<PlainStream>(self, self->handshaking, make_stream(std::move(s)), k),
                     asio::detached);
    self->accept_region(k);
  });
}

void Server::Impl::start_pipeline(const std::shared_ptr<Operator>& op) {
  op->pipeline = std::thread([self = shared_from_this(), op] {
    // The error boundary of this operator's pipeline thread: a failure ends this operator's
    // session (logged, an Error to its peer), never the process.
    try {
      std::optional<rate::RateSettings> rate;
      if (self->cfg.rate_control == "auto") rate = rate::RateSettings{self->cfg.max_rate_MBps * 1e6, self->cfg.frame_rate_hz, true, self->cfg.pacing_backlog, self->cfg.rate_probe, self->cfg.capacity_probe};
      OperatorPipeline pipeline(self->cfg.frame_rate_hz, *self->map, self->profiles, self->encode_on_pool, rate,
                                self->part_cache);
      pipeline.run(*op, [&self, &op](std::vector<std::shared_ptr<const OutChunk>> chunks,
                                     std::shared_ptr<const std::vector<std::uint8_t>> manifest) {
        asio::post(self->ioc, [op, chunks = std::move(chunks), manifest = std::move(manifest)] {
          --op->frames_in_flight;
          op->sample_streams(steady_now_ns());  // before this frame's chunks: what the last ones did
          if (auto c = op->control.lock()) c->send_bytes(manifest, protocol::MsgType::frame_manifest);
          for (std::size_t k = 0; k < chunks.size() && k < op->streams.size(); ++k)
            if (op->streams[k]) op->streams[k]->offer(chunks[k]);
          op->offer_probe(steady_now_ns());  // after the frame: a padding train, when one is due
        });
      });
    } catch (const std::exception& e) {
      asio::post(self->ioc, [self, op, what = std::string(e.what())] {
        if (auto c = op->control.lock()) return c->internal_failure("pipeline: " + what);
        self->operators.remove(op->id, "pipeline failed: " + what);
      });
    }
    op->pipeline_done = true;
  });
}

void Server::Impl::publish_stats() {
  operators.join_finished(false);  // their operators are gone; they exit within a frame
  std::erase_if(sessions, [](const auto& w) { return w.expired(); });
  std::vector<OperatorTally> tallies;
  for (auto& [id, op] : operators.all()) {
    std::uint64_t dropped = 0, bytes = 0, sent = 0;
    for (const auto& s : op->streams)
      if (s) {
        dropped += s->dropped();
        bytes += s->bytes();
        sent += s->sent();
      }
    std::string profile;
    {
      std::lock_guard lk(op->mutex);
      profile = op->profile;
    }
    const auto control = op->control.lock();
    nlohmann::json j = {{"session", id},       {"operator", op->name},      {"profile", profile},
                        {"frames", op->frames.load()}, {"chunks_sent", sent},  {"chunks_dropped", dropped},
                        {"bytes_sent", bytes}, {"points_per_frame", op->points_out.load()},
                        {"frames_skipped", op->frames_skipped.load()},
                        {"control_dropped", control ? control->dropped() : 0}};
    {
      std::lock_guard lk(op->rate_mutex);
      if (op->rate) {
        j["rate_control"] = "auto";
        j["rate_estimate_MBps"] = op->rate->estimate_MBps();
        j["quality_level"] = op->rate->quality_level();
        j["complete_share"] = op->rate->complete_share();
        j["rate"] = {{"congested", op->rate->congested()},
                     {"level_changes", op->rate->level_changes()},
                     {"dispersion_MBps", op->rate->dispersion_MBps()},
                     {"regions_reused", op->rate->regions_reused()},
                     {"frames_over_cap", op->frames_over_cap.load()},
                     {"feedback_admitted", op->rate->feedback_gate().admitted()},
                     {"feedback_rate_limited", op->rate->feedback_gate().rate_limited()},
                     {"feedback_malformed", op->rate->feedback_gate().malformed()},
                     {"quiet", op->rate->estimator().quiet()},
                     {"probes", op->rate->controller().probes()},
                     {"probes_failed", op->rate->controller().probes_failed()},
                     {"probe_floor_level", op->rate->controller().probe_floor_level()},
                     {"capacity_probe", {{"stream", op->probe_stream != nullptr},
                                         {"trains_sent", op->rate->probes_sent()},
                                         {"reports", op->rate->probe_reports()},
                                         {"reports_refused", op->rate->probe_reports_refused()},
                                         {"unanswered", op->rate->probes_unanswered()},
                                         {"jumps", op->rate->controller().capacity_jumps()},
                                         {"last_MBps", op->rate->probe_MBps()}}}};
      }
    }
    // What the server refused or cut off since it started, over all peers.
    j["defences"] = {{"accept_errors", defences.accept_errors},
                     {"refused_stream_hellos", defences.refused_stream_hellos},
                     {"slow_peer_disconnects", defences.slow_peer_disconnects},
                     {"refused_gaze", defences.refused_gaze},
                     {"idle_disconnects", defences.idle_disconnects},
                     {"session_failures", defences.session_failures},
                     {"tls_refusals", defences.tls_refusals}};
    {
      // Means over the session's frames; read and fusion stay 0 for a static map.
      std::lock_guard lk(op->stage_mutex);
      const double n = std::max<double>(1, op->stages.frames);
      j["stages_ms"] = {{"read", op->stages.read_ms / n}, {"fusion", op->stages.fusion_ms / n}, {"ray_cast", op->stages.ray_cast_ms / n},
                         {"encoding", op->stages.encoding_ms / n}};
    }
    if (part_cache) {
      // Server-wide, since it started: map nodes' envelopes found (hits) or encoded (misses) for
      // the operators' frames, what the cache holds and what it let go.
      const PartCache::Stats pc = part_cache->stats();
      const std::uint64_t looked = pc.hits + pc.misses;
      j["part_cache"] = {{"hits", pc.hits},
                         {"misses", pc.misses},
                         {"hit_rate", looked ? static_cast<double>(pc.hits) / static_cast<double>(looked) : 0.0},
                         {"bytes", pc.bytes},
                         {"entries", pc.entries},
                         {"evictions", pc.evictions},
                         {"budget_bytes", pc.budget}};
    }
    if (const auto snap = map->latest(); snap && snap->live.frames_read > 0) {
      // The live map's own counters and per-stage means since it started (every fused frame).
      const MapSnapshot::LiveStats& l = snap->live;
      j["live_map"] = {{"frames_read", l.frames_read},     {"frames_fused", l.frames_fused},
                       {"frames_skipped", l.frames_skipped}, {"frames_lost", l.frames_lost},
                       {"surfels", l.surfels},             {"stable_surfels", l.stable_surfels},
                       {"stages_ms", {{"read", l.read_ms}, {"track", l.track_ms}, {"measure", l.measure_ms},
                                      {"index", l.index_ms}, {"associate", l.associate_ms}, {"update", l.update_ms},
                                      {"clean", l.clean_ms}, {"snapshot", l.snapshot_ms}, {"fusion", l.fusion_ms},
                                      {"lod", l.lod_ms}}}};
    }
    spdlog::debug("stats {}", j.dump());
    if (control) control->send(protocol::Statistics{j.dump()});
    tallies.push_back({id, op->name, profile, op->frames.load(), bytes});
  }
  if (const auto line = progress.add(tallies)) spdlog::info("{}", *line);
  if (stopping) return;
  stats_timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.stats_interval_s * 1000)));
  stats_timer.async_wait([self = shared_from_this()](boost::system::error_code ec) {
    if (!ec) self->publish_stats();
  });
}

void Server::Impl::shutdown() {
  if (stopping) return;
  stopping = true;
  spdlog::info("shutting down");
  boost::system::error_code ec;
  control_acceptor.close(ec);
  for (auto& a : region_acceptors) a->close(ec);
  stats_timer.cancel();
  robot_timer.cancel();
  control_accept_backoff.cancel();
  for (auto& t : region_accept_backoff) t->cancel();
  signals.cancel(ec);
  for (auto& w : sessions)
    if (auto s = w.lock()) {
      s->send(protocol::Goodbye{"server shutting down"});
      s->close();
    }
  operators.remove_all("server shutting down");
  for (auto* s : handshaking) s->close(ec);  // half-open region streams end their handshake
}

Server::Server(ServerConfig config, std::shared_ptr<MapSource> map, std::unique_ptr<robot::RobotService> robot) {
  if (!robot && config.robot_enabled) robot = robot::RobotService::simulated_panda(config.robot);
  if (!config.robot_enabled) robot.reset();
  impl_ = std::make_shared<Impl>(std::move(config), std::move(map), std::move(robot));
  impl_->start();
}

Server::~Server() {
  if (!impl_->running) {
    // run() is not (or no longer) serving: finish the shutdown here, so that every handler (and the
    // references to impl_ they hold) completes before the io_context goes.
    impl_->ioc.restart();
    asio::post(impl_->ioc, [impl = impl_] { impl->shutdown(); });
    impl_->ioc.run();
    impl_->operators.join_finished(true);
  }
  impl_->encoders.join();
}

void Server::Impl::arm_signals() {
  // Re-armed from its own handler after every SIGHUP; the handler owns what it uses.
  signals.async_wait([self = shared_from_this()](boost::system::error_code ec, int sig) {
    if (ec) return;
    if (sig == SIGHUP) {
      spdlog::info("SIGHUP: reloading the profiles");
      self->profiles.reload();
      if (!self->stopping) self->arm_signals();
      return;
    }
    spdlog::info("signal {} received", sig);
    self->shutdown();
  });
}

void Server::run(bool handle_signals) {
  auto impl = impl_;
  if (handle_signals) {
    impl->signals.add(SIGINT);
    impl->signals.add(SIGTERM);
    impl->signals.add(SIGHUP);
    impl->arm_signals();
  }
  spdlog::info("serving: control on {}:{}, region streams on ports {}..{}", impl->cfg.listen_address, impl->cfg.port,
               impl->cfg.port + 1, impl->cfg.port + impl->cfg.max_regions);
  impl->running = true;
  // The last error boundary: a handler that throws is logged and the io thread goes on serving
  // (the sessions' own boundaries end the operator concerned first).
  for (;;) {
    try {
      impl->ioc.run();
      break;
    } catch (const std::exception& e) {
      spdlog::error("io handler failed, serving on: {}", e.what());
    }
  }
  impl->running = false;
  impl->operators.join_finished(true);
}

void Server::stop() {
  auto impl = impl_;
  asio::post(impl->ioc, [impl] { impl->shutdown(); });
}

}  // namespace fovea::server
