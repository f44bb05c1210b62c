#include "fovea/server/robot/arbiter.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include "fovea/common/error.hpp"
#include "fovea/server/robot/simulated_panda.hpp"

namespace fovea::server::robot {
namespace {

namespace cf = fovea::robot::command_flags;
namespace sf = fovea::robot::state_flags;
using fovea::robot::GripperMode;

constexpr std::int64_t kMs = 1'000'000;
constexpr OperatorId kAlice = 1, kBob = 2;

// The arbiter and the simulator on one simulated clock, stepped at 1 kHz like the daemon's loop.
struct Rig {
  SimulatedPanda sim;
  RobotArbiter arbiter{sim};
  std::int64_t now = 1'000 * kMs;
  std::uint64_t seq = 0;

  void run_ms(int ms) {
    for (int k = 0; k < ms; ++k) {
      now += kMs;
      arbiter.tick(now);
      sim.step(0.001);
    }
  }
  RobotCommand command(const JointVector& dq, std::int64_t stamp_offset_ns = 0) {
    RobotCommand c;
    c.sequence = ++seq;
    c.operator_timestamp_ns = now + stamp_offset_ns;
    for (int i = 0; i < 7; ++i) c.joint_velocity_rad_s[static_cast<std::size_t>(i)] = dq[i];
    return c;
  }
};

JointVector some_velocity() {
  JointVector v;
  v << 0.3, -0.2, 0.1, 0.25, -0.1, 0.2, 0.4;
  return v;
}

TEST(RobotArbiter, OneOperatorHoldsControlOthersAreRefusedButSeeStates) {
  Rig r;
  EXPECT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  EXPECT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kAlreadyHolding);
  EXPECT_EQ(r.arbiter.request_control(kBob, r.now), ControlReply::kRefused);
  EXPECT_EQ(r.arbiter.request_control(fovea::robot::kNoOperator, r.now), ControlReply::kInvalidOperator);
  EXPECT_EQ(r.arbiter.pilot(), kAlice);

  const JointVector q0 = r.sim.read().q_rad;
  EXPECT_EQ(r.arbiter.submit(kBob, r.command(some_velocity()), r.now), CommandOutcome::kRefusedNotPilot);
  r.run_ms(50);
  EXPECT_TRUE(r.sim.read().q_rad.isApprox(q0, 0.0)) << "Bob's command moved the robot";
  EXPECT_EQ(r.arbiter.release_control(kBob, r.now), ControlReply::kNotHolding);

  // Bob still gets the state, marked as not his to command.
  const auto st = r.arbiter.poll_state(r.now);
  ASSERT_TRUE(st.has_value());
  const RobotState bob = fovea::robot::state_for_recipient(*st, kBob);
  const RobotState alice = fovea::robot::state_for_recipient(*st, kAlice);
  EXPECT_EQ(bob.pilot, kAlice);
  EXPECT_TRUE(bob.flags & sf::kControlTaken);
  EXPECT_FALSE(bob.flags & sf::kHoldingControl);
  EXPECT_TRUE(alice.flags & sf::kHoldingControl);
  EXPECT_EQ(st->refused_count, 1u);

  EXPECT_EQ(r.arbiter.release_control(kAlice, r.now), ControlReply::kReleased);
  EXPECT_EQ(r.arbiter.request_control(kBob, r.now), ControlReply::kGranted);
  EXPECT_EQ(r.arbiter.submit(kBob, r.command(some_velocity()), r.now), CommandOutcome::kApplied);
  r.run_ms(50);
  EXPECT_FALSE(r.sim.read().q_rad.isApprox(q0, 0.0));
}

TEST(RobotArbiter, DropsOutOfOrderAndStaleCommands) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  RobotCommand c5 = r.command(some_velocity());
  c5.sequence = 5;
  EXPECT_EQ(r.arbiter.submit(kAlice, c5, r.now), CommandOutcome::kApplied);
  RobotCommand c4 = c5;
  c4.sequence = 4;
  EXPECT_EQ(r.arbiter.submit(kAlice, c4, r.now), CommandOutcome::kDroppedOutOfOrder);
  EXPECT_EQ(r.arbiter.submit(kAlice, c5, r.now), CommandOutcome::kDroppedOutOfOrder);  // duplicate

