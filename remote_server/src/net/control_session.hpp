#pragma once
// The control session of one operator: transport handshake, hello, authentication, then gaze,
// profile switches, clock pings and robot commands in; welcome, manifests, statistics, robot states
// and errors out.
//
// Owns: one control connection and its operator's registration (created after the hello, removed
// when the session closes); one write in flight with a bounded queue (SendQueue: frame manifests,
// statistics and robot states are dropped first when a client stops reading; a peer that lets even
// the replies pile up is disconnected); the handshake and idle timeouts; the operator's clock
// offset estimate (for the robot's command ages).
// Talks to: ServerContext (operators, profiles, robot, map, config) only.
// Transport seam: templated on the Stream (transport.hpp); the logic never names a socket type.
// Error boundary: whatever escapes the session's coroutine ends this session (logged, an Error to
// the peer), never the process.
// Threads: io thread only.
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>
#include <boost/asio/co_spawn.hpp>

#include "fovea/common/clock.hpp"
#include "fovea/common/protocol/asio_framing.hpp"
#include "fovea/common/protocol/clock_offset.hpp"
#include "fovea/common/protocol/send_queue.hpp"
#include "fovea/common/protocol/validate.hpp"
#include "operator_registry.hpp"
#include "server_context.hpp"
#include "transport.hpp"

namespace fovea::server::net {

template <class Stream>
class ControlSession final : public ControlLink, public std::enable_shared_from_this<ControlSession<Stream>> {
 public:
  ControlSession(Stream s, std::shared_ptr<ServerContext> ctx)
      : stream_(std::move(s)),
        ctx_(std::move(ctx)),
        peer_(peer_of(lowest_socket(stream_))),
        timer_(stream_.get_executor()),
        ack_timer_(stream_.get_executor()),
        idle_timer_(stream_.get_executor()) {}

  void start() {
    auto self = this->shared_from_this();
    asio::co_spawn(stream_.get_executor(), [self] { return self->run(); }, [self](std::exception_ptr e) {
      if (!e) return;
      try {
        std::rethrow_exception(e);
      } catch (const std::exception& x) {
        self->internal_failure(x.what());
      } catch (...) {
        self->internal_failure("unknown exception");
      }
    });
  }

  void internal_failure(const std::string& what) override {
    ++ctx_->defences.session_failures;
    spdlog::error("control {} ({}): session failed: {}", peer_, who(), what);
    fail(protocol::ErrorCode::internal, "internal error, session closed: " + what);
  }

  void send_bytes(std::shared_ptr<const std::vector<std::uint8_t>> bytes, protocol::MsgType type) override {
    if (closed_ || !transport_ready_) return;
    if (queue_.push(std::move(bytes), protocol::droppable(type)) == protocol::SendQueue::Push::overflow) {
      ++ctx_->defences.slow_peer_disconnects;
      spdlog::warn("control {} ({}): does not read its control session ({} messages, {} bytes queued), disconnecting",
                   peer_, who(), queue_.size(), queue_.bytes());
      close();
      return;
    }
    if (!writing_) write_next();
  }

  /// Sends an error (best effort) and closes.
  void fail(protocol::ErrorCode code, const std::string& reason) {
    if (closed_ || close_after_flush_) return;  // one reason per session
    spdlog::warn("control {} ({}): {}", peer_, who(), reason);
    if (!transport_ready_) return close();  // no writes while the TLS handshake runs
    send(protocol::Error{code, reason});
    close_after_flush_ = true;
    if (!writing_) close();
  }

  void close() override {
    if (closed_) return;
    closed_ = true;
    timer_.cancel();
    ack_timer_.cancel();
    idle_timer_.cancel();
    close_stream(stream_);
    if (op_) ctx_->operators.remove(op_->id, "control session closed");
  }

  std::uint64_t dropped() const override { return queue_.dropped(); }

 private:
  std::string who() const { return log_name_.empty() ? "no hello yet" : log_name_; }

  void write_next() {
    if (queue_.empty()) {
      if (close_after_flush_) close();
      return;
    }
    writing_ = true;
    auto self = this->shared_from_this();
    asio::async_write(stream_, asio::buffer(*queue_.front()), [self](boost::system::error_code ec, std::size_t) {
      self->writing_ = false;
      self->queue_.pop_front();
      if (ec) {
        self->close();
        return;
      }
      self->write_next();
    });
  }

