#include "fovea/client/teleop/teleoperator.hpp"

#include <gtest/gtest.h>

#include "fovea/common/error.hpp"

namespace fovea::client::teleop {
namespace {

using fovea::robot::JointVector;
namespace cf = fovea::robot::command_flags;
namespace sf = fovea::robot::state_flags;
constexpr std::int64_t kMs = 1'000'000;

RobotState state_at(const JointVector& q, std::uint32_t flags = 0) {
  RobotState s;
  for (int i = 0; i < 7; ++i) s.q_rad[static_cast<std::size_t>(i)] = q[i];
  s.flags = flags;
  return s;
}

ControllerSample controller(const Eigen::Vector3d& p_cm, bool engage, bool gripper, std::int64_t now,
                            const Eigen::Quaterniond& q =
                                Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.3, 1, 0.2).normalized()))) {
  ControllerSample s;
  s.position_U_cm = p_cm;
  s.orientation_U = q;
  s.engage = engage;
  s.gripper = gripper;
  s.received_ns = now;
  return s;
}

JointVector velocities(const RobotCommand& c) {
  JointVector v;
  for (int i = 0; i < 7; ++i) v[i] = c.joint_velocity_rad_s[static_cast<std::size_t>(i)];
  return v;
}

TEST(Teleoperator, MapsUnrealMotionToTheBaseFrame) {
  const Teleoperator t;
  const Eigen::Isometry3d a = t.controller_in_base(Eigen::Isometry3d::Identity());
  auto moved = [&](const Eigen::Vector3d& d_cm) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = d_cm;
    return Eigen::Vector3d(t.controller_in_base(T).translation() - a.translation());
  };
  EXPECT_TRUE(moved({10, 0, 0}).isApprox(Eigen::Vector3d(0.1, 0, 0), 1e-12));   // forward → base x
  EXPECT_TRUE(moved({0, 10, 0}).isApprox(Eigen::Vector3d(0, -0.1, 0), 1e-12));  // right → base −y
  EXPECT_TRUE(moved({0, 0, 10}).isApprox(Eigen::Vector3d(0, 0, 0.1), 1e-12));   // up → base z
  // A yaw of θ about Unreal's z (left-handed) is a yaw of −θ about the base's z (right-handed).
  Eigen::Isometry3d yaw = Eigen::Isometry3d::Identity();
  yaw.linear() = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Matrix3d R = t.controller_in_base(yaw).linear() * a.linear().transpose();  // the motion, in base
  EXPECT_NEAR(t.controller_in_base(yaw).linear().determinant(), 1.0, 1e-12);
  EXPECT_TRUE(R.isApprox(Eigen::AngleAxisd(-0.5, Eigen::Vector3d::UnitZ()).toRotationMatrix(), 1e-12));
  // A base placement moves the mapping: the robot turned 90° about the map's up axis.
  TeleopConfig c;
  c.T_map_base.linear() =
      Eigen::AngleAxisd(EIGEN_PI / 2, Eigen::Vector3d::UnitY()).toRotationMatrix() * c.T_map_base.linear();
  const Teleoperator turned(c);
  Eigen::Isometry3d fwd = Eigen::Isometry3d::Identity();
  fwd.translation() = Eigen::Vector3d(10, 0, 0);
  const Eigen::Vector3d d = turned.controller_in_base(fwd).translation() -
                            turned.controller_in_base(Eigen::Isometry3d::Identity()).translation();
  EXPECT_TRUE(d.isApprox(Eigen::Vector3d(0, -0.1, 0), 1e-12)) << d.transpose();
}

