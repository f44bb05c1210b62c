// In-process closed loop of the Teleop trial (§6): the recorded pick-and-place controller trace
// drives Teleoperator → RobotArbiter → SimulatedPanda on one simulated clock at 1 kHz, with a
// one-way delay on commands and on states as a network would add. The tool must reach every
// target of config/teleop/pick_and_place_targets.csv within 5 mm, the gripper must be closed while
// carrying and open after each drop, and no command may be dropped or refused on the way.
#include <gtest/gtest.h>

#include <deque>
#include <iostream>

#include "fovea/client/teleop/controller.hpp"
#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/server/robot/arbiter.hpp"
#include "fovea/server/robot/simulated_panda.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client::teleop {
namespace {

using fovea::robot::JointVector;
namespace sr = fovea::server::robot;
constexpr std::int64_t kMs = 1'000'000;

struct RunResult {
  std::vector<double> error_mm;          // per target
  std::vector<double> gripper_after_mm;  // gripper width 1.5 s after each target's press
  sr::DriverState final_state;
  RobotState final_robot_state;
  double max_speed_ratio = 0;  // max |q̇_i|/q̇_max_i seen on the robot
};

RunResult run_trace(const ControllerTrace& trace, const std::vector<TaskTarget>& targets, std::int64_t delay_ns) {
  sr::SimulatedPanda sim;
  sr::RobotArbiter arbiter(sim);
  Teleoperator teleop;
  const std::int64_t t0 = 10'000 * kMs;
  TraceControllerSource source(trace, t0);
  constexpr fovea::robot::OperatorId kPilot = 7;
  EXPECT_EQ(arbiter.request_control(kPilot, t0), sr::ControlReply::kGranted);

  std::deque<std::pair<std::int64_t, RobotCommand>> commands_in_flight;
  std::deque<std::pair<std::int64_t, RobotState>> states_in_flight;
  RunResult out;
  out.error_mm.assign(targets.size(), -1.0);
  out.gripper_after_mm.assign(targets.size(), -1.0);
  const auto lim = sim.limits();
  const std::int64_t end = t0 + static_cast<std::int64_t>((trace.duration_s() + 1.0) * 1e9);
  for (std::int64_t now = t0; now <= end; now += kMs) {
    // Operator site.
    teleop.on_controller(*source.poll(now));
    while (!states_in_flight.empty() && states_in_flight.front().first <= now) {
      teleop.on_robot_state(states_in_flight.front().second, now);
      states_in_flight.pop_front();
    }
    if (auto cmd = teleop.tick(now)) commands_in_flight.emplace_back(now + delay_ns, *cmd);
    // Remote site.
    while (!commands_in_flight.empty() && commands_in_flight.front().first <= now) {
      const auto outcome = arbiter.submit(kPilot, commands_in_flight.front().second, now);
      EXPECT_TRUE(outcome == sr::CommandOutcome::kApplied || outcome == sr::CommandOutcome::kAppliedClamped)
          << sr::to_string(outcome);
      commands_in_flight.pop_front();
    }
    arbiter.tick(now);
    sim.step(0.001);
    if (auto st = arbiter.poll_state(now)) states_in_flight.emplace_back(now + delay_ns, *st);
    const sr::DriverState d = sim.read();
    out.max_speed_ratio =
        std::max(out.max_speed_ratio, d.dq_rad_s.cwiseAbs().cwiseQuotient(lim.dq_max_rad_s).maxCoeff());
    // Scoring.
    const double t = static_cast<double>(now - t0) * 1e-9;
    for (std::size_t i = 0; i < targets.size(); ++i) {
      if (out.error_mm[i] < 0 && t >= targets[i].time_s) {
        const Eigen::Vector3d p = fovea::robot::panda_forward_kinematics(d.q_rad).translation();
        out.error_mm[i] = 1000.0 * (p - targets[i].position_base_m).norm();
      }
      if (out.gripper_after_mm[i] < 0 && t >= targets[i].time_s + 1.5)
        out.gripper_after_mm[i] = 1000.0 * d.gripper_width_m;
    }
  }
  out.final_state = sim.read();
  out.final_robot_state = arbiter.snapshot(end);
  return out;
}

// One-way network delay of commands and of states, in ms: a LAN and a long-distance link.
class PickAndPlace : public ::testing::TestWithParam<int> {};

TEST_P(PickAndPlace, ClosedLoopReachesEveryTargetWithin5mm) {
  const std::string dir = fovea::test::source_dir() + "/config/teleop/";
  const ControllerTrace trace = load_controller_trace(dir + "pick_and_place.csv");
  const std::vector<TaskTarget> targets = load_task_targets(dir + "pick_and_place_targets.csv");
  ASSERT_EQ(targets.size(), 7u);
  const RunResult r = run_trace(trace, targets, GetParam() * kMs);
  std::cout << "  one-way delay " << GetParam() << " ms\n";
  for (std::size_t i = 0; i < targets.size(); ++i) {
    std::cout << "  " << targets[i].name << ": " << r.error_mm[i] << " mm, gripper " << r.gripper_after_mm[i]
              << " mm\n";
    EXPECT_GE(r.error_mm[i], 0.0) << targets[i].name << " never scored";
    EXPECT_LT(r.error_mm[i], 5.0) << targets[i].name;
  }
  // Balls are picked (gripper closes after the press at the ball) and dropped (opens over the bowl).
  for (std::size_t i = 0; i + 1 < targets.size(); ++i) {
    const bool at_ball = targets[i].name.find("_ball") != std::string::npos;
    if (at_ball)
      EXPECT_LT(r.gripper_after_mm[i], 1.0) << targets[i].name;
    else
      EXPECT_GT(r.gripper_after_mm[i], 79.0) << targets[i].name;
  }
  EXPECT_EQ(r.final_robot_state.dropped_stale_count, 0u);
  EXPECT_EQ(r.final_robot_state.dropped_out_of_order_count, 0u);
  EXPECT_EQ(r.final_robot_state.watchdog_trip_count, 0u);
  EXPECT_TRUE(fovea::robot::within_position_limits(r.final_state.q_rad, fovea::robot::panda_limits()));
  EXPECT_EQ(r.final_state.position_limit_stops, 0u);
  EXPECT_LE(r.max_speed_ratio, 1.0 + 1e-12);
  std::cout << "  max |dq|/dq_max " << r.max_speed_ratio << ", clamped commands " << r.final_robot_state.clamped_count
            << "\n";
}

INSTANTIATE_TEST_SUITE_P(Delays, PickAndPlace, ::testing::Values(5, 40),
                         [](const ::testing::TestParamInfo<int>& i) { return std::to_string(i.param) + "ms"; });

}  // namespace
}  // namespace fovea::client::teleop