  asio::awaitable<protocol::ReadResult> read() {
    return protocol::async_read_message(stream_, ctx_->cfg.max_control_message_bytes, buffer_);
  }

  /// Refusal when no operator slot is free (checked before and after authentication).
  std::optional<std::string> full() const {
    if (ctx_->stopping) return "server is shutting down";
    if (ctx_->operators.size() >= ctx_->cfg.max_operators)
      return "server full (" + std::to_string(ctx_->cfg.max_operators) + " operators)";
    return std::nullopt;
  }

  asio::awaitable<void> run() {
    using namespace protocol;
    auto self = this->shared_from_this();
    // TLS first (its own time limit, server.handshake_timeout_s): a refused peer never reaches the
    // protocol. Nothing is written to the stream before it is done (fail() only closes until then).
    const TransportPeer tp = co_await transport_handshake(stream_, ctx_->transport);
    if (!tp.ok()) {
      ++ctx_->defences.tls_refusals;
      spdlog::warn("tls: refused {} on the control port: {}", peer_, tp.error);
      co_return close();
    }
    if (closed_) co_return;
    transport_ready_ = true;
    certificate_ = tp.identity;
    // The protocol handshake must finish in time, or the connection is dropped.
    timer_.expires_after(std::chrono::milliseconds(static_cast<int>(ctx_->cfg.handshake_timeout_s * 1000)));
    timer_.async_wait([self](boost::system::error_code ec) {
      if (!ec && !self->op_) self->fail(ErrorCode::bad_message, "handshake timed out");
    });

    ReadResult r = co_await read();
    if (!r.ok()) co_return r.closed ? close() : fail(ErrorCode::bad_message, "bad first message: " + r.error());
    const auto* hello = std::get_if<Hello>(&std::get<Message>(r.value));
    if (!hello)
      co_return fail(ErrorCode::bad_message, "expected hello, got " + std::string(to_string(type_of(std::get<Message>(r.value)))));
    name_ = hello->client_name;
    log_name_ = "'" + printable(name_) + "'";
    if (hello->version != kProtocolVersion)
      co_return fail(ErrorCode::version_mismatch, "client speaks protocol " + std::to_string(hello->version) +
                                                      ", server " + std::to_string(kProtocolVersion));
    if (auto why = full()) co_return fail(ErrorCode::server_full, *why);

    Nonce nonce{};
    if (ctx_->key.enabled()) {
      nonce = random_nonce();
      send(AuthChallenge{nonce});
      r = co_await read();
      if (!r.ok()) co_return r.closed ? close() : fail(ErrorCode::bad_message, r.error());
      const auto* resp = std::get_if<AuthResponse>(&std::get<Message>(r.value));
      if (!resp || !equal(resp->mac, auth_mac(ctx_->key, nonce, name_)))
        co_return fail(ErrorCode::auth_failed, "authentication failed (wrong key)");
      // Checked again: the slots may have filled while this peer was answering the challenge.
      if (auto why = full()) co_return fail(ErrorCode::server_full, *why);
    }

    const auto profiles = ctx_->profiles.current();
    std::string profile = ctx_->cfg.profile;
    if (!hello->requested_profile.empty()) {
      if (!profiles->count(hello->requested_profile))
        co_return fail(ErrorCode::unknown_profile, "unknown profile '" + printable(hello->requested_profile) + "'");
      profile = hello->requested_profile;
    }

    // From here to the registration nothing awaits: the operator count checked above still holds.
    op_ = ctx_->operators.create();
    op_->auth_nonce = nonce;
    op_->name = log_name_;
    op_->certificate = certificate_;
    op_->peer = peer_;
    op_->control = std::static_pointer_cast<ControlLink>(this->shared_from_this());
    op_->profile = profile;
    op_->streams.resize(ctx_->cfg.max_regions);
    ctx_->operators.add(op_);
    timer_.cancel();

    Welcome w;
    w.session_id = op_->id;
    w.server_name = ctx_->cfg.name;
    for (unsigned k = 0; k < ctx_->cfg.max_regions; ++k)
      w.region_ports.push_back(static_cast<std::uint16_t>(ctx_->cfg.port + 1 + k));
    w.profile = profile;
    for (const auto& [n, _] : *profiles) w.profiles.push_back(n);
    w.server_time_ns = system_now_ns();
    w.stream_secret = op_->stream_secret;
    if (const auto snap = ctx_->map->latest()) {
      for (int a = 0; a < 3; ++a) {
        w.scene_min_m[a] = snap->bounds_min[a];
        w.scene_max_m[a] = snap->bounds_max[a];
      }
    }
    send(w);
    spdlog::info("operator {} from {} connected: session {}, profile {}{}", log_name_, peer_, op_->id, profile,
                 certificate_.empty() ? std::string() : ", certificate '" + certificate_ + "'");
    ctx_->start_pipeline(op_);
    arm_idle_timer();

    while (!closed_ && !close_after_flush_) {
      r = co_await read();
      last_rx_ = std::chrono::steady_clock::now();
      if (!r.ok()) {
        if (r.closed) {
          // A TLS record that fails its integrity check (tampered with, replayed) ends the session too.
          if (r.error().find("bad record mac") != std::string::npos)
            spdlog::warn("tls: operator {} ({}): a record failed its integrity check ({}), closing", log_name_, peer_, r.error());
          else
            spdlog::info("operator {} ({}) disconnected", log_name_, peer_);
          close();
        } else {
          fail(ErrorCode::bad_message, r.error());
        }
        co_return;
      }
      handle(std::get<Message>(r.value));
    }
  }

