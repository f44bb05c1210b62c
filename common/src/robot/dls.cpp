#include "fovea/common/robot/dls.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <sstream>

#include "fovea/common/error.hpp"

namespace fovea::robot {

void validate(const DlsConfig& c, const std::string& where) {
  auto bad = [&](const char* key, double v, const char* range) {
    std::ostringstream os;
    os << key << " = " << v << " is out of range (" << range << ")";
    throw_input_error(where, os.str());
  };
  if (!(c.damping_lambda > 0.0) || !std::isfinite(c.damping_lambda)) bad("damping_lambda", c.damping_lambda, "> 0");
  if (!(c.gain_kp_per_s > 0.0) || !std::isfinite(c.gain_kp_per_s)) bad("gain_kp_per_s", c.gain_kp_per_s, "> 0");
  if (!(c.velocity_limit_fraction > 0.0 && c.velocity_limit_fraction <= 1.0)) {
    bad("velocity_limit_fraction", c.velocity_limit_fraction, "(0, 1]");
  }
}

Vector6 pose_error(const Eigen::Isometry3d& T_cur, const Eigen::Isometry3d& T_tgt) {
  Vector6 e;
  e.head<3>() = T_tgt.translation() - T_cur.translation();
  // Orientation error as the axis-angle vector of the rotation taking the current tool orientation
  // to the target one, expressed in the base frame (the frame of the Jacobian's angular rows).
  const Eigen::AngleAxisd aa(T_tgt.linear() * T_cur.linear().transpose());
  e.tail<3>() = aa.angle() * aa.axis();
  return e;
}

double clamp_velocity_uniform(JointVector& dq, const JointVector& limit) {
  if (!dq.allFinite()) {
    dq.setZero();
    return 0.0;
  }
  double scale = 1.0;
  for (int i = 0; i < kPandaJoints; ++i) {
    const double a = std::abs(dq[i]);
    if (a > limit[i]) scale = std::min(scale, limit[i] / a);
  }
  if (scale < 1.0) dq *= scale;
  return scale;
}

DlsStep dls_step(const JointVector& q, const Eigen::Isometry3d& T_target, const JointLimits& limits,
                 const DlsConfig& config, const Eigen::Isometry3d& T_flange_tool) {
  DlsStep out;
  Eigen::Isometry3d T_cur;
  Jacobian J;
  panda_fk_and_jacobian(q, T_flange_tool, T_cur, J);
  out.error = pose_error(T_cur, T_target);
  // Eq. 4: Δq = (JᵀJ + λI)⁻¹ Jᵀ e. JᵀJ + λI is symmetric positive definite for λ > 0 (7×7 LLT).
  Eigen::Matrix<double, kPandaJoints, kPandaJoints> A = J.transpose() * J;
  A.diagonal().array() += config.damping_lambda;
  out.delta_q_rad = A.llt().solve(J.transpose() * out.error);
  out.dq_rad_s = config.gain_kp_per_s * out.delta_q_rad;  // q̇ = Kp·Δq
  out.scale = clamp_velocity_uniform(out.dq_rad_s, config.velocity_limit_fraction * limits.dq_max_rad_s);
  return out;
}

}  // namespace fovea::robot
