// The server against a hostile, protocol-aware peer on loopback (issue 13): bad values, SIGHUP,
// descriptor exhaustion, stream takeover, floods, slot hogging, restarts. The real server runs in
// this process; a real client streams beside the attacker where its frame rate is the measure.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>

#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <filesystem>
#include <fstream>

#include "remote_server/net/hostile_client.hpp"
#include "remote_server/net/loopback_fixture.hpp"

namespace fovea {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using namespace protocol;
using test::FixedGaze;
using test::HostileClient;
using test::RunningServer;

class Hardening : public test::OfficeMapTest {
 protected:
  server::ServerConfig server_config(std::uint16_t port) const {
    server::ServerConfig c = test::loopback_server_config(port);
    c.robot_enabled = false;
    return c;
  }
  static client::ClientConfig client_config(std::uint16_t port, double duration_s) {
    return test::loopback_client_config(port, duration_s);
  }
  /// A real F2 client for `duration_s` on a thread; its frame count in `frames`.
  struct Legit {
    Legit(std::uint16_t port, double duration_s)
        : client(client_config(port, duration_s), std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1))) {
      client.set_frame_callback([this](const client::FrameOut&) { ++frames; });
      thread = std::thread([this] { summary = client.run(false); });
    }
    ~Legit() {
      if (thread.joinable()) thread.join();
    }
    void join() { thread.join(); }
    client::Client client;
    std::atomic<std::uint64_t> frames{0};
    client::RunSummary summary;
    std::thread thread;
  };
};

using test::write_key;

// Item 1: a huge gaze direction used to overflow in normalisation and abort the process in the
// pipeline thread; a head 1e30 cm away tripped Embree. Now: the direction is normalised in double
// (the session streams on), the far head is refused with an Error that names the limit, and the
// real operator beside them never notices.
TEST_F(Hardening, ExtremeGazeValuesNeverReachThePipeline) {
  RunningServer s(server_config(26000), map_);
  Legit legit(26000, 3.0);
  boost::asio::io_context ioc;
  HostileClient huge(ioc, 26000);
  ASSERT_TRUE(huge.handshake("huge-direction"));
  huge.send(HostileClient::gaze(1, {0, 0, 0}, {1e200, 0, 0}));
  HostileClient far(ioc, 26000);
  ASSERT_TRUE(far.handshake("far-head"));
  far.send(HostileClient::gaze(1, {1e30, 0, 0}, {1, 0, 0}));
  const auto e = test::read_until_error(*far.control);
  ASSERT_TRUE(e) << "the far head position must be answered with an Error";
  EXPECT_EQ(e->code, ErrorCode::bad_message);
  EXPECT_NE(e->reason.find("max_eye_distance_m"), std::string::npos) << e->reason;
  EXPECT_TRUE(test::closed_by_peer(*far.control, 2000));
  // The huge (but finite, non-zero) direction is a valid one: its session gets frame manifests.
  int manifests = 0;
  for (int i = 0; i < 200 && manifests < 3; ++i) {
    auto m = test::read_message(*huge.control, 1000);
    ASSERT_TRUE(m) << "the session with the huge gaze direction ended";
    ASSERT_FALSE(std::holds_alternative<Error>(*m)) << std::get<Error>(*m).reason;
    manifests += std::holds_alternative<FrameManifest>(*m);
  }
  EXPECT_EQ(manifests, 3);
  legit.join();
  EXPECT_GE(legit.frames.load(), 10u) << "the real operator kept streaming";  // ~90 when idle; a crash leaves a handful
  EXPECT_EQ(legit.summary.connects, 1u);
}

// Item 2: SIGHUP (profile reload, systemd's ExecReload) used to call a destroyed std::function.
TEST_F(Hardening, RepeatedSighupReloadsAndKeepsServing) {
  RunningServer s(server_config(26020), map_, /*handle_signals=*/true);
  std::this_thread::sleep_for(200ms);
  for (int i = 0; i < 3; ++i) {
    ASSERT_EQ(::kill(::getpid(), SIGHUP), 0);
    std::this_thread::sleep_for(150ms);
  }
  Legit legit(26020, 1.5);
  legit.join();
  EXPECT_GE(legit.frames.load(), 10u) << "no frames after three SIGHUPs";
}