  RobotCommand old = c5;
  old.sequence = 6;
  old.operator_timestamp_ns = r.now - 150 * kMs;  // older than max_command_age_s = 0.1 s
  EXPECT_EQ(r.arbiter.submit(kAlice, old, r.now), CommandOutcome::kDroppedStale);
  RobotCommand future = old;
  future.operator_timestamp_ns = r.now + 500 * kMs;  // a broken clock
  EXPECT_EQ(r.arbiter.submit(kAlice, future, r.now), CommandOutcome::kDroppedStale);
  RobotCommand fresh = old;
  fresh.operator_timestamp_ns = r.now - 50 * kMs;
  EXPECT_EQ(r.arbiter.submit(kAlice, fresh, r.now), CommandOutcome::kApplied);  // seq 6 was not consumed by the drops

  // The operator's clock runs 2 s ahead of the server's: with the offset known, its commands are fresh.
  r.arbiter.set_clock_offset(kAlice, 2'000 * kMs);
  RobotCommand ahead = r.command(some_velocity(), 2'000 * kMs);
  ahead.sequence = 7;
  EXPECT_EQ(r.arbiter.submit(kAlice, ahead, r.now), CommandOutcome::kApplied);

  RobotCommand nan = r.command(some_velocity(), 2'000 * kMs);
  nan.sequence = 8;
  nan.joint_velocity_rad_s[3] = std::nan("");
  EXPECT_EQ(r.arbiter.submit(kAlice, nan, r.now), CommandOutcome::kDroppedInvalid);

  const RobotState s = r.arbiter.snapshot(r.now);
  EXPECT_EQ(s.dropped_out_of_order_count, 2u);
  EXPECT_EQ(s.dropped_stale_count, 2u);
  EXPECT_EQ(s.last_command_sequence, 7u);
}

TEST(RobotArbiter, ClampsCommandsBeyondTheLimitsAndCountsThem) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  const JointLimits lim = r.sim.limits();
  JointVector too_fast = 3.0 * lim.dq_max_rad_s;
  too_fast[1] = -too_fast[1];
  too_fast[6] = 0.5 * too_fast[6];
  EXPECT_EQ(r.arbiter.submit(kAlice, r.command(too_fast), r.now), CommandOutcome::kAppliedClamped);
  const JointVector target = r.sim.read().dq_target_rad_s;
  EXPECT_TRUE(target.isApprox(too_fast / 3.0, 1e-12)) << target.transpose();  // direction kept
  EXPECT_TRUE((target.cwiseAbs().array() <= lim.dq_max_rad_s.array() * (1 + 1e-12)).all());
  RobotCommand width = r.command(JointVector::Zero());
  width.gripper = {GripperMode::kWidth, 0.2};
  EXPECT_EQ(r.arbiter.submit(kAlice, width, r.now), CommandOutcome::kAppliedClamped);
  EXPECT_DOUBLE_EQ(r.sim.read().gripper_target_m, 0.08);
  EXPECT_EQ(r.arbiter.submit(kAlice, r.command(0.5 * lim.dq_max_rad_s), r.now), CommandOutcome::kApplied);
  const RobotState s = r.arbiter.snapshot(r.now);
  EXPECT_EQ(s.clamped_count, 2u);
  EXPECT_FALSE(s.flags & sf::kLastCommandClamped);
}

// Commands at 100 Hz for 0.5 s, then nothing: the watchdog must stop the arm, ramped.
TEST(RobotArbiter, WatchdogStopsTheRobotWhenCommandsStop) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  const JointVector v = some_velocity();
  for (int k = 0; k < 50; ++k) {
    ASSERT_EQ(r.arbiter.submit(kAlice, r.command(v), r.now), CommandOutcome::kApplied);
    r.run_ms(10);
  }
  ASSERT_TRUE(r.sim.read().dq_rad_s.isApprox(v, 1e-12));
  const std::int64_t last_command = r.now - 10 * kMs;
  // Until the timeout (100 ms after the last accepted command) the arm keeps going.
  while (r.now < last_command + 100 * kMs) r.run_ms(1);
  EXPECT_TRUE(r.sim.read().dq_rad_s.isApprox(v, 1e-12));
  EXPECT_FALSE(r.arbiter.snapshot(r.now).flags & sf::kWatchdogTripped);
  // Then it ramps down within the acceleration limits and comes to rest.
  const JointLimits lim = r.sim.limits();
  JointVector prev = r.sim.read().dq_rad_s;
  bool decelerated = false;
  for (int k = 0; k < 200; ++k) {
    r.run_ms(1);
    const JointVector now_v = r.sim.read().dq_rad_s;
    ASSERT_TRUE(((now_v - prev).cwiseAbs().array() <= lim.ddq_max_rad_s2.array() * 0.001 * (1 + 1e-9)).all());
    decelerated = decelerated || now_v.norm() < prev.norm();
    prev = now_v;
  }
  EXPECT_TRUE(decelerated);
  EXPECT_TRUE(r.sim.read().dq_rad_s.isZero(1e-12));
  const RobotState s = r.arbiter.snapshot(r.now);
  EXPECT_TRUE(s.flags & sf::kWatchdogTripped);
  EXPECT_EQ(s.watchdog_trip_count, 1u);
  EXPECT_EQ(s.pilot, kAlice);  // still the pilot: a fresh command resumes
  EXPECT_EQ(r.arbiter.submit(kAlice, r.command(v), r.now), CommandOutcome::kApplied);
  r.run_ms(100);
  EXPECT_TRUE(r.sim.read().dq_rad_s.isApprox(v, 1e-12));
  EXPECT_FALSE(r.arbiter.snapshot(r.now).flags & sf::kWatchdogTripped);
}

TEST(RobotArbiter, WatchdogTripsWhenOnlyStaleCommandsArrive) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  ASSERT_EQ(r.arbiter.submit(kAlice, r.command(some_velocity()), r.now), CommandOutcome::kApplied);
  for (int k = 0; k < 30; ++k) {  // a lagging link: every command arrives 200 ms late
    r.arbiter.submit(kAlice, r.command(some_velocity(), -200 * kMs), r.now);
    r.run_ms(10);
  }
  EXPECT_TRUE(r.sim.read().dq_rad_s.isZero(1e-12));
  EXPECT_EQ(r.arbiter.snapshot(r.now).watchdog_trip_count, 1u);
}

