#pragma once
// The remote site's robot driver interface: what the RobotArbiter needs from a (real or simulated)
// velocity-controlled arm with a gripper. Units: rad, rad/s, m; joint order Panda joints 1–7.
//
// Thread-safety: implementations must accept calls from any thread (the network side commands,
// the control loop steps); SimulatedPanda does.
#include <cstdint>

#include "fovea/common/robot/panda.hpp"

namespace fovea::server::robot {

using fovea::robot::JointLimits;
using fovea::robot::JointVector;

struct DriverState {
  std::int64_t time_ns = 0;  ///< the driver's own clock (simulated time for SimulatedPanda)
  JointVector q_rad = JointVector::Zero();
  JointVector dq_rad_s = JointVector::Zero();
  JointVector dq_target_rad_s = JointVector::Zero();  ///< the velocity the driver is tracking
  double gripper_width_m = 0.0;
  double gripper_target_m = 0.0;
  bool emergency_stopped = false;
  std::uint64_t position_limit_stops = 0;  ///< times a joint was stopped hard at its position limit
};

class RobotDriver {
 public:
  virtual ~RobotDriver() = default;

  virtual const JointLimits& limits() const = 0;
  virtual double gripper_max_width_m() const = 0;

  /// New target joint velocities. The driver tracks them within its velocity, acceleration and
  /// position limits and keeps them until the next call (the arbiter's watchdog bounds how long).
  virtual void command_velocity(const JointVector& dq_rad_s) = 0;
  /// Target zero velocity: the arm ramps down within its acceleration limits and holds.
  virtual void stop() = 0;
  /// Zero velocity at once (brakes), and ignore velocity targets until release_emergency_stop().
  virtual void emergency_stop() = 0;
  /// Leave the emergency stop; the arm stays at rest until the next command_velocity().
  virtual void release_emergency_stop() = 0;
  /// Gripper opening target in [0, gripper_max_width_m()] (values outside are clamped).
  virtual void command_gripper_width(double width_m) = 0;

  virtual DriverState read() const = 0;
};

}  // namespace fovea::server::robot