std::size_t open_descriptors() {
  return static_cast<std::size_t>(std::distance(fs::directory_iterator("/proc/self/fd"), fs::directory_iterator{}));
}

// Item 3: an accept error (EMFILE) used to end the accept loop for good.
TEST_F(Hardening, AcceptingResumesAfterDescriptorExhaustion) {
  RunningServer s(server_config(26040), map_);
  std::this_thread::sleep_for(100ms);
  rlimit old{};
  ASSERT_EQ(::getrlimit(RLIMIT_NOFILE, &old), 0);
  boost::asio::io_context ioc;
  std::vector<std::unique_ptr<boost::asio::ip::tcp::socket>> hogs;
  auto hog = [&] {
    auto h = std::make_unique<boost::asio::ip::tcp::socket>(ioc);
    boost::system::error_code ec;
    h->open(boost::asio::ip::tcp::v4(), ec);
    if (ec) return false;
    h->connect({boost::asio::ip::address_v4::loopback(), 26040}, ec);
    if (ec) return false;
    hogs.push_back(std::move(h));
    return true;
  };
  rlimit low = old;
  low.rlim_cur = open_descriptors() + 12;
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &low), 0);
  while (hogs.size() < 100 && hog()) std::this_thread::sleep_for(5ms);
  // Free one descriptor and take it with a connection the server cannot accept: EMFILE there.
  hogs.erase(hogs.begin());
  std::this_thread::sleep_for(50ms);
  EXPECT_TRUE(hog());
  std::this_thread::sleep_for(600ms);
  hogs.clear();
  ASSERT_EQ(::setrlimit(RLIMIT_NOFILE, &old), 0);
  Legit legit(26040, 3.0);
  legit.join();
  EXPECT_GE(legit.frames.load(), 10u) << "the server stopped accepting after running out of descriptors";
}

// Item 4: a stream hello for someone else's session used to replace (close) the victim's stream;
// without auth the token was zeros.
TEST_F(Hardening, RegionStreamsCannotBeTakenOver) {
  RunningServer s(server_config(26060), map_);
  boost::asio::io_context ioc;
  HostileClient victim(ioc, 26060);
  ASSERT_TRUE(victim.handshake("victim", "F0"));  // F0: one region
  victim.send(HostileClient::gaze(1, {0, 0, 0}, {1, 0, 0}));
  auto stream = victim.stream({victim.welcome.session_id, 0, victim.token(0)});
  ASSERT_TRUE(test::read_message(*stream, 3000)) << "the victim's own stream carries chunks";
  EXPECT_NE(victim.welcome.stream_secret, Mac{}) << "the stream secret is random, not zeros";

  HostileClient other(ioc, 26060);
  ASSERT_TRUE(other.handshake("other", "F0"));
  EXPECT_NE(other.welcome.stream_secret, victim.welcome.stream_secret);
  const std::uint64_t gap = other.welcome.session_id - victim.welcome.session_id;
  EXPECT_TRUE(gap > 1000 && gap < ~std::uint64_t{1000}) << "session ids must not be sequential";

  // A zero token, the attacker's own token for the victim's id, and even the victim's correct
  // token on a second socket: every one refused, and the victim's stream goes on.
  for (const Mac& token : {Mac{}, other.token(0), victim.token(0)}) {
    auto thief = other.stream({victim.welcome.session_id, 0, token});
    const auto e = test::read_until_error(*thief, 2000);
    ASSERT_TRUE(e) << "a stream hello for someone else's session must be refused";
    EXPECT_EQ(e->code, ErrorCode::bad_stream);
  }
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(test::read_message(*stream, 2000)) << "the victim's stream was closed";
}

