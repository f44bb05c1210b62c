#include "fovea/server/net/server.hpp"

#include <spdlog/spdlog.h>

#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio.hpp>
#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>

#include <chrono>
#include <deque>
#include <filesystem>
#include <future>
#include <map>
#include <mutex>
#include <set>
#include <nlohmann/json.hpp>
#include <thread>

#include "fovea/common/codec/codec.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/common/protocol/asio_framing.hpp"
#include "fovea/common/protocol/auth.hpp"
#include "fovea/common/protocol/clock_offset.hpp"
#include "fovea/common/protocol/send_queue.hpp"
#include "fovea/common/protocol/validate.hpp"
#include "fovea/server/gaze/raycaster.hpp"
#include "fovea/server/progress.hpp"
#include "fovea/server/robot/arbiter.hpp"
#include "fovea/server/robot/simulated_panda.hpp"

namespace fovea::server {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace fovea::protocol;

namespace {

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string peer_of(const tcp::socket& s) {
  boost::system::error_code ec;
  const auto ep = s.remote_endpoint(ec);
  return ec ? std::string("?") : ep.address().to_string() + ":" + std::to_string(ep.port());
}

/// A profile ready to run: the parsed profile and its codec.
struct LoadedProfile {
  Profile profile;
  std::shared_ptr<const codec::Codec> codec;
};
using ProfileSet = std::map<std::string, std::shared_ptr<const LoadedProfile>>;

struct OutChunk {
  std::vector<std::uint8_t> prefix;
  std::shared_ptr<const std::vector<std::uint8_t>> data;
};

}  // namespace

struct Operator;
class ControlSession;

/// One region's TCP stream to one operator. Latest-wins: while a chunk is being written, a newer one
/// replaces the waiting one (the replaced one is dropped and counted), so lag never grows.
/// All members are touched on the io thread only.
class RegionStream : public std::enable_shared_from_this<RegionStream> {
 public:
  RegionStream(tcp::socket s, std::uint8_t index) : socket_(std::move(s)), index_(index) {}

  void start_watch() {
    // The client sends nothing after its stream hello: any byte or EOF ends the stream.
    auto self = shared_from_this();
    socket_.async_read_some(asio::buffer(probe_), [self](boost::system::error_code ec, std::size_t) {
      if (!self->closed_) {
        if (!ec) spdlog::warn("region stream {} from {}: unexpected bytes, closing", self->index_, peer_of(self->socket_));
        self->close();
      }
    });
  }

  void offer(std::shared_ptr<const OutChunk> c) {
    if (closed_) return;
    if (writing_) {
      if (pending_) ++dropped_;
      pending_ = std::move(c);
      return;
    }
    write(std::move(c));
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    boost::system::error_code ec;
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
  }
  bool closed() const { return closed_; }
  std::uint64_t dropped() const { return dropped_; }
  std::uint64_t bytes() const { return bytes_; }
  std::uint64_t sent() const { return sent_; }

 private:
  void write(std::shared_ptr<const OutChunk> c) {
    writing_ = true;
    current_ = std::move(c);
    const std::array<asio::const_buffer, 2> bufs{asio::buffer(current_->prefix), asio::buffer(*current_->data)};
    auto self = shared_from_this();
    asio::async_write(socket_, bufs, [self](boost::system::error_code ec, std::size_t n) {
      self->writing_ = false;
      self->current_.reset();
      if (ec) {
        self->close();
        return;
      }
      self->bytes_ += n;
      ++self->sent_;
      if (self->pending_) self->write(std::exchange(self->pending_, nullptr));
    });
  }

  tcp::socket socket_;
  std::uint8_t index_;
  std::array<std::uint8_t, 1> probe_{};
  std::shared_ptr<const OutChunk> current_, pending_;
  bool writing_ = false, closed_ = false;
  std::uint64_t dropped_ = 0, bytes_ = 0, sent_ = 0;
};

/// One operator: its gaze, its profile, its pipeline thread and its streams.
struct Operator {
  std::uint64_t id = 0;
  fovea::robot::OperatorId robot_id = 0;  ///< small id for the robot arbiter
  protocol::ClockOffsetEstimator clock;  ///< operator − server, from its clock pings
  std::string name, peer;  ///< name as printable() for logs
  Nonce auth_nonce{};      ///< the challenge of this session's authentication (zeros without)
  Mac stream_secret{};     ///< random per session, sent only in the Welcome
  std::weak_ptr<ControlSession> control;
  std::vector<std::shared_ptr<RegionStream>> streams;  // io thread only

  std::mutex mutex;  // guards gaze and profile
  std::optional<GazeSample> gaze;
  std::string profile;

  std::atomic<bool> stop{false};
  std::atomic<std::uint64_t> frames{0};
  std::atomic<std::uint64_t> points_out{0};
  /// Frames handed to the io thread and not yet delivered; beyond kMaxFramesInFlight the pipeline
  /// skips a frame (counted) instead of queueing it: latest wins there too.
  std::atomic<int> frames_in_flight{0};
  std::atomic<std::uint64_t> frames_skipped{0};
  std::thread pipeline;
  std::atomic<bool> pipeline_done{false};  ///< set when pipeline_loop returns