// A safety stop is on record: the watchdog logs why it stopped the robot, once per trip.
TEST(RobotArbiter, WatchdogStopsAreLogged) {
  auto sink = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(64);
  auto old = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>("capture", sink));
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  ASSERT_EQ(r.arbiter.submit(kAlice, r.command(some_velocity()), r.now), CommandOutcome::kApplied);
  r.run_ms(500);  // no more commands: the watchdog trips
  r.arbiter.operator_disconnected(kAlice, r.now);  // already tripped: no second line
  spdlog::set_default_logger(old);
  int lines = 0;
  for (const auto& m : sink->last_formatted())
    if (m.find("robot stopped by the watchdog") != std::string::npos) {
      ++lines;
      EXPECT_NE(m.find("no command from the pilot"), std::string::npos) << m;
    }
  EXPECT_EQ(lines, 1);
}

TEST(RobotArbiter, PilotDisconnectStopsTheRobotAndFreesControl) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  ASSERT_EQ(r.arbiter.submit(kAlice, r.command(some_velocity()), r.now), CommandOutcome::kApplied);
  r.run_ms(100);
  ASSERT_GT(r.sim.read().dq_rad_s.norm(), 0.1);
  r.arbiter.operator_disconnected(kBob, r.now);  // an observer leaving changes nothing
  r.run_ms(5);
  EXPECT_GT(r.sim.read().dq_rad_s.norm(), 0.1);
  r.arbiter.operator_disconnected(kAlice, r.now);
  EXPECT_EQ(r.arbiter.pilot(), fovea::robot::kNoOperator);
  r.run_ms(100);  // 0.4 rad/s at ≥ 10 rad/s² stops within 40 ms
  EXPECT_TRUE(r.sim.read().dq_rad_s.isZero(1e-12));
  const RobotState s = r.arbiter.snapshot(r.now);
  EXPECT_TRUE(s.flags & sf::kWatchdogTripped);
  EXPECT_FALSE(s.flags & sf::kControlTaken);
  EXPECT_EQ(r.arbiter.request_control(kBob, r.now), ControlReply::kGranted);
}

