// Robot control costs per call: the DLS step of Eq. 4 (target ≤ 20 µs), its parts, one
// Teleoperator command, one arbiter command and one 1 kHz simulator step.
// Run: build/bin/bench_robot [--benchmark_filter=Dls]
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/common/robot/dls.hpp"
#include "fovea/server/robot/arbiter.hpp"
#include "fovea/server/robot/simulated_panda.hpp"

namespace {

using fovea::robot::JointVector;

// Configurations around the ready pose and a target 5 cm / 0.1 rad away from each.
struct Cases {
  std::vector<JointVector> q;
  std::vector<Eigen::Isometry3d> target;
};

const Cases& cases() {
  static const Cases c = [] {
    Cases out;
    std::mt19937 rng(1);
    std::normal_distribution<double> n(0.0, 0.3);
    const auto lim = fovea::robot::panda_limits();
    while (out.q.size() < 64) {
      JointVector q = fovea::robot::panda_ready_pose();
      for (int i = 0; i < 7; ++i) q[i] += n(rng);
      if (!fovea::robot::within_position_limits(q, lim)) continue;
      Eigen::Isometry3d T = fovea::robot::panda_forward_kinematics(q);
      T.translation() += Eigen::Vector3d(0.03, -0.03, 0.025);
      T.linear() = Eigen::AngleAxisd(0.1, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix() * T.linear();
      out.q.push_back(q);
      out.target.push_back(T);
    }
    return out;
  }();
  return c;
}

void BM_DlsStep(benchmark::State& state) {
  const Cases& c = cases();
  const auto lim = fovea::robot::panda_limits();
  std::size_t i = 0;
  for (auto _ : state) {
    const fovea::robot::DlsStep s = fovea::robot::dls_step(c.q[i], c.target[i], lim);
    benchmark::DoNotOptimize(s.dq_rad_s.data());
    i = (i + 1) % c.q.size();
  }
}
BENCHMARK(BM_DlsStep);

void BM_ForwardKinematics(benchmark::State& state) {
  const Cases& c = cases();
  std::size_t i = 0;
  for (auto _ : state) {
    const Eigen::Isometry3d T = fovea::robot::panda_forward_kinematics(c.q[i]);
    benchmark::DoNotOptimize(T.data());
    i = (i + 1) % c.q.size();
  }
}
BENCHMARK(BM_ForwardKinematics);

void BM_FkAndJacobian(benchmark::State& state) {
  const Cases& c = cases();
  const Eigen::Isometry3d tool = fovea::robot::franka_hand_tcp();
  std::size_t i = 0;
  Eigen::Isometry3d T;
  fovea::robot::Jacobian J;
  for (auto _ : state) {
    fovea::robot::panda_fk_and_jacobian(c.q[i], tool, T, J);
    benchmark::DoNotOptimize(J.data());
    i = (i + 1) % c.q.size();
  }
}
BENCHMARK(BM_FkAndJacobian);

// One engaged command: controller mapping (Eq. 5 + base placement), clutch, DLS, message.
void BM_TeleopCommand(benchmark::State& state) {
  fovea::client::teleop::Teleoperator t;
  fovea::robot::RobotState rs;
  const JointVector q = fovea::robot::panda_ready_pose();
  for (int i = 0; i < 7; ++i) rs.q_rad[static_cast<std::size_t>(i)] = q[i];
  std::int64_t now = 0;
  t.on_robot_state(rs, now);
  fovea::client::teleop::ControllerSample s;
  s.position_U_cm = {30, 10, 100};
  s.engage = true;
  s.received_ns = now;
  t.on_controller(s);
  for (auto _ : state) {
    now += 10'000'000;
    s.position_U_cm.x() += 1e-3;
    s.received_ns = now;
    t.on_controller(s);
    t.on_robot_state(rs, now);
    auto cmd = t.tick(now);
    benchmark::DoNotOptimize(cmd);
  }
  state.counters["engaged"] = t.status().engaged ? 1 : 0;
}
BENCHMARK(BM_TeleopCommand);

void BM_ArbiterSubmit(benchmark::State& state) {
  fovea::server::robot::SimulatedPanda sim;
  fovea::server::robot::RobotArbiter arbiter(sim);
  std::int64_t now = 1'000'000'000;
  arbiter.request_control(1, now);
  fovea::robot::RobotCommand c;
  c.joint_velocity_rad_s = {0.1, -0.1, 0.1, 0.1, 0.0, 0.2, 0.1};
  std::int64_t applied = 0;
  for (auto _ : state) {
    now += 10'000'000;
    ++c.sequence;
    c.operator_timestamp_ns = now;
    applied += arbiter.submit(1, c, now) == fovea::server::robot::CommandOutcome::kApplied;
  }
  // Every command must have been applied, or the benchmark measured the drop path.
  state.counters["applied_fraction"] = static_cast<double>(applied) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_ArbiterSubmit);

void BM_SimulatorStep(benchmark::State& state) {
  fovea::server::robot::SimulatedPanda sim;
  JointVector v;
  v << 0.1, -0.1, 0.1, 0.1, 0.0, 0.2, 0.1;
  for (auto _ : state) {
    sim.command_velocity(v);
    sim.step(0.001);
    v = -v;
  }
}
BENCHMARK(BM_SimulatorStep);

}  // namespace

BENCHMARK_MAIN();