TEST(Teleoperator, ClutchFollowsMotionSinceEngagingAndHoldsWhenReleased) {
  Teleoperator t;
  const JointVector q = fovea::robot::panda_ready_pose();
  const Eigen::Isometry3d E0 = fovea::robot::panda_forward_kinematics(q);
  std::int64_t now = 100 * kMs;
  t.on_robot_state(state_at(q), now);
  // Motion before engaging is ignored.
  t.on_controller(controller({30, 10, 100}, false, false, now));
  auto c = t.tick(now);
  ASSERT_TRUE(c.has_value());
  EXPECT_TRUE(velocities(*c).isZero());
  t.on_controller(controller({40, 10, 100}, false, false, now));
  now += 10 * kMs;
  EXPECT_TRUE(velocities(*t.tick(now)).isZero());

  // Engage at (40, 10, 100), then move 5 cm forward and 3 cm right, and rotate.
  t.on_controller(controller({40, 10, 100}, true, false, now));
  EXPECT_TRUE(t.status().engaged);
  const Eigen::Quaterniond q1 = Eigen::Quaterniond(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ())) *
                                Eigen::Quaterniond(Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.3, 1, 0.2).normalized()));
  t.on_controller(controller({45, 13, 100}, true, false, now, q1));
  now += 10 * kMs;
  c = t.tick(now);
  ASSERT_TRUE(c.has_value());
  const auto des = t.status().desired_tool_pose;
  ASSERT_TRUE(des.has_value());
  EXPECT_TRUE(des->translation().isApprox(E0.translation() + Eigen::Vector3d(0.05, -0.03, 0), 1e-12));
  const Eigen::Matrix3d dR = Eigen::AngleAxisd(-0.2, Eigen::Vector3d::UnitZ()).toRotationMatrix();  // U yaw → base
  EXPECT_TRUE(des->linear().isApprox(dR * E0.linear(), 1e-12));
  const JointVector expected = fovea::robot::dls_step(q, *des, fovea::robot::panda_limits()).dq_rad_s;
  EXPECT_TRUE(velocities(*c).isApprox(expected, 1e-12));
  EXPECT_GT(velocities(*c).norm(), 1e-3);

  // Release: commands keep flowing, with zero velocity; the controller moving back is ignored.
  t.on_controller(controller({20, 0, 90}, false, false, now, q1));
  now += 10 * kMs;
  c = t.tick(now);
  ASSERT_TRUE(c.has_value());
  EXPECT_TRUE(velocities(*c).isZero());
  EXPECT_FALSE(t.status().engaged);
  // Re-engage from the new place: the tool target is where the tool is — no jump.
  const JointVector q2 = q + 0.05 * JointVector::Ones();
  t.on_robot_state(state_at(q2), now);
  t.on_controller(controller({20, 0, 90}, true, false, now, q1));
  now += 10 * kMs;
  c = t.tick(now);
  EXPECT_TRUE(t.status().desired_tool_pose->isApprox(fovea::robot::panda_forward_kinematics(q2), 1e-12));
  EXPECT_LT(velocities(*c).norm(), 1e-12);
}

TEST(Teleoperator, EngagingWaitsForAJointState) {
  Teleoperator t;
  std::int64_t now = 0;
  t.on_controller(controller({0, 0, 100}, true, false, now));
  EXPECT_FALSE(t.status().engaged);
  EXPECT_TRUE(velocities(*t.tick(now)).isZero());  // commands flow anyway
  t.on_robot_state(state_at(fovea::robot::panda_ready_pose()), now);
  t.on_controller(controller({5, 0, 100}, true, false, now));
  now += 10 * kMs;
  t.tick(now);
  EXPECT_TRUE(t.status().engaged);  // anchored at the first tick with a state, at the current pose
  EXPECT_TRUE(t.status().desired_tool_pose->isApprox(
      fovea::robot::panda_forward_kinematics(fovea::robot::panda_ready_pose()), 1e-12));
}

TEST(Teleoperator, SecondButtonTogglesTheGripper) {
  Teleoperator t;
  std::int64_t now = 0;
  t.on_robot_state(state_at(fovea::robot::panda_ready_pose()), now);  // reports open
  t.on_controller(controller({0, 0, 100}, false, false, now));
  EXPECT_EQ(t.tick(now)->gripper.mode, fovea::robot::GripperMode::kNone);
  auto press = [&] {
    t.on_controller(controller({0, 0, 100}, false, true, now));
    t.on_controller(controller({0, 0, 100}, false, true, now));  // held: no second toggle
    t.on_controller(controller({0, 0, 100}, false, false, now));
    now += 10 * kMs;
    return t.tick(now)->gripper.mode;
  };
  EXPECT_EQ(press(), fovea::robot::GripperMode::kClose);
  now += 10 * kMs;
  EXPECT_EQ(t.tick(now)->gripper.mode, fovea::robot::GripperMode::kClose);  // the intent is repeated
  EXPECT_EQ(press(), fovea::robot::GripperMode::kOpen);
  // Starting from a robot that reports a closed gripper, the first press opens it.
  Teleoperator u;
  u.on_robot_state(state_at(fovea::robot::panda_ready_pose(), sf::kGripperClosed), 0);
  u.on_controller(controller({0, 0, 100}, false, true, 0));
  EXPECT_EQ(u.tick(0)->gripper.mode, fovea::robot::GripperMode::kOpen);
}