TEST(RobotArbiter, EmergencyStopIsImmediateLatchedAndResetOnlyByThePilot) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  ASSERT_EQ(r.arbiter.submit(kAlice, r.command(some_velocity()), r.now), CommandOutcome::kApplied);
  r.run_ms(100);
  ASSERT_GT(r.sim.read().dq_rad_s.norm(), 0.1);
  // An observer may stop the robot; an old, out-of-sequence e-stop still counts.
  RobotCommand stop;
  stop.flags = cf::kEmergencyStop;
  stop.operator_timestamp_ns = r.now - 10'000 * kMs;
  EXPECT_EQ(r.arbiter.submit(kBob, stop, r.now), CommandOutcome::kEmergencyStopEngaged);
  EXPECT_TRUE(r.sim.read().dq_rad_s.isZero());  // at once, no step in between
  const JointVector q = r.sim.read().q_rad;
  EXPECT_EQ(r.arbiter.submit(kAlice, r.command(some_velocity()), r.now), CommandOutcome::kIgnoredEmergencyStop);
  r.run_ms(200);
  EXPECT_TRUE(r.sim.read().q_rad.isApprox(q, 0.0));
  EXPECT_TRUE(r.arbiter.snapshot(r.now).flags & sf::kEmergencyStop);

  RobotCommand reset = r.command(JointVector::Zero());
  reset.flags = cf::kResetEmergencyStop;
  EXPECT_EQ(r.arbiter.submit(kBob, reset, r.now), CommandOutcome::kRefusedNotPilot);
  EXPECT_FALSE(r.arbiter.reset_emergency_stop(kBob, r.now));
  EXPECT_TRUE(r.arbiter.snapshot(r.now).flags & sf::kEmergencyStop);
  EXPECT_EQ(r.arbiter.submit(kAlice, reset, r.now), CommandOutcome::kEmergencyStopReset);
  EXPECT_FALSE(r.arbiter.snapshot(r.now).flags & sf::kEmergencyStop);
  r.run_ms(5);
  EXPECT_TRUE(r.sim.read().q_rad.isApprox(q, 0.0));  // a reset is no motion
  EXPECT_EQ(r.arbiter.submit(kAlice, r.command(some_velocity()), r.now), CommandOutcome::kApplied);
  r.run_ms(5);
  EXPECT_FALSE(r.sim.read().q_rad.isApprox(q, 0.0));
}

TEST(RobotArbiter, GripperCommands) {
  Rig r;
  ASSERT_EQ(r.arbiter.request_control(kAlice, r.now), ControlReply::kGranted);
  RobotCommand c = r.command(JointVector::Zero());
  c.gripper.mode = GripperMode::kClose;
  ASSERT_EQ(r.arbiter.submit(kAlice, c, r.now), CommandOutcome::kApplied);
  for (int k = 0; k < 9; ++k) {  // keep the watchdog fed while the fingers close (0.8 s)
    r.run_ms(90);
    r.arbiter.submit(kAlice, r.command(JointVector::Zero()), r.now);
  }
  RobotState s = r.arbiter.snapshot(r.now);
  EXPECT_NEAR(s.gripper_width_m, 0.0, 1e-12);
  EXPECT_TRUE(s.flags & sf::kGripperClosed);
  c = r.command(JointVector::Zero());
  c.gripper.mode = GripperMode::kOpen;
  ASSERT_EQ(r.arbiter.submit(kAlice, c, r.now), CommandOutcome::kApplied);
  r.run_ms(90);
  s = r.arbiter.snapshot(r.now);
  EXPECT_NEAR(s.gripper_width_m, 0.009, 1e-9);
  EXPECT_FALSE(s.flags & sf::kGripperClosed);
}

