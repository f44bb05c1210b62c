#include "fovea/common/robot/dls.hpp"

#include <gtest/gtest.h>

#include <Eigen/SVD>
#include <cmath>
#include <random>

#include "fovea/common/error.hpp"

namespace fovea::robot {
namespace {

// Integrates q̇ of the DLS step for `seconds` at `dt`, as a velocity-controlled robot would.
JointVector servo(JointVector q, const Eigen::Isometry3d& target, double seconds, double dt = 0.01) {
  const JointLimits lim = panda_limits();
  for (int k = 0; k < static_cast<int>(seconds / dt); ++k) q += dt * dls_step(q, target, lim).dq_rad_s;
  return q;
}

TEST(PoseError, PositionAndAxisAngleInTheBaseFrame) {
  Eigen::Isometry3d cur = Eigen::Isometry3d::Identity();
  cur.linear() = Eigen::AngleAxisd(0.8, Eigen::Vector3d(1, -1, 2).normalized()).toRotationMatrix();
  cur.translation() << 0.4, 0.1, 0.3;
  EXPECT_LT(pose_error(cur, cur).norm(), 1e-12);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.2, 1, 0.3).normalized();
  Eigen::Isometry3d tgt = cur;
  tgt.linear() = Eigen::AngleAxisd(0.3, axis).toRotationMatrix() * cur.linear();  // rotate 0.3 rad in base frame
  tgt.translation() += Eigen::Vector3d(0.01, -0.02, 0.03);
  const Vector6 e = pose_error(cur, tgt);
  EXPECT_TRUE(e.head<3>().isApprox(Eigen::Vector3d(0.01, -0.02, 0.03), 1e-12));
  EXPECT_TRUE(e.tail<3>().isApprox(0.3 * axis, 1e-12));
}

TEST(ClampVelocity, ScalesUniformlyAndKeepsDirection) {
  const JointLimits lim = panda_limits();
  JointVector dq;
  dq << 4.35, -1.0, 0.5, 0.0, 0.2, -5.22, 0.1;  // joint 1 twice its limit, joint 6 twice its limit
  const JointVector before = dq;
  const double s = clamp_velocity_uniform(dq, lim.dq_max_rad_s);
  EXPECT_NEAR(s, 0.5, 1e-12);
  EXPECT_TRUE(dq.isApprox(0.5 * before, 1e-12));
  EXPECT_TRUE((dq.cwiseAbs().array() <= lim.dq_max_rad_s.array() + 1e-12).all());
  EXPECT_NEAR(dq.cwiseAbs().cwiseQuotient(lim.dq_max_rad_s).maxCoeff(), 1.0, 1e-12);  // the worst joint at its limit

  JointVector slow = 0.1 * lim.dq_max_rad_s;
  EXPECT_EQ(clamp_velocity_uniform(slow, lim.dq_max_rad_s), 1.0);
  EXPECT_TRUE(slow.isApprox(0.1 * lim.dq_max_rad_s));

  JointVector bad = JointVector::Ones();
  bad[2] = std::nan("");
  EXPECT_EQ(clamp_velocity_uniform(bad, lim.dq_max_rad_s), 0.0);
  EXPECT_TRUE(bad.isZero());
}

TEST(DlsStep, IsEquationFourWithPaperConstants) {
  const DlsConfig c;
  EXPECT_DOUBLE_EQ(c.damping_lambda, 0.001);
  EXPECT_DOUBLE_EQ(c.gain_kp_per_s, 0.6);
  const JointVector q = panda_ready_pose();
  Eigen::Isometry3d target = panda_forward_kinematics(q);
  target.translation() += Eigen::Vector3d(0.02, -0.01, 0.015);
  const DlsStep s = dls_step(q, target, panda_limits());
  const Jacobian J = panda_jacobian(q);
  const Eigen::Matrix<double, 7, 7> A = J.transpose() * J + 0.001 * Eigen::Matrix<double, 7, 7>::Identity();
  const JointVector expected = A.inverse() * J.transpose() * s.error;
  EXPECT_TRUE(s.delta_q_rad.isApprox(expected, 1e-10));
  EXPECT_FALSE(s.clamped());
  EXPECT_TRUE(s.dq_rad_s.isApprox(0.6 * expected, 1e-10));
  // A small step moves the tool along the error (first-order): J·Δq ≈ e.
  EXPECT_LT((J * s.delta_q_rad - s.error).norm(), 0.05 * s.error.norm());
}

TEST(DlsStep, ConvergesToReachableTargets) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.35);
  const JointLimits lim = panda_limits();
  int tried = 0;
  while (tried < 10) {
    JointVector q_goal = panda_ready_pose();
    for (int i = 0; i < 7; ++i) q_goal[i] += n(rng);
    if (!within_position_limits(q_goal, lim)) continue;
    ++tried;
    const Eigen::Isometry3d target = panda_forward_kinematics(q_goal);  // reachable by construction
    const Vector6 e0 = pose_error(panda_forward_kinematics(panda_ready_pose()), target);
    const JointVector q = servo(panda_ready_pose(), target, 30.0);
    const Vector6 e = pose_error(panda_forward_kinematics(q), target);
    EXPECT_LT(e.head<3>().norm(), 1e-4) << "initial error " << e0.transpose();
    EXPECT_LT(e.tail<3>().norm(), 1e-3) << "initial error " << e0.transpose();
  }
}