  /// Table V's server stages not in the manifest, summed over the frames sent (pipeline thread
  /// writes, the stats timer reads).
  struct StageTimes {
    double read_ms = 0, fusion_ms = 0, ray_cast_ms = 0;
    std::uint64_t frames = 0;
  };
  std::mutex stage_mutex;
  StageTimes stages;
};

struct Server::Impl : std::enable_shared_from_this<Server::Impl> {
  ServerConfig cfg;
  std::shared_ptr<MapSource> map;
  Key key;
  asio::io_context ioc;
  asio::thread_pool encoders;
  tcp::acceptor control_acceptor{ioc};
  std::vector<std::unique_ptr<tcp::acceptor>> region_acceptors;
  asio::signal_set signals{ioc};
  asio::steady_timer stats_timer{ioc};
  asio::steady_timer robot_timer{ioc};
  std::unique_ptr<robot::SimulatedPanda> panda;
  std::unique_ptr<robot::RobotArbiter> arbiter;
  fovea::robot::OperatorId next_robot_id = 0;

  std::mutex profiles_mutex;
  std::shared_ptr<const ProfileSet> profiles;

  std::map<std::uint64_t, std::shared_ptr<Operator>> operators;  // io thread only
  /// Pipelines of removed operators, joined once they have returned (a join never waits for a
  /// frame in progress on the io thread: connection churn must not stall the other operators).
  struct Finished {
    std::shared_ptr<Operator> op;
    std::thread thread;
  };
  std::vector<Finished> finished_pipelines;  // io thread only
  void join_finished(bool all) {
    std::erase_if(finished_pipelines, [all](Finished& f) {
      if (!all && !f.op->pipeline_done) return false;
      f.thread.join();
      return true;
    });
  }
  std::vector<std::weak_ptr<ControlSession>> sessions;             // io thread only
  std::set<tcp::socket*> handshaking;                              // io thread only
  bool stopping = false;
  asio::steady_timer control_accept_backoff{ioc};
  std::vector<std::unique_ptr<asio::steady_timer>> region_accept_backoff;
  /// Server-wide counters of defended events (io thread), in every operator's statistics.
  struct Defences {
    std::uint64_t accept_errors = 0, refused_stream_hellos = 0, slow_peer_disconnects = 0, refused_gaze = 0,
                  idle_disconnects = 0, session_failures = 0;
  } defences;
  std::atomic<bool> running{false};
  ServerProgress progress{cfg.progress_interval_s, map};  // the line for a person (stats timer)

  Impl(ServerConfig c, std::shared_ptr<MapSource> m) : cfg(std::move(c)), map(std::move(m)), encoders(cfg.encode_threads) {
    if (!cfg.auth_key_file.empty()) key = load_key_file(cfg.auth_key_file);
    profiles = load_profiles();
    if (!profiles->count(cfg.profile))
      throw_input_error("pipeline.profile", "profile '" + cfg.profile + "' not found in " + cfg.profiles_dir);
    if (cfg.robot_enabled) {
      panda = std::make_unique<robot::SimulatedPanda>();
      arbiter = std::make_unique<robot::RobotArbiter>(*panda, cfg.robot);
      // The 1 kHz simulation thread also runs the watchdog, so a stop never waits for the network.
      panda->start_realtime([a = arbiter.get()](std::int64_t) { a->tick(now_ns()); });
    }
  }
  ~Impl() {
    if (panda) panda->stop_realtime();
  }

  std::shared_ptr<const ProfileSet> load_profiles() const {
    namespace fs = std::filesystem;
    auto set = std::make_shared<ProfileSet>();
    if (!fs::is_directory(cfg.profiles_dir)) throw_input_error(cfg.profiles_dir, "profiles directory not found");
    std::optional<CodecSpec> override_spec;
    if (!cfg.codec.empty()) override_spec = parse_codec_spec(cfg.codec, "pipeline.codec");
    for (const auto& e : fs::directory_iterator(cfg.profiles_dir)) {
      if (e.path().extension() != ".yaml") continue;
      auto lp = std::make_shared<LoadedProfile>();
      lp->profile = load_profile(e.path().string());
      if (lp->profile.regions.size() > cfg.max_regions)
        throw_input_error(e.path().string(), "has " + std::to_string(lp->profile.regions.size()) +
                                                 " regions, more than server.max_regions = " +
                                                 std::to_string(cfg.max_regions));
      if (override_spec) lp->profile.codec = *override_spec;
      lp->codec = codec::make_codec(lp->profile.codec, override_spec ? "pipeline.codec" : e.path().string());
      (*set)[lp->profile.name] = lp;
    }
    if (set->empty()) throw_input_error(cfg.profiles_dir, "no profiles (*.yaml) found");
    return set;
  }

  std::shared_ptr<const ProfileSet> current_profiles() {
    std::lock_guard lk(profiles_mutex);
    return profiles;
  }

