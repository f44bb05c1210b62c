#include "fovea/client/gaze/gaze_source.hpp"

#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <thread>

#include "fovea/common/error.hpp"
#include "fovea/common/frames.hpp"

namespace fovea::client {
namespace {

namespace fs = std::filesystem;

TEST(ScriptedGaze, LooksIntoTheSceneAndMovesLikeAnEye) {
  ScriptedGazeConfig c;
  c.scene.min_m = {-1, -1, 2};
  c.scene.max_m = {1, 1, 4};
  auto g = make_scripted_gaze(c);
  EXPECT_EQ(g->rate_hz(), 120.0);
  Eigen::Vector3d prev = g->at(0)->direction;
  double max_step_deg = 0;
  int moving = 0;
  for (int i = 1; i < 1200; ++i) {  // 10 s at 120 Hz
    const auto s = g->at(i / 120.0);
    ASSERT_TRUE(s);
    EXPECT_NEAR(s->direction.norm(), 1.0, 1e-9);
    // Every target lies in front of the head (O: −z... here the box is at +z in O → U's −x).
    const Eigen::Vector3d d_O = frames::dir_O_from_U(s->direction);
    EXPECT_GT(d_O.z(), 0.3) << "sample " << i;
    const double step = std::acos(std::clamp(prev.dot(s->direction), -1.0, 1.0)) * 180 / std::numbers::pi;
    max_step_deg = std::max(max_step_deg, step);
    moving += step > 0.5;
    prev = s->direction;
  }
  EXPECT_LE(max_step_deg, 500.0 / 120.0 + 0.5);  // saccades are fast but bounded (~500°/s)
  EXPECT_GT(moving, 10);                          // and there are saccades
}

TEST(ScriptedGaze, IsDeterministicForASeed) {
  ScriptedGazeConfig c;
  auto a = make_scripted_gaze(c), b = make_scripted_gaze(c);
  for (int i = 0; i < 300; ++i) EXPECT_TRUE(a->at(i / 120.0)->direction.isApprox(b->at(i / 120.0)->direction));
}

fs::path write_trace(const std::string& name, const std::string& body) {
  const fs::path p = fs::temp_directory_path() / (name + std::to_string(::getpid()) + ".csv");
  std::ofstream(p) << "t_s,head_x_cm,head_y_cm,head_z_cm,head_qx,head_qy,head_qz,head_qw,gaze_x,gaze_y,gaze_z\n" << body;
  return p;
}

TEST(TraceGaze, InterpolatesAndLoops) {
  const auto p = write_trace("trace", "0,0,0,170,0,0,0,1,1,0,0\n1,100,0,170,0,0,0,1,0,1,0\n");
  auto g = make_trace_gaze(p.string(), true);
  const auto mid = g->at(0.5);
  ASSERT_TRUE(mid);
  EXPECT_NEAR(mid->head_position_cm.x(), 50, 1e-9);
  EXPECT_TRUE(mid->direction.isApprox(Eigen::Vector3d(1, 1, 0).normalized(), 1e-9));
  EXPECT_NEAR(g->at(1.25)->head_position_cm.x(), 25, 1e-9);  // looped
  fs::remove(p);
}

TEST(TraceGaze, BadRowsNameFileAndLine) {
  const auto p = write_trace("bad", "0,0,0,170,0,0,0,1,1,0,0\n1,0,0,170,0,0,0,1,0,0,0\n");
  try {
    make_trace_gaze(p.string(), false);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(p.string() + ":3"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("zero vector"), std::string::npos) << e.what();
  }
  const auto q = write_trace("back", "1,0,0,170,0,0,0,1,1,0,0\n0.5,0,0,170,0,0,0,1,1,0,0\n");
  EXPECT_THROW(make_trace_gaze(q.string(), false), InputError);
  fs::remove(p);
  fs::remove(q);
  EXPECT_THROW(make_gaze_source("eyes", {}), InputError);
}

TEST(UdpGaze, TakesTheLatestValidDatagramAndIgnoresGarbage) {
  const unsigned short port = 27990;
  auto g = make_udp_gaze(port);
  EXPECT_FALSE(g->at(0));
  boost::asio::io_context ioc;
  boost::asio::ip::udp::socket s(ioc, boost::asio::ip::udp::v4());
  const boost::asio::ip::udp::endpoint to(boost::asio::ip::address_v4::loopback(), port);
  std::uint8_t d[96] = {};
  std::memcpy(d, "FVGZ", 4);
  d[4] = 1;
  const double vals[] = {10, 20, 170, 0, 0, 0, 1, 0, 3, 0};  // head, quaternion, gaze (0, 3, 0)
  std::memcpy(d + 16, vals, sizeof vals);
  s.send_to(boost::asio::buffer(d, 96), to);
  s.send_to(boost::asio::buffer(d, 50), to);  // truncated: ignored
  for (int i = 0; i < 200 && !g->at(0); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const auto got = g->at(0);
  ASSERT_TRUE(got);
  EXPECT_EQ(got->head_position_cm.y(), 20);
  EXPECT_TRUE(got->direction.isApprox(Eigen::Vector3d(0, 1, 0)));
  for (int i = 0; i < 100 && g->describe().find("1 malformed") == std::string::npos; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_NE(g->describe().find("1 malformed"), std::string::npos) << g->describe();
}

}  // namespace
}  // namespace fovea::client
