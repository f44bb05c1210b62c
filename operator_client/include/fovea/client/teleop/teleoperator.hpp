#pragma once
// Teleoperator: turns motion-controller input into joint-velocity commands for the remote Panda
// (§3.1.3, Eq. 4). Pure logic: no sockets, no clock of its own (every call takes the local time).
//
// Clutch (button 1, exactly as the paper's first button): when it is pressed, the controller pose
// C0 and the tool pose E0 (forward kinematics of the latest joint state) are taken as anchors.
// While it is held, the desired tool pose follows the controller's motion since then, both
// expressed in the robot base frame:
//     p_des = p_E0 + s·(p_C − p_C0),      R_des = (R_C·R_C0ᵀ)·R_E0,
// with s = motion_scale. Controller poses go U → O with frames::pose_O_from_U (Eq. 5: left-handed
// cm to right-handed m) and O → base with the configured base placement T_map_base:
//     T_base_C = T_map_base⁻¹ · pose_O_from_U(T_U_C).
// When the button is released the robot holds: commands carry zero velocity (they keep flowing so
// the remote watchdog stays fed). Re-pressing re-anchors, so the operator can re-grip mid-task to
// overcome the controller's range.
//
// Gripper (button 2): each press toggles open/closed; every later command carries the current
// open/close intent (idempotent, so one lost command loses nothing). Before the first press the
// gripper is left alone (GripperMode::kNone); the first press toggles the state the robot reports.
//
// Commands are produced at command_rate_hz, each with the next sequence number and the local time
// as operator timestamp, from the DLS step on the latest joint state. They always flow at that
// rate (the remote watchdog needs them); their velocity is zero while disengaged, while no joint
// state newer than max_state_age_s is at hand, or while the controller input is older than
// max_input_age_s (a stale controller counts as released; pressing again re-anchors).
//
// Thread-safety: every public method may be called concurrently (one internal mutex).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>

#include "fovea/client/teleop/controller.hpp"
#include "fovea/common/robot/dls.hpp"
#include "fovea/common/robot/messages.hpp"

namespace fovea::client::teleop {

using fovea::robot::RobotCommand;
using fovea::robot::RobotState;

/// The robot standing at the map origin O, facing the viewer's forward: base x = −z_O (forward),
/// base y = −x_O (left), base z = y_O (up). Seen from Unreal: forward x_U → base x, right y_U →
/// base −y, up z_U → base z.
Eigen::Isometry3d default_base_in_map();

struct TeleopConfig {
  double command_rate_hz = 100.0;                        ///< command rate
  Eigen::Isometry3d T_map_base = default_base_in_map();  ///< robot base pose in the map frame O (m)
  double motion_scale = 1.0;                             ///< tool translation per controller translation
  fovea::robot::DlsConfig dls;                           ///< λ = 0.001, Kp = 0.6 (Eq. 4)
  fovea::robot::JointLimits limits = fovea::robot::panda_limits();
  Eigen::Isometry3d T_flange_tool = fovea::robot::franka_hand_tcp();
  double max_state_age_s = 0.25;  ///< older joint states: command zero velocity
  double max_input_age_s = 0.25;  ///< older controller samples: treated as released
};

/// Throws InputError "<where>: <field> ..." for out-of-range values.
void validate(const TeleopConfig& config, const std::string& where);

struct TeleopStatus {
  bool engaged = false;
  std::optional<bool> gripper_closed;                  ///< the operator's intent, once toggled
  std::optional<Eigen::Isometry3d> desired_tool_pose;  ///< base frame, while engaged
  std::uint64_t commands = 0;                          ///< commands produced
  std::uint64_t clamped = 0;                           ///< of which clamped to the velocity limits
  double last_position_error_m = 0.0;                  ///< |p_des − p| of the last engaged command
};

class Teleoperator {
 public:
  explicit Teleoperator(TeleopConfig config = {});

  /// A new controller sample (call for every sample; button edges are detected here).
  void on_controller(const ControllerSample& sample);
  /// A joint state from the remote site, with the local time it was received.
  void on_robot_state(const RobotState& state, std::int64_t received_ns);
  /// The next command when one is due at command_rate_hz (the first call is due), else nullopt.
  /// now_ns is the operator clock the remote site compares command timestamps with.
  std::optional<RobotCommand> tick(std::int64_t now_ns);

  /// Every following command carries command_flags::kEmergencyStop, until request_reset().
  void request_emergency_stop();
  /// The next command carries kResetEmergencyStop (and no motion); e-stop requests end.
  void request_reset();

  TeleopStatus status() const;
  const TeleopConfig& config() const { return config_; }

  /// T_base_controller for a controller pose in U (the mapping described above).
  Eigen::Isometry3d controller_in_base(const Eigen::Isometry3d& T_U_controller) const;

 private:
  bool anchor_locked(const ControllerSample& sample);

  TeleopConfig config_;
  Eigen::Isometry3d T_base_map_;
  mutable std::mutex mutex_;
  std::optional<ControllerSample> sample_;
  bool prev_engage_ = false, prev_gripper_ = false;
  bool want_engage_ = false;
  bool engaged_ = false;
  Eigen::Isometry3d T_base_C0_ = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_base_E0_ = Eigen::Isometry3d::Identity();
  std::optional<RobotState> state_;
  std::int64_t state_received_ns_ = 0;
  std::optional<bool> gripper_closed_;
  bool estop_ = false, reset_ = false;
  std::uint64_t sequence_ = 0;
  std::optional<std::int64_t> next_due_ns_;
  TeleopStatus status_;
};

}  // namespace fovea::client::teleop