// Item 4 with auth: the token is bound to the session's challenge nonce, so the stream secret
// seen on the control session (without the key) is not enough.
TEST_F(Hardening, WithAuthTheTokenNeedsTheKeyAndTheSessionNonce) {
  const auto key = write_key("harden", "correct horse battery staple");
  auto cfg = server_config(26070);
  cfg.auth_key_file = key.string();
  RunningServer s(cfg, map_);
  boost::asio::io_context ioc;
  HostileClient a(ioc, 26070);
  a.key = Key{"correct horse battery staple"};
  ASSERT_TRUE(a.handshake("keyed", "F0"));
  const Mac without_key = stream_token({}, a.nonce, a.welcome.stream_secret, a.welcome.session_id, 0);
  const Mac wrong_nonce = stream_token(a.key, Nonce{}, a.welcome.stream_secret, a.welcome.session_id, 0);
  for (const Mac& token : {without_key, wrong_nonce}) {
    auto s1 = a.stream({a.welcome.session_id, 0, token});
    const auto e = test::read_until_error(*s1, 2000);
    ASSERT_TRUE(e);
    EXPECT_EQ(e->code, ErrorCode::bad_stream);
  }
  a.send(HostileClient::gaze(1, {0, 0, 0}, {1, 0, 0}));
  auto good = a.stream({a.welcome.session_id, 0, a.token(0)});
  EXPECT_TRUE(test::read_message(*good, 3000)) << "the right token streams";
  fs::remove(key);
}

