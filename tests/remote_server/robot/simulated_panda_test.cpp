#include "fovea/server/robot/simulated_panda.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <thread>

#include "fovea/common/error.hpp"

namespace fovea::server::robot {
namespace {

constexpr double kDt = 0.001;  // 1 kHz

JointVector unit(int i, double v) {
  JointVector x = JointVector::Zero();
  x[i] = v;
  return x;
}

TEST(SimulatedPanda, IntegratesVelocityAfterAnAccelerationRamp) {
  SimulatedPanda sim;
  const JointVector q0 = sim.read().q_rad;
  const double v = 0.6, a = sim.limits().ddq_max_rad_s2[0];  // 15 rad/s²: a 40-step ramp
  sim.command_velocity(unit(0, v));
  for (int k = 0; k < 1000; ++k) sim.step(kDt);
  const DriverState s = sim.read();
  EXPECT_NEAR(s.dq_rad_s[0], v, 1e-12);
  // Ramp of v/a seconds at constant acceleration, then constant speed: q = v·T − v²/(2a).
  EXPECT_NEAR(s.q_rad[0] - q0[0], v * 1.0 - v * v / (2 * a), 1e-9);
  EXPECT_TRUE((s.q_rad.tail<6>() - q0.tail<6>()).isZero(1e-15));  // nothing else moved
  EXPECT_EQ(s.time_ns, 1'000'000'000);
}

TEST(SimulatedPanda, RespectsVelocityAndAccelerationLimits) {
  SimulatedPanda sim;
  const JointLimits lim = sim.limits();
  JointVector wild;
  wild << 10, -10, 10, -10, 10, -10, 10;
  sim.command_velocity(wild);
  JointVector prev = sim.read().dq_rad_s;
  for (int k = 0; k < 400; ++k) {
    sim.step(kDt);
    const JointVector v = sim.read().dq_rad_s;
    EXPECT_TRUE(((v - prev).cwiseAbs().array() <= lim.ddq_max_rad_s2.array() * kDt * (1 + 1e-9)).all()) << k;
    EXPECT_TRUE((v.cwiseAbs().array() <= lim.dq_max_rad_s.array() * (1 + 1e-12)).all()) << k;
    prev = v;
  }
  // Joint 2 (7.5 rad/s²) needs 0.29 s to reach 2.175 rad/s: every joint is at its limit after 0.4 s
  // unless a position limit intervened.
  EXPECT_NEAR(std::abs(prev[0]), lim.dq_max_rad_s[0], 1e-9);
  EXPECT_NEAR(std::abs(prev[1]), lim.dq_max_rad_s[1], 1e-9);
}

TEST(SimulatedPanda, BrakesIntoPositionLimitsWithoutCrossingThem) {
  const JointLimits lim = fovea::robot::panda_limits();
  for (int joint = 0; joint < 7; ++joint) {
    for (double dir : {1.0, -1.0}) {
      SimulatedPanda sim;
      sim.command_velocity(unit(joint, dir * 100.0));
      double prev_v = 0;
      for (int k = 0; k < 5000; ++k) {
        sim.step(kDt);
        const DriverState s = sim.read();
        ASSERT_LE(s.q_rad[joint], lim.q_max_rad[joint]);
        ASSERT_GE(s.q_rad[joint], lim.q_min_rad[joint]);
        ASSERT_LE(std::abs(s.dq_rad_s[joint] - prev_v), lim.ddq_max_rad_s2[joint] * kDt * (1 + 1e-9))
            << "joint " << joint + 1 << " step " << k;
        prev_v = s.dq_rad_s[joint];
      }
      const DriverState s = sim.read();
      const double limit = dir > 0 ? lim.q_max_rad[joint] : lim.q_min_rad[joint];
      EXPECT_NEAR(s.q_rad[joint], limit, 1e-4) << "joint " << joint + 1;  // came to rest at the limit
      EXPECT_NEAR(s.dq_rad_s[joint], 0.0, 1e-9);
      EXPECT_EQ(s.position_limit_stops, 0u);  // braked, never stopped hard
    }
  }
}

TEST(SimulatedPanda, StopRampsEmergencyStopIsImmediateAndLatched) {
  SimulatedPanda sim;
  sim.command_velocity(unit(2, 1.0));
  for (int k = 0; k < 200; ++k) sim.step(kDt);
  ASSERT_NEAR(sim.read().dq_rad_s[2], 1.0, 1e-12);
  sim.stop();
  sim.step(kDt);
  EXPECT_NEAR(sim.read().dq_rad_s[2], 1.0 - 10.0 * kDt, 1e-12);  // ramped at q̈_max = 10 rad/s²
  sim.emergency_stop();
  EXPECT_TRUE(sim.read().dq_rad_s.isZero());  // at once, before any step
  const JointVector q = sim.read().q_rad;
  sim.command_velocity(unit(2, 1.0));  // ignored while latched
  for (int k = 0; k < 100; ++k) sim.step(kDt);
  EXPECT_TRUE(sim.read().q_rad.isApprox(q, 0.0));
  EXPECT_TRUE(sim.read().emergency_stopped);
  sim.release_emergency_stop();
  for (int k = 0; k < 100; ++k) sim.step(kDt);
  EXPECT_TRUE(sim.read().q_rad.isApprox(q, 0.0));  // stays at rest until commanded again
  sim.command_velocity(unit(2, 1.0));
  sim.step(kDt);
  EXPECT_GT(sim.read().dq_rad_s[2], 0.0);
}

TEST(SimulatedPanda, GripperMovesAtFiniteSpeedWithinItsStroke) {
  SimulatedPanda sim;
  EXPECT_DOUBLE_EQ(sim.read().gripper_width_m, 0.08);
  sim.command_gripper_width(0.0);
  for (int k = 0; k < 400; ++k) sim.step(kDt);
  EXPECT_NEAR(sim.read().gripper_width_m, 0.04, 1e-9);  // 0.1 m/s for 0.4 s
  for (int k = 0; k < 600; ++k) sim.step(kDt);
  EXPECT_NEAR(sim.read().gripper_width_m, 0.0, 1e-12);
  sim.command_gripper_width(0.5);  // beyond the stroke
  EXPECT_DOUBLE_EQ(sim.read().gripper_target_m, 0.08);
  for (int k = 0; k < 2000; ++k) sim.step(kDt);
  EXPECT_NEAR(sim.read().gripper_width_m, 0.08, 1e-12);
}

TEST(SimulatedPanda, RejectsBadConfiguration) {
  SimulatedPandaConfig c;
  c.initial_q_rad = JointVector::Zero();  // q4 = 0 is beyond its limit
  try {
    SimulatedPanda sim(c);
    FAIL() << "accepted an initial configuration outside the limits";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("initial_q_rad"), std::string::npos) << e.what();
  }
  c = {};
  c.rate_hz = 0;
  EXPECT_THROW(SimulatedPanda{c}, InputError);
  c = {};
  c.initial_gripper_width_m = 0.1;
  EXPECT_THROW(SimulatedPanda{c}, InputError);
}

TEST(SimulatedPanda, RealTimeThreadStepsAndCallsTheHook) {
  SimulatedPanda sim;
  std::atomic<int> ticks{0};
  std::atomic<std::int64_t> last_now{0};
  sim.command_velocity(unit(0, 0.2));
  sim.start_realtime([&](std::int64_t now) {
    last_now = now;
    ++ticks;
  });
  // Wait (not a timing assertion) until the thread has run 200 steps; generous deadline.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (ticks.load() < 200 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  sim.stop_realtime();
  const int n = ticks.load();
  ASSERT_GE(n, 200);
  const DriverState s = sim.read();
  EXPECT_EQ(s.time_ns, static_cast<std::int64_t>(n) * 1'000'000);  // one 1 ms step per hook call
  EXPECT_GT(s.q_rad[0], fovea::robot::panda_ready_pose()[0]);
  EXPECT_GT(last_now.load(), 0);
  sim.stop_realtime();  // idempotent
}

}  // namespace
}  // namespace fovea::server::robot
