#include "fovea/client/teleop/teleoperator.hpp"

#include <cmath>

#include "fovea/common/error.hpp"
#include "fovea/common/frames.hpp"

namespace fovea::client::teleop {
namespace {

namespace cf = fovea::robot::command_flags;
namespace sf = fovea::robot::state_flags;
using fovea::robot::JointVector;

std::int64_t seconds_to_ns(double s) { return static_cast<std::int64_t>(std::llround(s * 1e9)); }

JointVector to_joint_vector(const std::array<double, fovea::robot::kJointCount>& a) {
  JointVector q;
  for (int i = 0; i < fovea::robot::kPandaJoints; ++i) q[i] = a[static_cast<std::size_t>(i)];
  return q;
}

}  // namespace

Eigen::Isometry3d default_base_in_map() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  // Columns: the base axes expressed in O.
  T.linear() << 0, -1, 0,  //
      0, 0, 1,             //
      -1, 0, 0;
  return T;
}

void validate(const TeleopConfig& c, const std::string& where) {
  auto positive = [&](const char* key, double v) {
    if (!(v > 0.0) || !std::isfinite(v)) throw_input_error(where, std::string(key) + " must be > 0");
  };
  positive("command_rate_hz", c.command_rate_hz);
  positive("motion_scale", c.motion_scale);
  positive("max_state_age_s", c.max_state_age_s);
  positive("max_input_age_s", c.max_input_age_s);
  fovea::robot::validate(c.dls, where);
  const Eigen::Matrix3d R = c.T_map_base.linear();
  if (!c.T_map_base.matrix().allFinite() || !(R * R.transpose()).isIdentity(1e-6) ||
      std::abs(R.determinant() - 1.0) > 1e-6) {
    throw_input_error(where, "T_map_base must be a rigid transform (orthonormal rotation, det +1)");
  }
}

Teleoperator::Teleoperator(TeleopConfig config) : config_(std::move(config)) {
  validate(config_, "Teleoperator");
  T_base_map_ = config_.T_map_base.inverse();
}

Eigen::Isometry3d Teleoperator::controller_in_base(const Eigen::Isometry3d& T_U_controller) const {
  return T_base_map_ * frames::pose_O_from_U(T_U_controller);  // Eq. 5, then the base placement
}

bool Teleoperator::anchor_locked(const ControllerSample& sample) {
  if (!state_ || sample.received_ns - state_received_ns_ > seconds_to_ns(config_.max_state_age_s)) return false;
  T_base_C0_ = controller_in_base(sample.pose_U());
  T_base_E0_ = fovea::robot::panda_forward_kinematics(to_joint_vector(state_->q_rad), config_.T_flange_tool);
  engaged_ = true;
  return true;
}

void Teleoperator::on_controller(const ControllerSample& sample) {
  std::lock_guard lock(mutex_);
  if (sample.engage && !prev_engage_) {  // button 1 pressed: engage
    want_engage_ = true;
    anchor_locked(sample);      // or at the first tick with a fresh joint state
  } else if (!sample.engage) {  // released: hold
    want_engage_ = false;
    engaged_ = false;
  }
  if (sample.gripper && !prev_gripper_) {  // button 2 pressed: toggle
    const bool closed_now = gripper_closed_ ? *gripper_closed_ : (state_ && (state_->flags & sf::kGripperClosed));
    gripper_closed_ = !closed_now;
  }
  prev_engage_ = sample.engage;
  prev_gripper_ = sample.gripper;
  sample_ = sample;
}

void Teleoperator::on_robot_state(const RobotState& state, std::int64_t received_ns) {
  std::lock_guard lock(mutex_);
  state_ = state;
  state_received_ns_ = received_ns;
}

void Teleoperator::request_emergency_stop() {
  std::lock_guard lock(mutex_);
  estop_ = true;
  reset_ = false;
}

void Teleoperator::request_reset() {
  std::lock_guard lock(mutex_);
  estop_ = false;
  reset_ = true;
}

std::optional<RobotCommand> Teleoperator::tick(std::int64_t now_ns) {
  std::lock_guard lock(mutex_);
  const std::int64_t period = seconds_to_ns(1.0 / config_.command_rate_hz);
  if (next_due_ns_ && now_ns < *next_due_ns_) return std::nullopt;
  next_due_ns_ = (next_due_ns_ && now_ns - *next_due_ns_ < period) ? *next_due_ns_ + period : now_ns + period;

  const bool input_fresh = sample_ && now_ns - sample_->received_ns <= seconds_to_ns(config_.max_input_age_s);
  const bool state_fresh = state_ && now_ns - state_received_ns_ <= seconds_to_ns(config_.max_state_age_s);
  if (!input_fresh) {  // a silent controller is a released one; the next press re-anchors
    want_engage_ = engaged_ = false;
    prev_engage_ = false;
  }
  if (want_engage_ && !engaged_ && state_fresh) anchor_locked(*sample_);

  RobotCommand cmd;
  cmd.sequence = ++sequence_;
  cmd.operator_timestamp_ns = now_ns;
  status_.desired_tool_pose.reset();
  if (estop_) {
    cmd.flags |= cf::kEmergencyStop;
  } else if (reset_) {
    cmd.flags |= cf::kResetEmergencyStop;
    reset_ = false;
  } else if (engaged_ && state_fresh) {
    const Eigen::Isometry3d T_base_C = controller_in_base(sample_->pose_U());
    Eigen::Isometry3d T_des = Eigen::Isometry3d::Identity();
    T_des.translation() =
        T_base_E0_.translation() + config_.motion_scale * (T_base_C.translation() - T_base_C0_.translation());
    T_des.linear() = T_base_C.linear() * T_base_C0_.linear().transpose() * T_base_E0_.linear();
    const fovea::robot::DlsStep step = fovea::robot::dls_step(to_joint_vector(state_->q_rad), T_des, config_.limits,
                                                              config_.dls, config_.T_flange_tool);
    for (int i = 0; i < fovea::robot::kPandaJoints; ++i)
      cmd.joint_velocity_rad_s[static_cast<std::size_t>(i)] = step.dq_rad_s[i];
    status_.desired_tool_pose = T_des;
    status_.last_position_error_m = step.error.head<3>().norm();
    if (step.clamped()) ++status_.clamped;
  }
  if (gripper_closed_)
    cmd.gripper.mode = *gripper_closed_ ? fovea::robot::GripperMode::kClose : fovea::robot::GripperMode::kOpen;
  ++status_.commands;
  return cmd;
}

TeleopStatus Teleoperator::status() const {
  std::lock_guard lock(mutex_);
  TeleopStatus s = status_;
  s.engaged = engaged_;
  s.gripper_closed = gripper_closed_;
  return s;
}

}  // namespace fovea::client::teleop
