#pragma once
// A simulated Panda with a Franka Hand: integrates commanded joint velocities (1 kHz in real time,
// or any dt through step()) within Franka's position, velocity and acceleration limits, and moves
// the gripper at a finite speed. No dynamics, no collisions: a kinematic stand-in for the real arm
// with the same safety envelope.
//
// Per step of length dt and per joint: the velocity target is clamped to ±q̇_max, then to the largest
// velocity from which the joint can still stop before its position limit at q̈_max (so the arm
// brakes into a limit rather than hitting it), then the velocity moves towards it by at most
// q̈_max·dt; positions integrate with the trapezoid rule. Jerk is not limited.
//
// Thread-safety: every public method may be called from any thread (one internal mutex). The
// optional real-time thread calls the hook outside the lock, so the hook may call back into this
// object or into an arbiter that commands it.
#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "fovea/server/robot/driver.hpp"

namespace fovea::server::robot {

struct SimulatedPandaConfig {
  double rate_hz = 1000.0;  ///< real-time thread rate (step() accepts any dt)
  JointVector initial_q_rad = fovea::robot::panda_ready_pose();
  JointLimits limits = fovea::robot::panda_limits();
  double gripper_max_width_m = 0.08;      ///< Franka Hand: 80 mm stroke (40 mm per finger)
  double gripper_speed_m_per_s = 0.1;     ///< width rate; libfranka's Gripper::move accepts up to 0.1 m/s
  double initial_gripper_width_m = 0.08;  ///< starts open
};

/// Throws InputError "<where>: <field> ..." for a non-positive rate or speed, an initial
/// configuration outside the limits, or an initial width outside [0, max].
void validate(const SimulatedPandaConfig& config, const std::string& where);

class SimulatedPanda final : public RobotDriver {
 public:
  explicit SimulatedPanda(SimulatedPandaConfig config = {});
  ~SimulatedPanda() override;
  SimulatedPanda(const SimulatedPanda&) = delete;
  SimulatedPanda& operator=(const SimulatedPanda&) = delete;

  const JointLimits& limits() const override { return config_.limits; }
  double gripper_max_width_m() const override { return config_.gripper_max_width_m; }
  void command_velocity(const JointVector& dq_rad_s) override;
  void stop() override;
  void emergency_stop() override;
  void release_emergency_stop() override;
  void command_gripper_width(double width_m) override;
  DriverState read() const override;

  /// Advances the simulation by dt_s seconds (deterministic; what tests call at 1 kHz).
  void step(double dt_s);

  /// Hook run by the real-time thread before every step, with the steady clock in ns.
  using TickHook = std::function<void(std::int64_t steady_now_ns)>;
  /// Starts a thread that steps at rate_hz against the steady clock (a late thread skips ahead
  /// instead of running a burst of steps; skips are counted). No-op when already running.
  void start_realtime(TickHook hook = {});
  /// Stops and joins the thread (also done by the destructor).
  void stop_realtime();
  [[nodiscard]] std::uint64_t realtime_overruns() const { return overruns_.load(); }

 private:
  SimulatedPandaConfig config_;
  mutable std::mutex mutex_;
  DriverState state_;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<std::uint64_t> overruns_{0};
};

}  // namespace fovea::server::robot