  void reload_profiles() {
    try {
      auto fresh = load_profiles();
      std::lock_guard lk(profiles_mutex);
      profiles = std::move(fresh);
      spdlog::info("profiles reloaded from {} ({} profiles)", cfg.profiles_dir, profiles->size());
    } catch (const std::exception& e) {
      spdlog::error("profile reload failed, keeping the old ones: {}", e.what());
    }
  }

  void bind(tcp::acceptor& a, std::uint16_t port) {
    const tcp::endpoint ep(asio::ip::make_address(cfg.listen_address), port);
    a.open(ep.protocol());
    a.set_option(tcp::acceptor::reuse_address(true));
    a.bind(ep);
    a.listen();
  }

  void configure(tcp::socket& s) {
    boost::system::error_code ec;
    s.set_option(tcp::no_delay(true), ec);
    s.set_option(asio::socket_base::send_buffer_size(cfg.socket_send_buffer_bytes), ec);
    // The socket reports writable only while little is still unsent, so a chunk waits in our
    // latest-wins slot (where a newer one can replace it) instead of in the kernel's queue.
    const int lowat = cfg.notsent_lowat_bytes;
    ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_NOTSENT_LOWAT, &lowat, sizeof lowat);
  }

  void start();
  void arm_signals();
  void accept_control();
  void accept_region(std::uint8_t k);
  /// After an accept error: logs it, waits (100 ms, doubling to 2 s while errors repeat: EMFILE
  /// clears when descriptors are released) and calls `retry`. Never gives up while serving.
  void accept_failed(const char* what, const boost::system::error_code& ec, asio::steady_timer& timer, unsigned& streak,
                     std::function<void()> retry);
  unsigned control_accept_streak = 0;
  std::vector<unsigned> region_accept_streak;
  asio::awaitable<void> region_handshake(tcp::socket s, std::uint8_t k);
  void remove_operator(std::uint64_t id, const std::string& why);
  void pipeline_loop(std::shared_ptr<Operator> op);
  void pipeline_frames(const std::shared_ptr<Operator>& op);
  /// Frames of one operator waiting for the io thread; more are skipped (counted), not queued.
  static constexpr int kMaxFramesInFlight = 2;
  void publish_stats();
  void publish_robot_state();
  void shutdown();
};

/// The control session of one operator: handshake, authentication, then gaze, profile switches and
/// clock pings in; welcome, manifests, statistics and errors out. One write in flight; the queue is
/// bounded (SendQueue: frame manifests, statistics and robot states are dropped first when a client
/// stops reading; a peer that lets even the replies pile up is disconnected).
class ControlSession : public std::enable_shared_from_this<ControlSession> {
 public:
  ControlSession(tcp::socket s, std::shared_ptr<Server::Impl> srv)
      : socket_(std::move(s)),
        srv_(std::move(srv)),
        peer_(peer_of(socket_)),
        timer_(socket_.get_executor()),
        ack_timer_(socket_.get_executor()),
        idle_timer_(socket_.get_executor()) {}

