// The two daemons over real sockets on loopback: frames from every region, profile switches,
// several operators, killed and misbehaving peers, restarts, authentication.
#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <filesystem>
#include <fstream>
#include <thread>

#include <spdlog/spdlog.h>

#include "fovea/client/net/client.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/protocol/messages.hpp"
#include "fovea/server/net/server.hpp"
#include "fovea/common/protocol/auth.hpp"
#include "fovea_test_data.hpp"
#include "remote_server/net/loopback_fixture.hpp"

namespace fovea {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

using test::FixedGaze;
using test::RunningServer;

class Streaming : public ::testing::Test {
 protected:
  void SetUp() override {
    spdlog::set_level(spdlog::level::warn);
    map_path_ = test::data_dir() + "/pcl/office1.pcd";
    if (!fs::exists(map_path_)) {
      if (test::data_required()) FAIL() << "required test data missing: " << map_path_;
      GTEST_SKIP() << "test data missing: " << map_path_;
    }
    static std::shared_ptr<server::MapSource> map = std::make_shared<server::StaticMapSource>(map_path_, 0.005f);
    map_ = map;
  }

  server::ServerConfig server_config(std::uint16_t port) const { return test::loopback_server_config(port); }
  static client::ClientConfig client_config(std::uint16_t port, double duration_s) {
    client::ClientConfig c = test::loopback_client_config(port, duration_s);
    c.reconnect_initial_s = 0.2;
    c.reconnect_max_s = 0.5;
    return c;
  }