TEST(RobotArbiter, PublishesStatesAtTheConfiguredRate) {
  SimulatedPanda sim;
  ArbiterConfig cfg;
  cfg.state_rate_hz = 100.0;
  RobotArbiter arbiter(sim, cfg);
  std::int64_t now = 5'000 * kMs;
  std::vector<RobotState> states;
  for (int k = 0; k < 1000; ++k) {  // one second at 1 kHz
    if (auto s = arbiter.poll_state(now)) states.push_back(*s);
    now += kMs;
  }
  ASSERT_EQ(states.size(), 100u);
  for (std::size_t i = 1; i < states.size(); ++i) {
    EXPECT_EQ(states[i].sequence, states[i - 1].sequence + 1);
    EXPECT_EQ(states[i].server_timestamp_ns - states[i - 1].server_timestamp_ns, 10 * kMs);
  }
  for (int i = 0; i < 7; ++i) {
    EXPECT_DOUBLE_EQ(states[0].q_rad[static_cast<std::size_t>(i)], fovea::robot::panda_ready_pose()[i]);
  }
  cfg.state_rate_hz = 0;
  EXPECT_THROW(validate(cfg, "server.yaml"), InputError);
}

// The daemon's wiring: the simulator's real-time thread ticks the arbiter on the steady clock.
TEST(RobotArbiter, RealTimeLoopWatchdogStopsTheRobot) {
  SimulatedPanda sim;
  RobotArbiter arbiter(sim);
  auto steady_ns = [] {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
  };
  sim.start_realtime([&](std::int64_t now) { arbiter.tick(now); });
  ASSERT_EQ(arbiter.request_control(kAlice, steady_ns()), ControlReply::kGranted);
  RobotCommand c;
  c.sequence = 1;
  c.operator_timestamp_ns = steady_ns();
  c.joint_velocity_rad_s = {0.2, 0, 0, 0, 0, 0, 0};
  ASSERT_EQ(arbiter.submit(kAlice, c, steady_ns()), CommandOutcome::kApplied);
  // No further command: the watchdog trips (after 100 ms) and the arm comes to rest. Wait for it
  // with a generous deadline; nothing here asserts on how long it took.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while ((arbiter.snapshot(steady_ns()).watchdog_trip_count == 0 || !sim.read().dq_rad_s.isZero()) &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  sim.stop_realtime();
  EXPECT_EQ(arbiter.snapshot(steady_ns()).watchdog_trip_count, 1u);
  EXPECT_TRUE(sim.read().dq_rad_s.isZero());
  EXPECT_GT(sim.read().q_rad[0], 0.0);  // it did move before stopping
}

TEST(RobotArbiter, ConcurrentCallersKeepCountsConsistent) {
  SimulatedPanda sim;
  RobotArbiter arbiter(sim);
  const std::int64_t now = 1'000 * kMs;
  ASSERT_EQ(arbiter.request_control(kAlice, now), ControlReply::kGranted);
  std::atomic<int> applied{0}, out_of_order{0}, refused{0};
  auto sender = [&](OperatorId id, int first) {
    for (int k = 0; k < 2000; ++k) {
      RobotCommand c;
      c.sequence = static_cast<std::uint64_t>(first + k);
      c.operator_timestamp_ns = now;
      switch (arbiter.submit(id, c, now)) {
        case CommandOutcome::kApplied:
          ++applied;
          break;
        case CommandOutcome::kDroppedOutOfOrder:
          ++out_of_order;
          break;
        case CommandOutcome::kRefusedNotPilot:
          ++refused;
          break;
        default:
          ADD_FAILURE();
          break;
      }
    }
  };
  std::thread a(sender, kAlice, 1), b(sender, kAlice, 1), c(sender, kBob, 1);
  std::thread d([&] {
    for (int k = 0; k < 2000; ++k) {
      arbiter.tick(now);
      (void)arbiter.poll_state(now + k * kMs);
      sim.step(0.001);
    }
  });
  a.join();
  b.join();
  c.join();
  d.join();
  const RobotState s = arbiter.snapshot(now);
  EXPECT_EQ(applied + out_of_order, 4000);
  EXPECT_EQ(s.dropped_out_of_order_count, static_cast<std::uint64_t>(out_of_order.load()));
  EXPECT_EQ(refused.load(), 2000);
  EXPECT_EQ(s.refused_count, 2000u);
  EXPECT_EQ(s.last_command_sequence, 2000u);
}

}  // namespace
}  // namespace fovea::server::robot
