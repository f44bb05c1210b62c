#include "fovea/client/teleop/controller.hpp"

#include <gtest/gtest.h>

#include "fovea/common/error.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client::teleop {
namespace {

const char* kHeader = "time_s,x_cm,y_cm,z_cm,qx,qy,qz,qw,engage,gripper\n";

std::string expect_error(const std::string& body) {
  try {
    parse_controller_trace(body, "t.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "accepted:\n" << body;
  return "";
}

TEST(ControllerTrace, ParsesInterpolatesAndHoldsButtons) {
  const std::string text = std::string("# a comment\n\n") + kHeader +
                           "0.0, 10, 20, 30, 0, 0, 0, 1, 0, 0\n"
                           "1.0, 20, 20, 50, 0, 0, 0.7071068, 0.7071068, 1, 0\n"
                           "2.0, 20, 40, 50, 0, 0, 0.7071068, 0.7071068, 1, 1\n";
  const ControllerTrace tr = parse_controller_trace(text, "t.csv");
  ASSERT_EQ(tr.samples.size(), 3u);
  EXPECT_DOUBLE_EQ(tr.duration_s(), 2.0);
  const ControllerSample mid = tr.at(0.5);
  EXPECT_TRUE(mid.position_U_cm.isApprox(Eigen::Vector3d(15, 20, 40)));
  EXPECT_NEAR(Eigen::AngleAxisd(mid.orientation_U).angle(), EIGEN_PI / 4, 1e-6);  // slerp halfway to 90°
  EXPECT_FALSE(mid.engage);                                                       // held from the sample at 0.0
  EXPECT_TRUE(tr.at(1.5).engage);
  EXPECT_FALSE(tr.at(1.5).gripper);
  EXPECT_TRUE(tr.at(2.0).gripper);
  EXPECT_TRUE(tr.at(-1.0).position_U_cm.isApprox(Eigen::Vector3d(10, 20, 30)));
  EXPECT_TRUE(tr.at(9.0).position_U_cm.isApprox(Eigen::Vector3d(20, 40, 50)));
  // The pose is the one the quaternion and position describe.
  const Eigen::Isometry3d T = tr.at(1.0).pose_U();
  EXPECT_TRUE((T * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(20, 21, 50), 1e-6));
}

TEST(ControllerTrace, BadInputNamesFileLineAndColumn) {
  const std::string row = "0.0,1,2,3,0,0,0,1,0,0\n";
  EXPECT_NE(expect_error("time,x\n" + row).find("t.csv:1: header must be"), std::string::npos);
  EXPECT_NE(expect_error(std::string(kHeader) + row + "0.0,1,2,3,0,0,0,1,0,0\n").find("t.csv:3: time_s must increase"),
            std::string::npos);
  EXPECT_NE(
      expect_error(std::string(kHeader) + "0.0,1,abc,3,0,0,0,1,0,0\n").find("t.csv:2: y_cm is not a finite number"),
      std::string::npos);
  EXPECT_NE(expect_error(std::string(kHeader) + "0.0,1,2,3,0,0,0,1,0\n").find("t.csv:2: expected 10 columns, got 9"),
            std::string::npos);
  EXPECT_NE(expect_error(std::string(kHeader) + "0.0,1,2,3,0,0,0,0,0,0\n").find("quaternion"), std::string::npos);
  EXPECT_NE(expect_error(std::string(kHeader) + "0.0,1,2,3,0,0,0,1,2,0\n").find("engage must be 0 or 1"),
            std::string::npos);
  EXPECT_NE(expect_error(std::string(kHeader) + "-1,1,2,3,0,0,0,1,0,0\n").find("time_s must be >= 0"),
            std::string::npos);
  EXPECT_NE(expect_error(std::string(kHeader) + "0,1,2,inf,0,0,0,1,0,0\n").find("z_cm"), std::string::npos);
  EXPECT_NE(expect_error(kHeader).find("t.csv: no samples"), std::string::npos);
  EXPECT_NE(expect_error("# only a comment\n").find("no header"), std::string::npos);
  try {
    load_controller_trace("/nonexistent/trace.csv");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/trace.csv: cannot open"), std::string::npos);
  }
}

TEST(ControllerTrace, ReplaysAgainstTheLocalClock) {
  const ControllerTrace tr =
      parse_controller_trace(std::string(kHeader) + "0,0,0,0,0,0,0,1,0,0\n2,100,0,0,0,0,0,1,1,0\n", "t");
  TraceControllerSource src(tr, 5'000'000'000);
  const auto s = src.poll(6'000'000'000);  // trace time 1 s
  ASSERT_TRUE(s.has_value());
  EXPECT_NEAR(s->position_U_cm.x(), 50.0, 1e-9);
  EXPECT_EQ(s->received_ns, 6'000'000'000);
  EXPECT_FALSE(src.finished(6'000'000'000));
  EXPECT_TRUE(src.finished(7'500'000'000));
}

TEST(ControllerTrace, ShippedPickAndPlaceTraceIsWellFormed) {
  const std::string dir = fovea::test::source_dir() + "/config/teleop/";
  const ControllerTrace tr = load_controller_trace(dir + "pick_and_place.csv");
  const std::vector<TaskTarget> targets = load_task_targets(dir + "pick_and_place_targets.csv");
  EXPECT_FALSE(tr.samples.front().engage);
  EXPECT_FALSE(tr.samples.back().engage);
  int engage_presses = 0, gripper_presses = 0;
  for (std::size_t i = 1; i < tr.samples.size(); ++i) {
    engage_presses += tr.samples[i].engage && !tr.samples[i - 1].engage;
    gripper_presses += tr.samples[i].gripper && !tr.samples[i - 1].gripper;
  }
  EXPECT_EQ(engage_presses, 2);   // engage, and one re-clutch
  EXPECT_EQ(gripper_presses, 6);  // close on three balls, open over the bowl three times
  ASSERT_EQ(targets.size(), 7u);
  EXPECT_EQ(targets[0].name, "red_ball");
  for (const TaskTarget& t : targets) EXPECT_LE(t.time_s, tr.duration_s());
}

TEST(TaskTargets, ParseAndErrors) {
  const auto t = parse_task_targets("name,time_s,x_m,y_m,z_m\nball,1.5,0.4,-0.2,0.03\n", "g.csv");
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t[0].name, "ball");
  EXPECT_TRUE(t[0].position_base_m.isApprox(Eigen::Vector3d(0.4, -0.2, 0.03)));
  EXPECT_THROW(parse_task_targets("name,time_s,x_m,y_m,z_m\n,1,0,0,0\n", "g.csv"), InputError);
  EXPECT_THROW(parse_task_targets("name,time_s,x_m,y_m,z_m\n", "g.csv"), InputError);
  EXPECT_THROW(parse_task_targets("name,t,x,y,z\nb,1,0,0,0\n", "g.csv"), InputError);
}

}  // namespace
}  // namespace fovea::client::teleop