  std::string map_path_;
  std::shared_ptr<server::MapSource> map_;
};

TEST_F(Streaming, ClientAssemblesFramesFromEveryRegion) {
  RunningServer s(server_config(28000), map_);
  client::Client c(client_config(28000, 2.5), std::make_unique<FixedGaze>(Eigen::Vector3d(0.1, 0.05, 1)));
  std::set<std::size_t> region_counts;
  std::size_t max_points = 0;
  c.set_frame_callback([&](const client::FrameOut& f) {
    region_counts.insert(f.frame->regions.size());
    max_points = std::max(max_points, f.points);
    for (const auto& r : f.frame->regions) ASSERT_TRUE(r);
  });
  const auto sum = c.run(false);
  EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
  EXPECT_EQ(sum.connects, 1u);
  EXPECT_GE(sum.frames, 10u) << "a 30 Hz stream for 2.5 s (generous for a loaded machine)";
  EXPECT_GE(sum.complete_frames * 10, sum.frames * 9);
  EXPECT_EQ(region_counts, std::set<std::size_t>{5}) << "F2 has five regions";
  EXPECT_GT(max_points, 30000u);
  EXPECT_LT(max_points, 254456u);
  EXPECT_EQ(sum.profile, "F2");
  EXPECT_FALSE(sum.motion_to_photon_ms.empty());
  EXPECT_GT(sum.motion_to_photon_ms.percentile(50), 0.0);
  EXPECT_GT(sum.bytes, sum.frames * 1000);
  // What the client counted is what the kernel received on its sockets, give or take the messages
  // in flight when the run ended and the handshake before counting starts.
  EXPECT_GE(sum.socket_bytes, sum.bytes);
  EXPECT_LE(sum.socket_bytes, sum.bytes + sum.bytes / 50 + 4'000'000) << "client " << sum.bytes << ", sockets " << sum.socket_bytes;
}

TEST_F(Streaming, ClientStopsAfterItsFrameCount) {
  RunningServer s(server_config(28010), map_);
  auto cfg = client_config(28010, 20);
  cfg.max_frames = 6;
  client::Client c(cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  const auto t0 = std::chrono::steady_clock::now();
  const auto sum = c.run(false);
  const double took_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
  EXPECT_GE(sum.frames, 6u);
  EXPECT_LE(sum.frames, 12u) << "stops at its count, give or take the frames already released";
  EXPECT_LT(took_s, 15.0) << "the 20 s duration is only the ceiling";
}

TEST_F(Streaming, ProfileSwitchesMidStream) {
  RunningServer s(server_config(28020), map_);
  auto cfg = client_config(28020, 3);
  cfg.profile = "F0";
  client::Client c(cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::vector<std::pair<std::string, std::size_t>> seen;
  bool switched = false;
  c.set_frame_callback([&](const client::FrameOut& f) {
    seen.emplace_back(f.profile, f.frame->regions.size());
    if (!switched && seen.size() == 5) {
      c.request_profile("F3");
      switched = true;
    }
  });
  const auto sum = c.run(false);
  ASSERT_GT(seen.size(), 15u);
  EXPECT_EQ(seen.front().second, 1u) << "F0 is one region";
  EXPECT_EQ(seen.back().second, 6u) << "F3 is six regions";
  EXPECT_EQ(seen.back().first, "F3");
  EXPECT_EQ(sum.profile, "F3");
}

/// Mean position of the fovea region (region 0) of the frames seen.
struct FoveaProbe {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  std::size_t n = 0;
  void operator()(const client::FrameOut& f) {
    for (const Point& p : f.frame->regions[0]->points) {
      sum += Eigen::Vector3d(p.x, p.y, p.z);
      ++n;
    }
  }
  Eigen::Vector3d mean() const { return sum / double(n); }
};

TEST_F(Streaming, TwoOperatorsGetTheirOwnFoveatedStreams) {
  RunningServer s(server_config(28040), map_);
  const Eigen::Vector3d left(-0.35, 0, 1), right(0.35, 0, 1);
  client::Client a(client_config(28040, 2.5), std::make_unique<FixedGaze>(left));
  client::Client b(client_config(28040, 2.5), std::make_unique<FixedGaze>(right));
  FoveaProbe pa, pb;
  a.set_frame_callback([&](const client::FrameOut& f) { pa(f); });
  b.set_frame_callback([&](const client::FrameOut& f) { pb(f); });
  std::thread ta([&] { a.run(false); });
  const auto sb = b.run(false);
  ta.join();
  ASSERT_GT(pa.n, 0u);
  ASSERT_GT(pb.n, 0u);
  // Each fovea lies around its own gaze ray: left of the camera axis for A, right for B.
  EXPECT_LT(pa.mean().x() / pa.mean().z(), -0.2);
  EXPECT_GT(pb.mean().x() / pb.mean().z(), 0.2);
  EXPECT_GE(sb.frames, 10u);
}

/// Connects like a client (hello, welcome, region streams, one gaze sample), then never reads:
/// a dead or hopelessly slow operator.
void stalled_operator(std::uint16_t port, std::vector<std::unique_ptr<boost::asio::ip::tcp::socket>>& keep,
                      boost::asio::io_context& ioc) {
  using boost::asio::ip::tcp;
  using namespace protocol;
  auto ctl = std::make_unique<tcp::socket>(ioc);
  ctl->connect({boost::asio::ip::address_v4::loopback(), port});
  // Tiny receive buffers so the server's sends back up quickly.
  ctl->set_option(boost::asio::socket_base::receive_buffer_size(4096));
  boost::asio::write(*ctl, boost::asio::buffer(encode(Hello{kProtocolVersion, "stalled", 0, "FREF"})));
  std::uint8_t head[kHeaderSize];
  boost::asio::read(*ctl, boost::asio::buffer(head));
  const auto h = std::get<Header>(parse_header(head));
  std::vector<std::uint8_t> payload(h.payload_size);
  boost::asio::read(*ctl, boost::asio::buffer(payload));
  const auto w = std::get<Welcome>(std::get<Message>(decode_payload(h, head, payload)));
  GazeSample g;
  g.sequence = 1;
  g.gaze_direction = {1, 0, 0};
  boost::asio::write(*ctl, boost::asio::buffer(encode(g)));
  for (std::size_t k = 0; k < w.region_ports.size(); ++k) {
    auto s = std::make_unique<tcp::socket>(ioc);
    s->open(tcp::v4());
    s->set_option(boost::asio::socket_base::receive_buffer_size(4096));
    s->connect({boost::asio::ip::address_v4::loopback(), w.region_ports[k]});
    const auto k8 = static_cast<std::uint8_t>(k);
    boost::asio::write(*s, boost::asio::buffer(encode(StreamHello{w.session_id, k8, stream_token({}, {}, w.stream_secret, w.session_id, k8)})));
    keep.push_back(std::move(s));
  }
  keep.push_back(std::move(ctl));
}

TEST_F(Streaming, AStalledOrKilledOperatorDoesNotSlowTheOthers) {
  RunningServer s(server_config(28060), map_);
  boost::asio::io_context ioc;
  std::vector<std::unique_ptr<boost::asio::ip::tcp::socket>> stalled;
  stalled_operator(28060, stalled, ioc);
  // A real client that is killed half-way (its sockets vanish).
  auto victim = std::make_unique<client::Client>(client_config(28060, 1.0), std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::thread tv([&] { victim->run(false); });
  client::Client c(client_config(28060, 3), std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::vector<double> arrival_s;
  const auto t0 = std::chrono::steady_clock::now();
  c.set_frame_callback([&](const client::FrameOut&) {
    arrival_s.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  });
  const auto sum = c.run(false);
  tv.join();
  // ~30 frames/s throughout, also after the victim left at 1 s, with the stalled peer still there.
  const auto late = std::count_if(arrival_s.begin(), arrival_s.end(), [](double t) { return t > 1.5; });
  EXPECT_GE(late, 10) << "frames in the last 1.5 s";
  EXPECT_GE(sum.frames, 20u);
  EXPECT_EQ(sum.connects, 1u);
}

TEST_F(Streaming, ARestartedServerIsReconnectedTo) {
  auto cfg = client_config(28080, 5);
  client::Client c(cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::atomic<std::uint64_t> frames{0};
  c.set_frame_callback([&](const client::FrameOut&) { ++frames; });
  std::thread tc([&] {
    const auto sum = c.run(false);
    EXPECT_EQ(sum.connects, 2u);
  });
  {
    RunningServer s(server_config(28080), map_);
    std::this_thread::sleep_for(1500ms);
  }
  const std::uint64_t before = frames;
  EXPECT_GT(before, 5u);
  std::this_thread::sleep_for(500ms);
  {
    RunningServer s(server_config(28080), map_);
    std::this_thread::sleep_for(2000ms);
  }
  tc.join();
  EXPECT_GT(frames.load(), before + 5) << "no frames after the server came back";
}

using test::write_key;

TEST_F(Streaming, AWrongKeyIsRefusedAndTheRightOneStreams) {
  const auto good = write_key("good", "correct horse battery staple");
  const auto bad = write_key("bad", "incorrect horse battery staple");
  auto scfg = server_config(28100);
  scfg.auth_key_file = good.string();
  RunningServer s(scfg, map_);
  auto wrong = client_config(28100, 2);
  wrong.auth_key_file = bad.string();
  client::Client w(wrong, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  const auto ws = w.run(false);
  EXPECT_NE(ws.fatal_error.find("authentication failed"), std::string::npos) << ws.fatal_error;
  EXPECT_EQ(ws.frames, 0u);
  auto none = client_config(28100, 2);
  client::Client n(none, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  EXPECT_NE(n.run(false).fatal_error.find("requires authentication"), std::string::npos);
  auto right = client_config(28100, 1.5);
  right.auth_key_file = good.string();
  client::Client r(right, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  const auto rs = r.run(false);
  EXPECT_TRUE(rs.fatal_error.empty()) << rs.fatal_error;
  EXPECT_GE(rs.frames, 5u);
  fs::remove(good);
  fs::remove(bad);
}

TEST_F(Streaming, GarbageOnEveryPortClosesOnlyThatConnection) {
  RunningServer s(server_config(28120), map_);
  client::Client c(client_config(28120, 3), std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::atomic<std::uint64_t> frames{0};
  c.set_frame_callback([&](const client::FrameOut&) { ++frames; });
  std::thread tc([&] {
    const auto sum = c.run(false);
    EXPECT_EQ(sum.connects, 1u) << "the real client was disturbed";
  });
  std::this_thread::sleep_for(800ms);
  const std::uint64_t before = frames;
  boost::asio::io_context ioc;
  for (std::uint16_t port = 28120; port <= 28126; ++port) {
    boost::asio::ip::tcp::socket g(ioc);
    g.connect({boost::asio::ip::address_v4::loopback(), port});
    const std::string junk = "GET / HTTP/1.1\r\nHost: fovea\r\n\r\n";
    boost::asio::write(g, boost::asio::buffer(junk));
    // The server answers with an error (or nothing) and closes: reading ends with EOF, or with a
    // reset when the rest of the garbage was still unread in the server's socket.
    boost::system::error_code ec;
    std::vector<std::uint8_t> sink(4096);
    std::size_t total = 0;
    while (!ec) total += g.read_some(boost::asio::buffer(sink), ec);
    EXPECT_TRUE(ec == boost::asio::error::eof || ec == boost::asio::error::connection_reset)
        << "port " << port << ": " << ec.message();
    EXPECT_LT(total, 4096u);
  }
  tc.join();
  EXPECT_GT(frames.load(), before + 10) << "the real client stopped receiving during the garbage";
}

TEST_F(Streaming, OnePilotDrivesTheRobotOthersWatchAndTheWatchdogHoldsItWhenThePilotLeaves) {
  RunningServer s(server_config(28140), map_);
  // A controller trace: engaged from 0.3 s, moves 10 cm forward over 1.5 s, stays engaged.
  const fs::path trace = fs::temp_directory_path() / ("pilot_" + std::to_string(::getpid()) + ".csv");
  {
    std::ofstream f(trace);
    f << "time_s,x_cm,y_cm,z_cm,qx,qy,qz,qw,engage,gripper\n";
    for (int i = 0; i <= 40; ++i) {
      const double t = i * 0.1, x = 30 + 10 * std::clamp((t - 0.5) / 1.5, 0.0, 1.0);
      f << t << "," << x << ",0,100,0,0,0,1," << (t >= 0.3 ? 1 : 0) << ",0\n";
    }
  }
  auto pilot_cfg = client_config(28140, 3);
  pilot_cfg.controller = "trace:" + trace.string();
  client::Client pilot(pilot_cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  auto watcher_cfg = client_config(28140, 4.5);
  watcher_cfg.controller = pilot_cfg.controller;  // it asks for control too, and must be refused
  client::Client watcher(watcher_cfg, std::make_unique<FixedGaze>(Eigen::Vector3d(0, 0, 1)));
  std::optional<robot::RobotState> first_seen, last_seen;
  watcher.set_frame_callback([&](const client::FrameOut& f) {
    if (!f.robot) return;
    if (!first_seen) first_seen = f.robot;
    last_seen = f.robot;
  });
  client::RunSummary ps;
  std::thread tp([&] { ps = pilot.run(false); });
  std::this_thread::sleep_for(300ms);
  const auto ws = watcher.run(false);
  tp.join();
  fs::remove(trace);
  EXPECT_TRUE(ps.holding_robot) << "the first operator should hold control";
  EXPECT_FALSE(ws.holding_robot) << "the second operator must be refused";
  ASSERT_TRUE(first_seen && last_seen) << "the watcher receives the robot's joint states";
  double moved = 0;
  for (int i = 0; i < 7; ++i) moved += std::abs(last_seen->q_rad[i] - first_seen->q_rad[i]);
  EXPECT_GT(moved, 0.02) << "the watcher saw the robot move";
  // The pilot left 1.5 s before the watcher's end: the watchdog stopped the robot.
  EXPECT_TRUE(last_seen->flags & robot::state_flags::kWatchdogTripped);
  for (int i = 0; i < 7; ++i) EXPECT_NEAR(last_seen->dq_rad_s[i], 0.0, 1e-9) << "joint " << i;
  ASSERT_FALSE(ps.command_to_state_ms.empty());
  EXPECT_GT(ps.command_to_state_ms.percentile(50), 0.0);
}

}  // namespace
}  // namespace fovea