  /// Closes a session that sent nothing for server.idle_timeout_s (a client pings every second):
  /// a silent peer does not hold an operator slot.
  void arm_idle_timer() {
    const auto timeout = std::chrono::milliseconds(static_cast<std::int64_t>(ctx_->cfg.idle_timeout_s * 1000));
    idle_timer_.expires_at(last_rx_ + timeout);
    idle_timer_.async_wait([self = this->shared_from_this(), timeout](boost::system::error_code ec) {
      if (ec || self->closed_) return;
      if (std::chrono::steady_clock::now() - self->last_rx_ >= timeout) {
        ++self->ctx_->defences.idle_disconnects;
        return self->fail(protocol::ErrorCode::bad_message, "idle for " + std::to_string(self->ctx_->cfg.idle_timeout_s) +
                                                                " s (server.idle_timeout_s), closing");
      }
      self->arm_idle_timer();
    });
  }

  void handle(const protocol::Message& m) {
    using namespace protocol;
    if (const auto* g = std::get_if<GazeSample>(&m)) {
      // Checked for the domain before it can reach the ray cast or the partition.
      std::optional<MapBox> box;
      if (const auto snap = ctx_->map->latest())
        box = MapBox{{snap->bounds_min[0], snap->bounds_min[1], snap->bounds_min[2]},
                     {snap->bounds_max[0], snap->bounds_max[1], snap->bounds_max[2]}};
      if (auto why = check_gaze(*g, box, ctx_->cfg.max_eye_distance_m)) {
        ++ctx_->defences.refused_gaze;
        return fail(ErrorCode::bad_message, "gaze sample " + std::to_string(g->sequence) + ": " + *why);
      }
      GazeSample clean = *g;
      clean.gaze_direction = *unit_direction(g->gaze_direction);
      std::lock_guard lk(op_->mutex);
      if (!op_->gaze || g->sequence > op_->gaze->sequence) op_->gaze = clean;  // out-of-order samples are stale
    } else if (const auto* p = std::get_if<ProfileSwitch>(&m)) {
      if (!ctx_->profiles.contains(p->profile)) {
        send(Error{ErrorCode::unknown_profile, "unknown profile '" + printable(p->profile) + "'"});
        return;
      }
      std::lock_guard lk(op_->mutex);
      op_->profile = p->profile;
      spdlog::info("operator {} switched to profile {}", log_name_, p->profile);
    } else if (const auto* ping = std::get_if<ClockPing>(&m)) {
      const std::int64_t t2 = system_now_ns();
      send(ClockPong{ping->t1_ns, t2, system_now_ns()});
      clock_.add_ping(ping->t1_ns, t2);
      if (auto* a = ctx_->arbiter()) a->set_clock_offset(op_->robot_id, clock_.offset_ns());
    } else if (const auto* fb = std::get_if<RateFeedback>(&m)) {
      // Untrusted: the gate in OperatorRate rate-limits and checks it; without rate control it is
      // ignored (a client may send it to any server).
      std::lock_guard lk(op_->rate_mutex);
      if (op_->rate)
        op_->rate->on_feedback(steady_now_ns(), {static_cast<double>(fb->received_bytes),
                                                 static_cast<double>(fb->frames_released),
                                                 static_cast<double>(fb->frames_complete),
                                                 static_cast<double>(fb->m2p_p50_ms),
                                                 static_cast<double>(fb->dispersion_MBps) * 1e6});
    } else if (const auto* pr = std::get_if<ProbeReport>(&m)) {
      // Untrusted: only the answer to the train in flight counts, bounded by what was sent.
      std::lock_guard lk(op_->rate_mutex);
      if (op_->rate) {
        const int before = op_->rate->quality_level();
        if (op_->rate->on_probe_report(steady_now_ns(), pr->probe_id, pr->bytes, pr->span_ns)) {
          spdlog::debug("operator {}: capacity probe {}: {:.2f} MB/s measured, level {} -> {}, estimate {:.2f} MB/s", log_name_,
                        pr->probe_id, op_->rate->probe_MBps(), before, op_->rate->quality_level(), op_->rate->estimate_MBps());
          // BBR paces each region socket at its own old estimate, which an app-limited stream
          // never raised: after a jump its start-up finds the path's rate within a few round trips
          // (bbr: start-up doubles its rate each round trip while it has data to send).
          if (op_->rate->quality_level() < before && ctx_->stream_congestion == "bbr")
            for (auto& s : op_->streams)
              if (s) s->restart_congestion(ctx_->stream_congestion);
        }
      }
    } else if (std::holds_alternative<Goodbye>(m)) {
      spdlog::info("operator {} said goodbye", log_name_);
      close();
    } else if (std::holds_alternative<RobotCommandMsg>(m) || std::holds_alternative<RobotControl>(m)) {
      handle_robot(m);
    } else {
      fail(ErrorCode::bad_message, std::string("unexpected ") + to_string(type_of(m)) + " on the control session");
    }
  }