  void start() {
    // The error boundary of this operator: whatever escapes the session's coroutine ends this
    // session (logged, an Error to the peer), never the process.
    asio::co_spawn(socket_.get_executor(), [self = shared_from_this()] { return self->run(); },
                   [self = shared_from_this()](std::exception_ptr e) {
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

  /// Ends the session after a failure on the server's side (an exception in its coroutine or in
  /// its pipeline thread).
  void internal_failure(const std::string& what) {
    ++srv_->defences.session_failures;
    spdlog::error("control {} ({}): session failed: {}", peer_, log_name_.empty() ? "no hello yet" : log_name_, what);
    fail(ErrorCode::internal, "internal error, session closed: " + what);
  }

  void send(const Message& m, bool droppable = false) { send_bytes(std::make_shared<std::vector<std::uint8_t>>(encode(m)), droppable); }
  void send_bytes(std::shared_ptr<const std::vector<std::uint8_t>> bytes, bool droppable) {
    if (closed_) return;
    if (queue_.push(std::move(bytes), droppable) == SendQueue::Push::overflow) {
      ++srv_->defences.slow_peer_disconnects;
      spdlog::warn("control {} ({}): does not read its control session ({} messages, {} bytes queued), disconnecting",
                   peer_, log_name_.empty() ? "no hello yet" : log_name_, queue_.size(), queue_.bytes());
      close();
      return;
    }
    if (!writing_) write_next();
  }

  /// Sends an error (best effort) and closes.
  void fail(ErrorCode code, const std::string& reason) {
    if (closed_ || close_after_flush_) return;  // one reason per session
    spdlog::warn("control {} ({}): {}", peer_, log_name_.empty() ? "no hello yet" : log_name_, reason);
    send(Error{code, reason});
    close_after_flush_ = true;
    if (!writing_) close();
  }

  void close() {
    if (closed_) return;
    closed_ = true;
    boost::system::error_code ec;
    timer_.cancel();
    ack_timer_.cancel();
    idle_timer_.cancel();
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
    if (op_) srv_->remove_operator(op_->id, "control session closed");
  }

  std::uint64_t dropped() const { return queue_.dropped(); }

 private:
  void write_next() {
    if (queue_.empty()) {
      if (close_after_flush_) close();
      return;
    }
    writing_ = true;
    auto self = shared_from_this();
    asio::async_write(socket_, asio::buffer(*queue_.front()), [self](boost::system::error_code ec, std::size_t) {
      self->writing_ = false;
      self->queue_.pop_front();
      if (ec) {
        self->close();
        return;
      }
      self->write_next();
    });
  }

  asio::awaitable<ReadResult> read() { return async_read_message(socket_, srv_->cfg.max_control_message_bytes, buffer_); }

  asio::awaitable<void> run() {
    auto self = shared_from_this();
    // The handshake must finish in time, or the connection is dropped.
    timer_.expires_after(std::chrono::milliseconds(static_cast<int>(srv_->cfg.handshake_timeout_s * 1000)));
    timer_.async_wait([self](boost::system::error_code ec) {
      if (!ec && !self->op_) self->fail(ErrorCode::bad_message, "handshake timed out");
    });

    ReadResult r = co_await read();
    if (!r.ok()) co_return r.closed ? close() : fail(ErrorCode::bad_message, "bad first message: " + r.error());
    const auto* hello = std::get_if<Hello>(&std::get<Message>(r.value));
    if (!hello) co_return fail(ErrorCode::bad_message, "expected hello, got " + std::string(to_string(type_of(std::get<Message>(r.value)))));
    name_ = hello->client_name;
    log_name_ = "'" + printable(name_) + "'";
    if (hello->version != kProtocolVersion)
      co_return fail(ErrorCode::version_mismatch, "client speaks protocol " + std::to_string(hello->version) +
                                                      ", server " + std::to_string(kProtocolVersion));
    if (srv_->stopping) co_return fail(ErrorCode::server_full, "server is shutting down");
    if (srv_->operators.size() >= srv_->cfg.max_operators)
      co_return fail(ErrorCode::server_full, "server full (" + std::to_string(srv_->cfg.max_operators) + " operators)");

    Nonce nonce{};
    if (srv_->key.enabled()) {
      nonce = random_nonce();
      send(AuthChallenge{nonce});
      r = co_await read();
      if (!r.ok()) co_return r.closed ? close() : fail(ErrorCode::bad_message, r.error());
      const auto* resp = std::get_if<AuthResponse>(&std::get<Message>(r.value));
      if (!resp || !equal(resp->mac, auth_mac(srv_->key, nonce, name_)))
        co_return fail(ErrorCode::auth_failed, "authentication failed (wrong key)");
      // Checked again: the slots may have filled while this peer was answering the challenge.
      if (srv_->stopping) co_return fail(ErrorCode::server_full, "server is shutting down");
      if (srv_->operators.size() >= srv_->cfg.max_operators)
        co_return fail(ErrorCode::server_full, "server full (" + std::to_string(srv_->cfg.max_operators) + " operators)");
    }

    const auto profiles = srv_->current_profiles();
    std::string profile = srv_->cfg.profile;
    if (!hello->requested_profile.empty()) {
      if (!profiles->count(hello->requested_profile))
        co_return fail(ErrorCode::unknown_profile, "unknown profile '" + printable(hello->requested_profile) + "'");
      profile = hello->requested_profile;
    }

    // From here to the insertion nothing awaits: the operator count checked above still holds.
    op_ = std::make_shared<Operator>();
    do op_->id = random_session_id();
    while (srv_->operators.count(op_->id));
    op_->auth_nonce = nonce;
    op_->stream_secret = random_secret();
    op_->robot_id = ++srv_->next_robot_id;
    op_->name = log_name_;
    op_->peer = peer_;
    op_->control = weak_from_this();
    op_->profile = profile;
    op_->streams.resize(srv_->cfg.max_regions);
    srv_->operators[op_->id] = op_;
    timer_.cancel();

    Welcome w;
    w.session_id = op_->id;
    w.server_name = srv_->cfg.name;
    for (unsigned k = 0; k < srv_->cfg.max_regions; ++k) w.region_ports.push_back(static_cast<std::uint16_t>(srv_->cfg.port + 1 + k));
    w.profile = profile;
    for (const auto& [n, _] : *profiles) w.profiles.push_back(n);
    w.server_time_ns = now_ns();
    w.stream_secret = op_->stream_secret;
    if (const auto snap = srv_->map->latest()) {
      for (int a = 0; a < 3; ++a) {
        w.scene_min_m[a] = snap->bounds_min[a];
        w.scene_max_m[a] = snap->bounds_max[a];
      }
    }
    send(w);
    spdlog::info("operator {} from {} connected: session {}, profile {}", log_name_, peer_, op_->id, profile);
    op_->pipeline = std::thread([srv = srv_, op = op_] { srv->pipeline_loop(op); });
    arm_idle_timer();

    while (!closed_ && !close_after_flush_) {
      r = co_await read();
      last_rx_ = std::chrono::steady_clock::now();
      if (!r.ok()) {
        if (r.closed) {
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
    const auto timeout = std::chrono::milliseconds(static_cast<std::int64_t>(srv_->cfg.idle_timeout_s * 1000));
    idle_timer_.expires_at(last_rx_ + timeout);
    idle_timer_.async_wait([self = shared_from_this(), timeout](boost::system::error_code ec) {
      if (ec || self->closed_) return;
      if (std::chrono::steady_clock::now() - self->last_rx_ >= timeout) {
        ++self->srv_->defences.idle_disconnects;
        return self->fail(ErrorCode::bad_message, "idle for " + std::to_string(self->srv_->cfg.idle_timeout_s) +
                                                      " s (server.idle_timeout_s), closing");
      }
      self->arm_idle_timer();
    });
  }

  void handle(const Message& m) {
    if (const auto* g = std::get_if<GazeSample>(&m)) {
      // Checked for the domain before it can reach the ray cast or the partition.
      std::optional<MapBox> box;
      if (const auto snap = srv_->map->latest())
        box = MapBox{{snap->bounds_min[0], snap->bounds_min[1], snap->bounds_min[2]},
                     {snap->bounds_max[0], snap->bounds_max[1], snap->bounds_max[2]}};
      if (auto why = check_gaze(*g, box, srv_->cfg.max_eye_distance_m)) {
        ++srv_->defences.refused_gaze;
        return fail(ErrorCode::bad_message, "gaze sample " + std::to_string(g->sequence) + ": " + *why);
      }
      GazeSample clean = *g;
      clean.gaze_direction = *unit_direction(g->gaze_direction);
      std::lock_guard lk(op_->mutex);
      if (!op_->gaze || g->sequence > op_->gaze->sequence) op_->gaze = clean;  // out-of-order samples are stale
    } else if (const auto* p = std::get_if<ProfileSwitch>(&m)) {
      if (!srv_->current_profiles()->count(p->profile)) {
        send(Error{ErrorCode::unknown_profile, "unknown profile '" + printable(p->profile) + "'"});
        return;
      }
      std::lock_guard lk(op_->mutex);
      op_->profile = p->profile;
      spdlog::info("operator {} switched to profile {}", log_name_, p->profile);
    } else if (const auto* ping = std::get_if<ClockPing>(&m)) {
      const std::int64_t t2 = now_ns();
      send(ClockPong{ping->t1_ns, t2, now_ns()});
      op_->clock.add_ping(ping->t1_ns, t2);
      if (srv_->arbiter) srv_->arbiter->set_clock_offset(op_->robot_id, op_->clock.offset_ns());
    } else if (std::holds_alternative<Goodbye>(m)) {
      spdlog::info("operator {} said goodbye", log_name_);
      close();
    } else if (std::holds_alternative<RobotCommandMsg>(m) || std::holds_alternative<RobotControl>(m)) {
      if (!srv_->arbiter) return send(Error{ErrorCode::robot_refused, "this server drives no robot"});
      if (const auto* rc = std::get_if<RobotControl>(&m)) {
        const auto reply = rc->acquire ? srv_->arbiter->request_control(op_->robot_id, now_ns())
                                       : srv_->arbiter->release_control(op_->robot_id, now_ns());
        if (reply == robot::ControlReply::kRefused) {
          spdlog::warn("operator {} refused robot control: another operator holds it", log_name_);
          send(Error{ErrorCode::robot_refused, "another operator holds control of the robot"});
        } else if (reply == robot::ControlReply::kGranted) {
          spdlog::info("operator {} holds robot control", log_name_);
        }
      } else {
        const auto outcome = srv_->arbiter->submit(op_->robot_id, std::get<RobotCommandMsg>(m), now_ns());
        // Answer the pilot with the state that reflects this command as soon as the 1 kHz
        // simulation has integrated it, instead of at the next 100 Hz broadcast.
        if ((outcome == robot::CommandOutcome::kApplied || outcome == robot::CommandOutcome::kAppliedClamped) &&
            !ack_pending_) {
          ack_pending_ = true;
          ack_timer_.expires_after(std::chrono::microseconds(1100));
          ack_timer_.async_wait([self = shared_from_this()](boost::system::error_code ec) {
            self->ack_pending_ = false;
            if (ec || self->closed_ || !self->op_) return;
            self->send(fovea::robot::state_for_recipient(self->srv_->arbiter->snapshot(now_ns()), self->op_->robot_id), true);
          });
        }
      }
    } else {
      fail(ErrorCode::bad_message, std::string("unexpected ") + to_string(type_of(m)) + " on the control session");
    }
  }

  tcp::socket socket_;
  std::shared_ptr<Server::Impl> srv_;
  std::string peer_, name_, log_name_;  // name_ as sent (the auth MAC covers it), log_name_ quoted and escaped
  asio::steady_timer timer_, ack_timer_, idle_timer_;
  std::chrono::steady_clock::time_point last_rx_ = std::chrono::steady_clock::now();
  bool ack_pending_ = false;
  std::vector<std::uint8_t> buffer_;
  SendQueue queue_;
  bool writing_ = false, closed_ = false, close_after_flush_ = false;
  std::shared_ptr<Operator> op_;
};

void Server::Impl::start() {
  bind(control_acceptor, cfg.port);
  for (unsigned k = 0; k < cfg.max_regions; ++k) {
    region_acceptors.push_back(std::make_unique<tcp::acceptor>(ioc));
    bind(*region_acceptors.back(), static_cast<std::uint16_t>(cfg.port + 1 + k));
  }
  region_accept_streak.assign(cfg.max_regions, 0);
  for (unsigned k = 0; k < cfg.max_regions; ++k) region_accept_backoff.push_back(std::make_unique<asio::steady_timer>(ioc));
  accept_control();
  for (unsigned k = 0; k < cfg.max_regions; ++k) accept_region(static_cast<std::uint8_t>(k));
  stats_timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.stats_interval_s * 1000)));
  stats_timer.async_wait([self = shared_from_this()](boost::system::error_code ec) {
    if (!ec) self->publish_stats();
  });
  if (arbiter) publish_robot_state();
}

void Server::Impl::publish_robot_state() {
  // Poll faster than the publication rate; the arbiter hands out a state when one is due.
  if (auto st = arbiter->poll_state(now_ns())) {
    for (auto& [id, op] : operators)
      if (auto c = op->control.lock()) c->send(fovea::robot::state_for_recipient(*st, op->robot_id), true);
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
    self->configure(s);
    auto session = std::make_shared<ControlSession>(std::move(s), self);
    self->sessions.push_back(session);
    session->start();
    self->accept_control();
  });
}

void Server::Impl::accept_region(std::uint8_t k) {
  region_acceptors[k]->async_accept([self = shared_from_this(), k](boost::system::error_code ec, tcp::socket s) {
    if (self->stopping || ec == asio::error::operation_aborted || !self->region_acceptors[k]->is_open()) return;
    if (ec) return self->accept_failed("region stream", ec, *self->region_accept_backoff[k], self->region_accept_streak[k],
                                       [self, k] { self->accept_region(k); });
    self->region_accept_streak[k] = 0;
    self->configure(s);
    asio::co_spawn(self->ioc, self->region_handshake(std::move(s), k), asio::detached);
    self->accept_region(k);
  });
}

asio::awaitable<void> Server::Impl::region_handshake(tcp::socket s, std::uint8_t k) {
  auto self = shared_from_this();
  const std::string peer = peer_of(s);
  asio::steady_timer timer(ioc);
  bool done = false;
  timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg.handshake_timeout_s * 1000)));
  timer.async_wait([&s, &done](boost::system::error_code ec) {
    if (!ec && !done) {
      boost::system::error_code ignored;
      s.close(ignored);
    }
  });
  if (stopping) co_return;
  handshaking.insert(&s);
  struct Untrack {
    std::set<tcp::socket*>& set;
    tcp::socket* s;
    ~Untrack() { set.erase(s); }
  } untrack{handshaking, &s};
  std::vector<std::uint8_t> buf;
  ReadResult r = co_await async_read_message(s, 1024, buf);
  done = true;
  timer.cancel();
  auto refuse = [&](const std::string& why) {
    ++defences.refused_stream_hellos;
    spdlog::warn("region stream {} from {}: {}", k, peer, why);
    boost::system::error_code ec;
    asio::write(s, asio::buffer(encode(Error{ErrorCode::bad_stream, why})), ec);
    s.close(ec);
  };
  if (!r.ok()) {
    if (!r.closed) refuse("bad stream hello: " + r.error());
    co_return;
  }
  const auto* h = std::get_if<StreamHello>(&std::get<Message>(r.value));
  if (!h) co_return refuse("expected stream_hello");
  if (h->region_index != k) co_return refuse("stream hello for region " + std::to_string(h->region_index) + " on region " + std::to_string(k) + "'s port");
  // Unknown session and wrong token get the same answer: a guesser learns nothing from it.
  const auto it = operators.find(h->session_id);
  if (it == operators.end() ||
      !equal(h->token, stream_token(key, it->second->auth_nonce, it->second->stream_secret, h->session_id, k)))
    co_return refuse("unknown session or bad stream token");
  auto& slot = it->second->streams[k];
  // One stream per region and session, for the session's life: a second hello never replaces it.
  if (slot) co_return refuse("region stream " + std::to_string(k) + " of this session is already attached");
  slot = std::make_shared<RegionStream>(std::move(s), k);
  slot->start_watch();
  spdlog::debug("operator {}: region stream {} connected", it->second->name, k);
}