TEST(Teleoperator, CommandsAtTheConfiguredRateWithSequenceAndTimestamp) {
  Teleoperator t;  // 100 Hz
  std::vector<RobotCommand> out;
  for (std::int64_t now = 0; now < 1000 * kMs; now += kMs) {
    if (auto c = t.tick(now)) out.push_back(*c);
  }
  ASSERT_EQ(out.size(), 100u);
  for (std::size_t i = 0; i < out.size(); ++i) {
    EXPECT_EQ(out[i].sequence, i + 1);
    EXPECT_EQ(out[i].operator_timestamp_ns, static_cast<std::int64_t>(i) * 10 * kMs);
  }
  TeleopConfig c;
  c.command_rate_hz = 250;
  Teleoperator fast(c);
  int n = 0;
  for (std::int64_t now = 0; now < 1000 * kMs; now += kMs) n += fast.tick(now).has_value();
  EXPECT_EQ(n, 250);
}

TEST(Teleoperator, StaleInputOrStateGiveZeroVelocity) {
  Teleoperator t;
  std::int64_t now = 0;
  const JointVector q = fovea::robot::panda_ready_pose();
  t.on_robot_state(state_at(q), now);
  t.on_controller(controller({0, 0, 100}, true, false, now));
  t.on_controller(controller({10, 0, 100}, true, false, now));
  ASSERT_GT(velocities(*t.tick(now)).norm(), 1e-3);
  // The controller goes silent for longer than max_input_age_s: released.
  now += 300 * kMs;
  t.on_robot_state(state_at(q), now);
  EXPECT_TRUE(velocities(*t.tick(now)).isZero());
  EXPECT_FALSE(t.status().engaged);
  // It comes back with the button still held: that is a new press, anchored afresh (no jump).
  t.on_controller(controller({50, 0, 100}, true, false, now));
  now += 10 * kMs;
  EXPECT_LT(velocities(*t.tick(now)).norm(), 1e-12);
  EXPECT_TRUE(t.status().engaged);
  t.on_controller(controller({60, 0, 100}, true, false, now));
  now += 10 * kMs;
  EXPECT_GT(velocities(*t.tick(now)).norm(), 1e-3);
  // Joint states stop arriving: zero velocity.
  now += 300 * kMs;
  t.on_controller(controller({60, 0, 100}, true, false, now));
  EXPECT_TRUE(velocities(*t.tick(now)).isZero());
}

TEST(Teleoperator, EmergencyStopFlagsUntilReset) {
  Teleoperator t;
  std::int64_t now = 0;
  t.request_emergency_stop();
  for (int k = 0; k < 3; ++k, now += 10 * kMs) EXPECT_EQ(t.tick(now)->flags, cf::kEmergencyStop);
  t.request_reset();
  EXPECT_EQ(t.tick(now)->flags, cf::kResetEmergencyStop);
  now += 10 * kMs;
  EXPECT_EQ(t.tick(now)->flags, 0u);
}

TEST(Teleoperator, ValidatesItsConfiguration) {
  TeleopConfig c;
  EXPECT_NO_THROW(validate(c, "client.yaml"));
  c.command_rate_hz = 0;
  EXPECT_THROW(validate(c, "client.yaml"), InputError);
  c = {};
  c.T_map_base.linear() *= -1.0;  // a reflection is not a placement
  try {
    validate(c, "client.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("client.yaml: T_map_base"), std::string::npos);
  }
  c = {};
  c.dls.gain_kp_per_s = -1;
  EXPECT_THROW(Teleoperator{c}, InputError);
}

}  // namespace
}  // namespace fovea::client::teleop
