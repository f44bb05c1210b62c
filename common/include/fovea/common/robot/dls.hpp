#pragma once
// Damped-least-squares velocity control of the Panda (Eq. 4 of the paper):
//     Δq = (JᵀJ + λI)⁻¹ Jᵀ e,      q̇ = Kp · Δq,
// with e ∈ SE(3) the pose error of the tool (position error over orientation error as an
// axis-angle vector), λ = 0.001 and Kp = 0.6 as the paper determined them, and q̇ then scaled
// uniformly (direction kept) so that no joint exceeds its velocity limit.
//
// Frames and units: base frame of panda.hpp, metres, radians, seconds. Kp is in 1/s (Δq in rad
// becomes q̇ in rad/s). λ multiplies the identity added to JᵀJ, whose entries mix m² and
// dimensionless terms; the paper's value is used as is.
//
// Thread-safety: pure functions.
#include <string>

#include "fovea/common/robot/panda.hpp"

namespace fovea::robot {

struct DlsConfig {
  double damping_lambda = 0.001;         ///< λ of Eq. 4, > 0
  double gain_kp_per_s = 0.6;            ///< Kp, > 0
  double velocity_limit_fraction = 1.0;  ///< q̇ is clamped to this fraction of q̇_max, in (0, 1]
};

/// Throws InputError "<where>: ..." naming the offending field when a value is out of range.
void validate(const DlsConfig& config, const std::string& where);

/// e = [p_target − p_current ; θ·k] in the base frame, where θ·k is the axis-angle vector of
/// R_target·R_currentᵀ (θ in [0, π]). Rows 0–2 in m, rows 3–5 in rad — the same order as Jacobian.
Vector6 pose_error(const Eigen::Isometry3d& T_base_current, const Eigen::Isometry3d& T_base_target);

/// Scales dq uniformly by s = min(1, min_i limit_i/|dq_i|) so that |dq_i| ≤ limit_i, keeping its
/// direction; returns s (1 when nothing had to change). A non-finite dq is set to zero and 0 returned.
double clamp_velocity_uniform(JointVector& dq_rad_s, const JointVector& limit_rad_s);

struct DlsStep {
  Vector6 error = Vector6::Zero();                ///< e (see pose_error)
  JointVector delta_q_rad = JointVector::Zero();  ///< Δq of Eq. 4
  JointVector dq_rad_s = JointVector::Zero();     ///< Kp·Δq after uniform clamping
  double scale = 1.0;                             ///< uniform factor of the clamp, 1 = not clamped
  [[nodiscard]] bool clamped() const { return scale < 1.0; }
};

/// One DLS step from joint configuration q towards the tool pose T_base_target.
DlsStep dls_step(const JointVector& q_rad, const Eigen::Isometry3d& T_base_target, const JointLimits& limits,
                 const DlsConfig& config = {}, const Eigen::Isometry3d& T_flange_tool = franka_hand_tcp());

}  // namespace fovea::robot