  void handle_robot(const protocol::Message& m) {
    using namespace protocol;
    auto* arbiter = ctx_->arbiter();
    if (!arbiter) return send(Error{ErrorCode::robot_refused, "this server drives no robot"});
    if (const auto* rc = std::get_if<RobotControl>(&m)) {
      const auto reply = rc->acquire ? arbiter->request_control(op_->robot_id, system_now_ns())
                                     : arbiter->release_control(op_->robot_id, system_now_ns());
      if (reply == robot::ControlReply::kRefused) {
        spdlog::warn("operator {} refused robot control: another operator holds it", log_name_);
        send(Error{ErrorCode::robot_refused, "another operator holds control of the robot"});
      } else if (reply == robot::ControlReply::kGranted) {
        spdlog::info("operator {} holds robot control", log_name_);
      }
      return;
    }
    const auto outcome = arbiter->submit(op_->robot_id, std::get<RobotCommandMsg>(m), system_now_ns());
    // Answer the pilot with the state that reflects this command as soon as the 1 kHz control loop
    // has integrated it, instead of at the next 100 Hz broadcast.
    if ((outcome == robot::CommandOutcome::kApplied || outcome == robot::CommandOutcome::kAppliedClamped) &&
        !ack_pending_) {
      ack_pending_ = true;
      ack_timer_.expires_after(std::chrono::microseconds(1100));
      ack_timer_.async_wait([self = this->shared_from_this()](boost::system::error_code ec) {
        self->ack_pending_ = false;
        if (ec || self->closed_ || !self->op_) return;
        self->send(fovea::robot::state_for_recipient(self->ctx_->arbiter()->snapshot(system_now_ns()), self->op_->robot_id));
      });
    }
  }

  Stream stream_;
  std::shared_ptr<ServerContext> ctx_;
  std::string peer_, name_, log_name_;  // name_ as sent (the auth MAC covers it), log_name_ quoted and escaped
  std::string certificate_;             ///< the peer certificate's CN (printable) under TLS, else empty
  bool transport_ready_ = false;        ///< the transport handshake is done: writes may start
  asio::steady_timer timer_, ack_timer_, idle_timer_;
  std::chrono::steady_clock::time_point last_rx_ = std::chrono::steady_clock::now();
  bool ack_pending_ = false;
  std::vector<std::uint8_t> buffer_;
  protocol::SendQueue queue_;
  bool writing_ = false, closed_ = false, close_after_flush_ = false;
  protocol::ClockOffsetEstimator clock_;  ///< operator − server, from its clock pings
  std::shared_ptr<Operator> op_;
};

}  // namespace fovea::server::net