void Server::Impl::remove_operator(std::uint64_t id, const std::string& why) {
  const auto it = operators.find(id);
  if (it == operators.end()) return;
  auto op = it->second;
  operators.erase(it);
  op->stop = true;
  if (arbiter) arbiter->operator_disconnected(op->robot_id, now_ns());  // the watchdog stops a pilot's robot
  for (auto& s : op->streams)
    if (s) s->close();
  if (op->pipeline.joinable()) finished_pipelines.push_back({op, std::move(op->pipeline)});
  spdlog::info("operator {} (session {}) removed: {}; {} frames sent", op->name, id, why, op->frames.load());
}

void Server::Impl::pipeline_loop(std::shared_ptr<Operator> op) {
  // The error boundary of this operator's pipeline thread: a failure ends this operator's session
  // (logged, an Error to its peer), never the process.
  try {
    pipeline_frames(op);
  } catch (const std::exception& e) {
    asio::post(ioc, [self = shared_from_this(), op, what = std::string(e.what())] {
      if (auto c = op->control.lock()) return c->internal_failure("pipeline: " + what);
      self->remove_operator(op->id, "pipeline failed: " + what);
    });
  }
  op->pipeline_done = true;
}

void Server::Impl::pipeline_frames(const std::shared_ptr<Operator>& op) {
  using clock = std::chrono::steady_clock;
  const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / cfg.frame_rate_hz));
  Foveator foveator;
  std::uint64_t frame_id = 0;
  auto next = clock::now();
  while (!op->stop) {
    std::this_thread::sleep_until(next);
    next += period;
    if (next < clock::now()) next = clock::now();  // never try to catch up: that is growing lag
    std::optional<GazeSample> gaze;
    std::string profile_name;
    {
      std::lock_guard lk(op->mutex);
      gaze = op->gaze;
      profile_name = op->profile;
    }
    if (!gaze) continue;  // nothing to foveate around yet
    const auto profiles = current_profiles();
    const auto pit = profiles->find(profile_name);
    if (pit == profiles->end()) continue;  // removed by a reload; the next switch fixes it
    const LoadedProfile& lp = *pit->second;
    const auto snap = map->latest();
    if (!snap) continue;
    if (op->frames_in_flight.load() >= kMaxFramesInFlight) {
      ++op->frames_skipped;
      continue;
    }
    const std::int64_t capture_ns = snap->capture_time_ns ? snap->capture_time_ns : now_ns();

    // Eq. 5: head position and gaze from Unreal's frame into the map frame O.
    const GazeRay ray{frames::point_O_from_U({gaze->head_position_cm[0], gaze->head_position_cm[1], gaze->head_position_cm[2]}),
                      frames::dir_O_from_U({gaze->gaze_direction[0], gaze->gaze_direction[1], gaze->gaze_direction[2]})};
    std::optional<GazeHit> hit;
    const auto t_cast = clock::now();
    if (snap->raycaster) hit = snap->raycaster->cast(ray.eye, ray.direction);
    const double ray_cast_ms = std::chrono::duration<double, std::milli>(clock::now() - t_cast).count();
    const FoveatedFrame& f = foveator.run(snap->points, ray, lp.profile, hit ? &hit->point : nullptr);

    // Encode the regions in parallel on the shared encoder pool.
    const auto t_enc = clock::now();
    const std::size_t n = f.regions.size();
    std::vector<std::future<std::shared_ptr<const std::vector<std::uint8_t>>>> jobs;
    for (std::size_t k = 0; k < n; ++k) {
      // Wrapped in a lambda: asio::post of a bare packaged_task would take its future itself.
      auto task = std::make_shared<std::packaged_task<std::shared_ptr<const std::vector<std::uint8_t>>()>>([&f, &lp, k] {
        return std::make_shared<const std::vector<std::uint8_t>>(
            codec::encode(*lp.codec, f.regions[k].points, {f.regions[k].voxel_size_m}));
      });
      jobs.push_back(task->get_future());
      asio::post(encoders, [task] { (*task)(); });
    }
    ++frame_id;
    FrameManifest manifest;
    manifest.frame_id = frame_id;
    manifest.capture_time_ns = capture_ns;
    manifest.gaze_sequence = gaze->sequence;
    manifest.profile = lp.profile.name;
    manifest.d0_m = static_cast<float>(f.d0.d0_m);
    if (hit) manifest.gaze_hit_m = std::array<float, 3>{float(hit->point.x()), float(hit->point.y()), float(hit->point.z())};
    manifest.partition_ms = static_cast<float>(f.partition_ms);
    manifest.sampling_ms = static_cast<float>(f.sampling_ms);
    const Eigen::Quaterniond q(snap->camera.linear());
    manifest.camera = {capture_ns, {snap->camera.translation().x(), snap->camera.translation().y(), snap->camera.translation().z()},
                       {q.x(), q.y(), q.z(), q.w()}};
    std::vector<std::shared_ptr<const OutChunk>> chunks(n);
    std::size_t points = 0;
    for (std::size_t k = 0; k < n; ++k) {
      auto data = jobs[k].get();
      const FoveatedRegion& reg = f.regions[k];
      RegionChunk h;
      h.frame_id = frame_id;
      h.region_index = static_cast<std::uint8_t>(k);
      h.region_count = static_cast<std::uint8_t>(n);
      h.capture_time_ns = capture_ns;
      h.gaze_sequence = gaze->sequence;
      h.codec_id = static_cast<std::uint8_t>(lp.codec->id());
      h.voxel_size_m = static_cast<float>(reg.voxel_size_m);
      h.point_count = static_cast<std::uint32_t>(reg.points.size());
      h.encoded_time_ns = now_ns();
      auto c = std::make_shared<OutChunk>();
      c->prefix = encode_region_chunk_prefix(h, *data);
      c->data = std::move(data);
      manifest.regions.push_back({h.point_count, static_cast<std::uint32_t>(c->data->size()), h.voxel_size_m,
                                  static_cast<float>(reg.spec->inner_deg), static_cast<float>(reg.spec->outer_deg)});
      points += reg.points.size();
      chunks[k] = std::move(c);
    }
    manifest.encoding_ms = std::chrono::duration<float, std::milli>(clock::now() - t_enc).count();
    op->frames++;
    op->points_out = points;
    {
      std::lock_guard lk(op->stage_mutex);
      op->stages.read_ms += snap->read_ms;
      op->stages.fusion_ms += snap->fusion_ms;
      op->stages.ray_cast_ms += ray_cast_ms;
      op->stages.frames++;
    }
    auto manifest_bytes = std::make_shared<const std::vector<std::uint8_t>>(encode(manifest));
    ++op->frames_in_flight;
    asio::post(ioc, [op, chunks = std::move(chunks), manifest_bytes] {
      --op->frames_in_flight;
      if (auto c = op->control.lock()) c->send_bytes(manifest_bytes, true);
      for (std::size_t k = 0; k < chunks.size() && k < op->streams.size(); ++k)
        if (op->streams[k]) op->streams[k]->offer(chunks[k]);
    });
  }
}