TEST(DlsStep, BoundedNearSingularities) {
  // At q = 0 (axes 1, 3, 5 collinear) the undamped pseudo-inverse blows up for errors along the lost
  // direction; the damped step is bounded by ‖e‖/(2√λ) (σ/(σ² + λ) ≤ 1/(2√λ)).
  const JointLimits lim = panda_limits();
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 1e-7);
  for (int k = 0; k < 20; ++k) {
    JointVector q = JointVector::Zero();
    for (int i = 0; i < 7; ++i) q[i] += n(rng);
    Eigen::Isometry3d target = panda_forward_kinematics(q);
    target.translation() += Eigen::Vector3d(0.05 * std::cos(k), 0.05 * std::sin(k), -0.02);
    target.linear() = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()).toRotationMatrix() * target.linear();
    const DlsStep s = dls_step(q, target, lim);
    ASSERT_TRUE(s.delta_q_rad.allFinite());
    EXPECT_LE(s.delta_q_rad.norm(), s.error.norm() / (2 * std::sqrt(0.001)) + 1e-12);
    EXPECT_TRUE((s.dq_rad_s.cwiseAbs().array() <= lim.dq_max_rad_s.array() * (1 + 1e-12)).all());
  }
}

TEST(DlsStep, FarTargetsAreClampedWithDirectionKept) {
  const JointLimits lim = panda_limits();
  const JointVector q = panda_ready_pose();
  Eigen::Isometry3d target = panda_forward_kinematics(q);
  target.translation() += Eigen::Vector3d(0.0, 0.6, -0.3);
  target.linear() = Eigen::AngleAxisd(2.5, Eigen::Vector3d::UnitX()).toRotationMatrix() * target.linear();
  DlsConfig c;
  c.gain_kp_per_s = 20.0;  // a stiff gain so that the raw velocity exceeds the limits
  const DlsStep s = dls_step(q, target, lim, c);
  ASSERT_TRUE(s.clamped());
  const JointVector raw = c.gain_kp_per_s * s.delta_q_rad;
  EXPECT_TRUE(s.dq_rad_s.isApprox(s.scale * raw, 1e-12));
  EXPECT_NEAR(s.dq_rad_s.cwiseAbs().cwiseQuotient(lim.dq_max_rad_s).maxCoeff(), 1.0, 1e-9);
  c.velocity_limit_fraction = 0.25;
  const DlsStep quarter = dls_step(q, target, lim, c);
  EXPECT_NEAR(quarter.dq_rad_s.cwiseAbs().cwiseQuotient(lim.dq_max_rad_s).maxCoeff(), 0.25, 1e-9);
}

TEST(DlsConfigValidation, NamesTheField) {
  DlsConfig c;
  EXPECT_NO_THROW(validate(c, "client.yaml"));
  c.damping_lambda = 0.0;
  try {
    validate(c, "client.yaml");
    FAIL() << "λ = 0 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("client.yaml: damping_lambda"), std::string::npos) << e.what();
  }
  c = {};
  c.velocity_limit_fraction = 1.5;
  EXPECT_THROW(validate(c, "x"), InputError);
  c = {};
  c.gain_kp_per_s = std::nan("");
  EXPECT_THROW(validate(c, "x"), InputError);
}

}  // namespace
}  // namespace fovea::robot
