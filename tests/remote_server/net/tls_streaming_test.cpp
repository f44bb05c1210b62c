// Both daemons over TLS 1.3 with mutual authentication on loopback (ports 22300-22399): frames
// flow; a relay on the path records no plaintext (it does without TLS); a flipped byte ends one
// operator's connection while another keeps streaming; the client reconnects after a server
// restart; a replayed or injected robot command never moves the robot.
#include <gtest/gtest.h>

#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/write.hpp>
#include <atomic>
#include <filesystem>
#include <thread>

#include <spdlog/spdlog.h>

#include "common/net/tcp_relay.hpp"
#include "common/net/tls_fixture.hpp"
#include "fovea/common/net/tls.hpp"
#include "fovea/common/protocol/asio_framing.hpp"
#include "fovea/common/protocol/messages.hpp"
#include "remote_server/net/loopback_fixture.hpp"

namespace fovea {
namespace {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;
using test::FixedGaze;
using test::RunningServer;
using test::TestCerts;

constexpr unsigned kRegions = 6;

class TlsStreaming : public test::OfficeMapTest {
 protected:
  /// A TLS server on `address`:`port` (the site's server certificate is for 127.0.0.1).
  static server::ServerConfig server_config(std::uint16_t port, bool tls = true, const std::string& address = "127.0.0.1") {
    server::ServerConfig c = test::loopback_server_config(port);
    c.listen_address = address;
    c.max_regions = kRegions;
    c.name = "fovea-remote-tls-test-site";
    if (tls) c.tls = TestCerts::get().server();
    return c;
  }
  /// A TLS client of 127.0.0.1:`port` named `name` with the operator certificate.
  static client::ClientConfig client_config(std::uint16_t port, double duration_s, bool tls = true,
                                            const std::string& name = "operator-tls-test-7") {
    client::ClientConfig c = test::loopback_client_config(port, duration_s);
    c.name = name;
    c.reconnect_initial_s = 0.2;
    c.reconnect_max_s = 0.5;
    if (tls) c.tls = TestCerts::get().client(TestCerts::get().site);
    return c;
  }
  /// Relay routes 127.0.0.1:port+k → 127.0.0.2:port+k for the control port and every region port.
  static std::vector<test::TcpRelay::Route> routes(std::uint16_t port) {
    std::vector<test::TcpRelay::Route> r;
    for (unsigned k = 0; k <= kRegions; ++k)
      r.push_back({tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<std::uint16_t>(port + k)),
                   tcp::endpoint(asio::ip::make_address("127.0.0.2"), static_cast<std::uint16_t>(port + k))});
    return r;
  }

};

/// Protocol headers in `wire`: "FV", the version, any type, then four zero bytes (flags, reserved).
std::size_t protocol_headers(const std::string& wire) {
  std::size_t n = 0;
  for (std::size_t i = wire.find("FV"); i != std::string::npos && i + 8 <= wire.size(); i = wire.find("FV", i + 1))
    if (static_cast<std::uint8_t>(wire[i + 2]) == protocol::kProtocolVersion && wire.compare(i + 4, 4, std::string(4, '\0')) == 0) ++n;
  return n;
}

TEST_F(TlsStreaming, FramesFlowAndTheWireCarriesNoPlaintext) {
  for (const bool tls : {false, true}) {
    SCOPED_TRACE(tls ? "TLS" : "plain");
    const std::uint16_t port = tls ? 22300 : 22310;
    RunningServer s(server_config(port, tls, "127.0.0.2"), map_);
    test::TcpRelay relay(routes(port));
    client::Client c(client_config(port, 3, tls), std::make_unique<FixedGaze>(Eigen::Vector3d(0.1, 0.05, 1)));
    const auto sum = c.run(false);
    EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
    EXPECT_EQ(sum.connects, 1u);
    EXPECT_GE(sum.frames, 10u);
    EXPECT_EQ(sum.profile, "F2");
    const std::string wire = relay.recording();
    ASSERT_GT(wire.size(), sum.bytes) << "the relay carried the stream";
    const bool names = wire.find("operator-tls-test-7") != std::string::npos ||
                       wire.find("fovea-remote-tls-test-site") != std::string::npos;
    const std::size_t headers = protocol_headers(wire);
    if (tls) {
      EXPECT_FALSE(names) << "a name crossed the wire in clear";
      EXPECT_EQ(headers, 0u) << "protocol headers crossed the wire in clear";
    } else {  // the same checks find them without TLS
      EXPECT_TRUE(names);
      EXPECT_GT(headers, sum.frames);
    }
  }
}

TEST_F(TlsStreaming, AFlippedByteEndsThatConnectionAndTheOtherOperatorKeepsStreaming) {
  RunningServer s(server_config(22320, true, "127.0.0.2"), map_);
  test::TcpRelay relay(routes(22320));
  // B goes straight to the server (its certificate names 127.0.0.1, B dials 127.0.0.2).
  auto b_cfg = client_config(22320, 6, true, "operator-b");
  b_cfg.server = "127.0.0.2:22320";
  b_cfg.tls.server_name = "127.0.0.1";
  client::Client b(b_cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::atomic<std::uint64_t> b_frames{0};
  b.set_frame_callback([&](const client::FrameOut&) { ++b_frames; });
  client::RunSummary bs;
  std::thread tb([&] { bs = b.run(false); });

  client::Client a(client_config(22320, 5, true, "operator-a"), std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::atomic<std::uint64_t> a_frames{0};
  a.set_frame_callback([&](const client::FrameOut&) { ++a_frames; });
  client::RunSummary as;
  std::thread ta([&] { as = a.run(false); });
  std::this_thread::sleep_for(2s);
  const std::uint64_t b_before = b_frames;
  ASSERT_GT(a_frames.load(), 0u);
  relay.flip({0, 0, false, 40});  // A's control connection, operator → server, 40 bytes on
  std::this_thread::sleep_for(2s);
  EXPECT_TRUE(relay.flipped());
  EXPECT_GT(b_frames.load(), b_before + 20) << "B stopped streaming when A's connection was tampered with";
  ta.join();
  tb.join();
  EXPECT_GE(as.connects, 2u) << "A's tampered connection should have ended (and A reconnected)";
  EXPECT_EQ(bs.connects, 1u) << "B's connection must not be touched";
}

TEST_F(TlsStreaming, TheClientReconnectsAfterAServerRestart) {
  auto cfg = client_config(22330, 6);
  client::Client c(cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::atomic<std::uint64_t> frames{0};
  c.set_frame_callback([&](const client::FrameOut&) { ++frames; });
  client::RunSummary sum;
  std::uint64_t before_restart = 0;
  {
    auto s = std::make_unique<RunningServer>(server_config(22330), map_);
    std::thread t([&] { sum = c.run(false); });
    std::this_thread::sleep_for(2s);
    before_restart = frames;
    s.reset();  // the server goes away
    std::this_thread::sleep_for(500ms);
    s = std::make_unique<RunningServer>(server_config(22330), map_);
    t.join();
  }
  EXPECT_GT(before_restart, 10u);
  EXPECT_GE(sum.connects, 2u);
  EXPECT_GT(frames.load(), before_restart + 20) << "no frames after the restart";
}

TEST_F(TlsStreaming, ThePreSharedKeyCombinesWithTls) {
  const auto key = test::write_key("tls_combined", "fovea-tls-and-key-0123456789");
  const auto wrong = test::write_key("tls_combined_wrong", "another-key-0123456789abcdef");
  auto scfg = server_config(22350);
  scfg.auth_key_file = key.string();
  RunningServer s(scfg, map_);
  auto good = client_config(22350, 2.5);
  good.auth_key_file = key.string();
  client::Client c(good, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  const auto sum = c.run(false);
  EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
  EXPECT_GE(sum.frames, 10u);
  // A valid certificate is not enough when the server also wants the key.
  auto bad = client_config(22350, 2.5);
  bad.auth_key_file = wrong.string();
  client::Client b(bad, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  const auto bsum = b.run(false);
  EXPECT_EQ(bsum.frames, 0u);
  EXPECT_NE(bsum.fatal_error.find("authentication failed"), std::string::npos) << bsum.fatal_error;
  std::filesystem::remove(key);
  std::filesystem::remove(wrong);
}

/// A pilot written by hand over TLS: hello, robot control, commands of its choosing.
class TlsPilot {
 public:
  explicit TlsPilot(std::uint16_t port)
      : ctx_(net::TlsContext::make(TestCerts::get().client(TestCerts::get().site), net::TlsSide::client)),
        s_(ioc_, ctx_->native()) {
    s_.lowest_layer().connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port));
    net::TlsHandshake h;
    run([&]() -> asio::awaitable<void> { h = co_await net::tls_connect(s_, *ctx_, "127.0.0.1", 2000ms); });
    ok_ = h.ok();
  }
  bool ok() const { return ok_; }
  void send(const protocol::Message& m) {
    boost::system::error_code ec;
    asio::write(s_, asio::buffer(protocol::encode(m)), ec);
  }
  /// The next message within `timeout`; nullopt when the connection ended (closed() then) or
  /// nothing came.
  std::optional<protocol::Message> read(std::chrono::milliseconds timeout = 2000ms) {
    std::optional<protocol::Message> out;
    bool failed = false;
    const bool finished = run(
        [&]() -> asio::awaitable<void> {
          std::vector<std::uint8_t> buf;
          auto r = co_await protocol::async_read_message(s_, 1u << 24, buf);
          if (r.ok()) out = std::get<protocol::Message>(r.value);
          else failed = true;
        },
        timeout);
    if (finished && failed) closed_ = true;
    return out;
  }
  bool closed() const { return closed_; }
  /// Hello, welcome, robot control: true once a robot state says this pilot holds control.
  bool take_control() {
    send(protocol::Hello{protocol::kProtocolVersion, "pilot", 0, ""});
    send(protocol::RobotControl{true});
    for (int i = 0; i < 200; ++i) {
      auto m = read();
      if (!m) return false;
      if (auto* st = std::get_if<protocol::RobotStateMsg>(&*m); st && (st->flags & robot::state_flags::kHoldingControl))
        return true;
    }
    return false;
  }
  /// Reads until the server ends the connection (true) or `timeout` passes with it open.
  bool ended_by_server(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end && !closed_) read(200ms);
    return closed_;
  }

 private:
  /// Runs `f` on the pilot's io_context; false when it had not finished within `timeout` (then
  /// its read is cancelled, so the next call starts clean).
  template <typename F>
  bool run(F f, std::chrono::milliseconds timeout = 3000ms) {
    ioc_.restart();
    asio::co_spawn(ioc_, f, asio::detached);
    ioc_.run_for(timeout);
    if (ioc_.stopped()) return true;
    boost::system::error_code ec;
    s_.lowest_layer().cancel(ec);
    ioc_.run_for(200ms);
    return false;
  }

  asio::io_context ioc_;
  std::shared_ptr<const net::TlsContext> ctx_;
  net::TlsSocket s_;
  bool ok_ = false, closed_ = false;
};

robot::RobotCommand motion(std::uint64_t seq) {
  robot::RobotCommand c;
  c.sequence = seq;
  c.operator_timestamp_ns =
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  c.joint_velocity_rad_s = {0.4, 0, 0, 0, 0, 0, 0};
  return c;
}

TEST_F(TlsStreaming, AReplayedOrInjectedRobotCommandNeverMovesTheRobot) {
  RunningServer s(server_config(22340, true, "127.0.0.2"), map_);
  test::TcpRelay relay({{tcp::endpoint(asio::ip::make_address("127.0.0.1"), 22340),
                         tcp::endpoint(asio::ip::make_address("127.0.0.2"), 22340)}});
  // A watcher beside the pilot sees the robot's joint states (over TLS, straight to the server).
  auto w_cfg = client_config(22340, 9, true, "watcher");
  w_cfg.server = "127.0.0.2:22340";
  w_cfg.tls.server_name = "127.0.0.1";
  client::Client watcher(w_cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::mutex m;
  std::optional<robot::RobotState> latest;
  watcher.set_frame_callback([&](const client::FrameOut& f) {
    std::lock_guard lk(m);
    if (f.robot) latest = f.robot;
  });
  std::thread tw([&] { watcher.run(false); });
  auto q0 = [&] {
    std::lock_guard lk(m);
    return latest ? latest->q_rad[0] : std::nan("");
  };
  std::this_thread::sleep_for(1s);

  // The pilot's first command moves joint 0 until the watchdog stops it (0.1 s without commands).
  TlsPilot pilot(22340);
  ASSERT_TRUE(pilot.ok());
  ASSERT_TRUE(pilot.take_control());
  const double before = q0();
  const std::size_t mark = relay.recorded(0, 0, false).size();
  pilot.send(motion(1));
  std::this_thread::sleep_for(800ms);
  const double rest = q0();
  EXPECT_GT(rest - before, 0.01) << "the pilot's own command should move joint 0";
  const std::string record = relay.recorded(0, 0, false, mark);  // that command's TLS record
  ASSERT_FALSE(record.empty());

  // Replayed on the path: the record fails TLS's integrity check; the session ends, nothing moves.
  ASSERT_TRUE(relay.inject(0, 0, false, record));
  EXPECT_TRUE(pilot.ended_by_server(3s)) << "the session survived a replayed record";
  std::this_thread::sleep_for(500ms);
  EXPECT_NEAR(q0(), rest, 1e-6) << "the replayed command moved the robot";

  // Injected on the path: a well-formed command in clear (fresh sequence and time) inside a TLS
  // connection is not a record; the session ends, nothing moves.
  TlsPilot second(22340);
  ASSERT_TRUE(second.ok());
  ASSERT_TRUE(second.take_control());
  ASSERT_TRUE(relay.inject(0, 1, false, [] {
    const auto b = protocol::encode(protocol::Message{motion(99)});
    return std::string(b.begin(), b.end());
  }()));
  EXPECT_TRUE(second.ended_by_server(3s)) << "the session survived an injected command";
  std::this_thread::sleep_for(500ms);
  EXPECT_NEAR(q0(), rest, 1e-6) << "the injected command moved the robot";
  tw.join();
}

}  // namespace
}  // namespace fovea