void Server::Impl::publish_stats() {
  join_finished(false);  // their operators are gone; they exit within a frame
  std::erase_if(sessions, [](const auto& w) { return w.expired(); });
  std::vector<OperatorTally> tallies;
  for (auto& [id, op] : operators) {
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
    // What the server refused or cut off since it started, over all peers.
    j["defences"] = {{"accept_errors", defences.accept_errors},
                     {"refused_stream_hellos", defences.refused_stream_hellos},
                     {"slow_peer_disconnects", defences.slow_peer_disconnects},
                     {"refused_gaze", defences.refused_gaze},
                     {"idle_disconnects", defences.idle_disconnects},
                     {"session_failures", defences.session_failures}};
    {
      // Means over the session's frames; read and fusion stay 0 for a static map.
      std::lock_guard lk(op->stage_mutex);
      const double n = std::max<double>(1, op->stages.frames);
      j["stages_ms"] = {{"read", op->stages.read_ms / n}, {"fusion", op->stages.fusion_ms / n}, {"ray_cast", op->stages.ray_cast_ms / n}};
    }
    if (const auto snap = map->latest(); snap && snap->live.frames_read > 0) {
      // The live map's own counters and per-stage means since it started (every fused frame).
      const MapSnapshot::LiveStats& l = snap->live;
      j["live_map"] = {{"frames_read", l.frames_read},     {"frames_fused", l.frames_fused},
                       {"frames_skipped", l.frames_skipped}, {"frames_lost", l.frames_lost},
                       {"surfels", l.surfels},             {"stable_surfels", l.stable_surfels},
                       {"stages_ms", {{"read", l.read_ms}, {"track", l.track_ms}, {"measure", l.measure_ms},
                                      {"index", l.index_ms}, {"associate", l.associate_ms}, {"update", l.update_ms},
                                      {"clean", l.clean_ms}, {"snapshot", l.snapshot_ms}, {"fusion", l.fusion_ms}}}};
    }
    spdlog::debug("stats {}", j.dump());
    if (control) control->send(Statistics{j.dump()}, true);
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
      s->send(Goodbye{"server shutting down"});
      s->close();
    }
  std::vector<std::uint64_t> ids;
  for (auto& [id, _] : operators) ids.push_back(id);
  for (auto id : ids) remove_operator(id, "server shutting down");
  for (tcp::socket* s : handshaking) s->close(ec);  // half-open region streams end their handshake
}

Server::Server(ServerConfig config, std::shared_ptr<MapSource> map)
    : impl_(std::make_shared<Impl>(std::move(config), std::move(map))) {
  impl_->start();
}

Server::~Server() {
  if (!impl_->running) {
    // run() is not (or no longer) serving: finish the shutdown here, so that every handler (and the
    // references to impl_ they hold) completes before the io_context goes.
    impl_->ioc.restart();
    asio::post(impl_->ioc, [impl = impl_] { impl->shutdown(); });
    impl_->ioc.run();
    impl_->join_finished(true);
  }
  impl_->encoders.join();
}

void Server::Impl::arm_signals() {
  // Re-armed from its own handler after every SIGHUP; the handler owns what it uses.
  signals.async_wait([self = shared_from_this()](boost::system::error_code ec, int sig) {
    if (ec) return;
    if (sig == SIGHUP) {
      spdlog::info("SIGHUP: reloading the profiles");
      self->reload_profiles();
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
  impl->join_finished(true);
}

void Server::stop() {
  auto impl = impl_;
  asio::post(impl->ioc, [impl] { impl->shutdown(); });
}

}  // namespace fovea::server