// Item 5: after a reconnect the client dropped every frame whose id was below the previous
// session's last one. Frames must resume within 1 s of the server accepting again (default backoff).
TEST_F(Hardening, FramesResumeWithinASecondOfARestart) {
  auto cfg = client_config(26080, 8);
  client::Client c(cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  using clock = std::chrono::steady_clock;
  std::atomic<std::int64_t> last_frame_ns{0};
  std::atomic<std::uint64_t> frames{0};
  c.set_frame_callback([&](const client::FrameOut&) {
    ++frames;
    last_frame_ns = clock::now().time_since_epoch().count();
  });
  client::RunSummary sum;
  std::optional<RunningServer> srv;
  srv.emplace(server_config(26080), map_);
  std::thread tc([&] { sum = c.run(false); });
  std::this_thread::sleep_for(3s);  // ~90 frames: the new session's ids start again below that
  srv.reset();
  const std::uint64_t before = frames;
  std::this_thread::sleep_for(1500ms);
  srv.emplace(server_config(26080), map_);  // bound and accepting from here
  const auto accepting = clock::now();
  double recovery_s = -1;
  while (clock::now() - accepting < 3s) {
    if (last_frame_ns.load() > accepting.time_since_epoch().count()) {
      recovery_s = std::chrono::duration<double>(clock::time_point(clock::duration(last_frame_ns.load())) - accepting).count();
      break;
    }
    std::this_thread::sleep_for(5ms);
  }
  c.stop();
  tc.join();
  srv.reset();
  EXPECT_GT(before, 30u);
  ASSERT_GT(recovery_s, 0) << "no frame within 3 s of the server accepting again";
  EXPECT_LT(recovery_s, 1.0);
  std::printf("recovery: first frame %.3f s after the restarted server accepted\n", recovery_s);
  EXPECT_EQ(sum.connects, 2u);
}

// Item 6: a peer that pings and never reads used to grow the server's control queue without bound.
TEST_F(Hardening, APeerThatNeverReadsIsDisconnected) {
  RunningServer s(server_config(26100), map_);
  boost::asio::io_context ioc;
  HostileClient flood(ioc, 26100);
  ASSERT_TRUE(flood.handshake("flood", "F2", 4096));
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::uint8_t> burst;
  for (int i = 0; i < 1000; ++i) {
    const auto b = encode(ClockPing{i});
    burst.insert(burst.end(), b.begin(), b.end());
  }
  bool cut = false;
  while (!cut && std::chrono::steady_clock::now() - t0 < 8s) {
    boost::system::error_code ec;
    boost::asio::write(*flood.control, boost::asio::buffer(burst), ec);
    cut = bool(ec);
  }
  EXPECT_TRUE(cut) << "the server kept reading pings from a peer that never reads its pongs";
}

// Item 7: max_operators used to be checked before the auth response was awaited.
TEST_F(Hardening, MaxOperatorsHoldsForParallelKeyedHandshakes) {
  const auto key = write_key("slots", "correct horse battery staple");
  auto cfg = server_config(26120);
  cfg.auth_key_file = key.string();
  cfg.max_operators = 2;
  RunningServer s(cfg, map_);
  boost::asio::io_context ioc;
  std::vector<std::unique_ptr<HostileClient>> peers;
  std::vector<Nonce> nonces;
  for (int i = 0; i < 6; ++i) {  // every hello first, then every answer
    peers.push_back(std::make_unique<HostileClient>(ioc, 26120));
    peers.back()->key = Key{"correct horse battery staple"};
    peers.back()->connect();
    peers.back()->send(Hello{kProtocolVersion, "hostile", 0, "F2"});
  }
  int challenged = 0, welcomed = 0, full = 0;
  for (auto& p : peers) {
    auto m = test::read_message(*p->control);
    if (m && std::holds_alternative<AuthChallenge>(*m)) ++challenged, nonces.push_back(std::get<AuthChallenge>(*m).nonce);
  }
  ASSERT_EQ(challenged, 6);
  for (std::size_t i = 0; i < peers.size(); ++i) peers[i]->send(AuthResponse{auth_mac(peers[i]->key, nonces[i], "hostile")});
  for (auto& p : peers) {
    auto m = test::read_message(*p->control);
    if (m && std::holds_alternative<Welcome>(*m)) ++welcomed;
    if (m && std::holds_alternative<Error>(*m) && std::get<Error>(*m).code == ErrorCode::server_full) ++full;
  }
  EXPECT_EQ(welcomed, 2);
  EXPECT_EQ(full, 4);
  fs::remove(key);
}

// Item 8: peers that handshake and then stay silent used to hold the operator slots for good.
TEST_F(Hardening, SilentPeersDoNotHoldTheSlots) {
  auto cfg = server_config(26140);
  cfg.max_operators = 2;
  cfg.idle_timeout_s = 0.5;
  RunningServer s(cfg, map_);
  boost::asio::io_context ioc;
  HostileClient a(ioc, 26140), b(ioc, 26140);
  ASSERT_TRUE(a.handshake("silent-a"));
  ASSERT_TRUE(b.handshake("silent-b"));
  const auto e = test::read_until_error(*a.control, 3000);
  ASSERT_TRUE(e);
  EXPECT_NE(e->reason.find("idle"), std::string::npos) << e->reason;
  Legit legit(26140, 2.0);
  legit.join();
  EXPECT_GE(legit.frames.load(), 10u) << "the silent peers still hold the slots";
}

// Item 9: an operator name with a newline or ESC used to be logged raw (forged log lines).
TEST_F(Hardening, OperatorNamesAreEscapedInTheLog) {
  auto sink = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(256);
  auto old = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>("capture", sink));
  spdlog::set_level(spdlog::level::info);
  {
    RunningServer s(server_config(26160), map_);
    boost::asio::io_context ioc;
    HostileClient h(ioc, 26160);
    ASSERT_TRUE(h.handshake("evil\n[info] operator 'admin' holds robot control\x1b[2J"));
    h.send(Goodbye{"bye"});
    std::this_thread::sleep_for(300ms);
  }
  spdlog::set_default_logger(old);
  bool seen = false;
  for (const auto& line : sink->last_raw()) {
    const std::string msg(line.payload.begin(), line.payload.end());
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\x1b'), std::string::npos) << msg;
    seen |= msg.find("evil\\x0a[info] operator 'admin'") != std::string::npos;
  }
  EXPECT_TRUE(seen) << "the escaped name was not logged";
}

}  // namespace
}  // namespace fovea
