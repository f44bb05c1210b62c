#include "fovea/common/robot/panda.hpp"

#include <gtest/gtest.h>

#include <Eigen/SVD>
#include <cmath>
#include <random>

namespace fovea::robot {
namespace {

constexpr double kPi = EIGEN_PI;

JointVector random_configuration(std::mt19937& rng) {
  const JointLimits lim = panda_limits();
  JointVector q;
  for (int i = 0; i < kPandaJoints; ++i) {
    std::uniform_real_distribution<double> u(lim.q_min_rad[i], lim.q_max_rad[i]);
    q[i] = u(rng);
  }
  return q;
}

// Rotation about +y by phi applied to a point of the x–z plane (x, z).
Eigen::Vector2d rot_y(double phi, double x, double z) {
  return {x * std::cos(phi) + z * std::sin(phi), -x * std::sin(phi) + z * std::cos(phi)};
}

TEST(PandaKinematics, ZeroPoseMatchesTheDhTableByHand) {
  // At q = 0 the arm stands straight up: z = 0.333 + 0.316 + 0.384 = 1.033 at the wrist, the link-7
  // offset a7 = 0.088 along x, then the flange and the hand point down (the alphas add up to π, so
  // R_base_flange = RotX(π)).
  const JointVector q = JointVector::Zero();
  const Eigen::Isometry3d flange = panda_forward_kinematics(q, Eigen::Isometry3d::Identity());
  EXPECT_TRUE(flange.translation().isApprox(Eigen::Vector3d(0.088, 0.0, 1.033 - 0.107), 1e-12));
  EXPECT_TRUE(flange.linear().isApprox(Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix(), 1e-12));
  const Eigen::Isometry3d tcp = panda_forward_kinematics(q);
  EXPECT_NEAR(tcp.translation().x(), 0.088, 1e-12);
  EXPECT_NEAR(tcp.translation().y(), 0.0, 1e-12);
  EXPECT_NEAR(tcp.translation().z(), 1.033 - 0.107 - 0.1034, 1e-12);
  // The hand is mounted rotated −45° about the flange z axis.
  const Eigen::Matrix3d expected = Eigen::Vector3d(1, -1, -1).asDiagonal() *
                                   Eigen::AngleAxisd(-kPi / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  EXPECT_TRUE(tcp.linear().isApprox(expected, 1e-12));
}

TEST(PandaKinematics, ReadyPoseMatchesPublishedAndPlanarDerivation) {
  const JointVector q = panda_ready_pose();
  const Eigen::Isometry3d tcp = panda_forward_kinematics(q);
  // Published: libfranka/franka_ros report O_T_EE ≈ (0.307, 0, 0.487) with the hand pointing down and
  // its x axis along the base x axis at the ready pose (flange, panda_link8: z ≈ 0.590).
  EXPECT_NEAR(tcp.translation().x(), 0.307, 5e-4);
  EXPECT_NEAR(tcp.translation().y(), 0.0, 1e-9);
  EXPECT_NEAR(tcp.translation().z(), 0.487, 5e-4);
  EXPECT_TRUE(tcp.linear().isApprox(Eigen::Vector3d(1, -1, -1).asDiagonal().toDenseMatrix(), 1e-9));
  EXPECT_NEAR(panda_forward_kinematics(q, Eigen::Isometry3d::Identity()).translation().z(), 0.590, 5e-4);

  // Hand derivation: with q1 = q3 = q5 = 0 the arm is planar in x–z. Joint 2 turns about +y, joints 4
  // and 6 about −y (from the alphas). Shoulder at z = 0.333; the links at q = 0 are
  // (0.0825, 0.316) shoulder→elbow, (−0.0825, 0.384) elbow→wrist, (0.088, −0.107 − 0.1034) wrist→TCP.
  const double phi2 = q[1], phi4 = phi2 - q[3], phi6 = phi4 - q[5];
  const Eigen::Vector2d p = Eigen::Vector2d(0.0, 0.333) + rot_y(phi2, 0.0825, 0.316) + rot_y(phi4, -0.0825, 0.384) +
                            rot_y(phi6, 0.088, -0.107 - 0.1034);
  EXPECT_NEAR(tcp.translation().x(), p.x(), 1e-12);
  EXPECT_NEAR(tcp.translation().z(), p.y(), 1e-12);
}

TEST(PandaKinematics, JointOneTurnsTheWholeArmAboutBaseZ) {
  std::mt19937 rng(7);
  for (int k = 0; k < 20; ++k) {
    JointVector q = random_configuration(rng);
    const Eigen::Isometry3d T0 = panda_forward_kinematics(q);
    const double dq1 = 0.4;
    q[0] += dq1;
    const Eigen::Isometry3d T1 = panda_forward_kinematics(q);
    const Eigen::Isometry3d Rz(Eigen::AngleAxisd(dq1, Eigen::Vector3d::UnitZ()));
    EXPECT_TRUE((Rz * T0).matrix().isApprox(T1.matrix(), 1e-12));
  }
}

TEST(PandaKinematics, FramesAreConsistentWithForwardKinematics) {
  std::mt19937 rng(11);
  const JointVector q = random_configuration(rng);
  const auto frames = panda_frames(q);
  EXPECT_TRUE(frames.back().matrix().isApprox(panda_forward_kinematics(q).matrix(), 1e-14));
  EXPECT_TRUE(frames[0].translation().isApprox(Eigen::Vector3d(0, 0, 0.333), 1e-14));  // joint 1 frame
  for (const auto& F : frames) EXPECT_NEAR(F.linear().determinant(), 1.0, 1e-12);
}

TEST(PandaKinematics, JacobianMatchesFiniteDifferences) {
  std::mt19937 rng(42);
  const double h = 1e-6;
  for (int k = 0; k < 50; ++k) {
    const JointVector q = random_configuration(rng);
    const Jacobian J = panda_jacobian(q);
    Jacobian Jfd;
    for (int i = 0; i < kPandaJoints; ++i) {
      JointVector qp = q, qm = q;
      qp[i] += h;
      qm[i] -= h;
      const Eigen::Isometry3d Tp = panda_forward_kinematics(qp), Tm = panda_forward_kinematics(qm);
      Jfd.block<3, 1>(0, i) = (Tp.translation() - Tm.translation()) / (2 * h);
      const Eigen::AngleAxisd dR(Tp.linear() * Tm.linear().transpose());  // base-frame rotation increment
      Jfd.block<3, 1>(3, i) = dR.angle() * dR.axis() / (2 * h);
    }
    EXPECT_LT((J - Jfd).cwiseAbs().maxCoeff(), 1e-7) << "q = " << q.transpose() << "\nJ =\n"
                                                     << J << "\nfinite differences =\n"
                                                     << Jfd;
  }
}

TEST(PandaKinematics, ZeroPoseIsSingularReadyPoseIsNot) {
  // At q = 0 the axes of joints 1, 3 (and 5) are collinear: the Jacobian loses rank.
  const Eigen::JacobiSVD<Jacobian> zero(panda_jacobian(JointVector::Zero()));
  EXPECT_LT(zero.singularValues()[5], 1e-12);
  const Eigen::JacobiSVD<Jacobian> ready(panda_jacobian(panda_ready_pose()));
  EXPECT_GT(ready.singularValues()[5], 0.05);
}

TEST(PandaLimits, DatasheetValuesAndChecks) {
  const JointLimits l = panda_limits();
  EXPECT_TRUE((l.q_min_rad.array() < l.q_max_rad.array()).all());
  EXPECT_DOUBLE_EQ(l.q_max_rad[3], -0.0698);  // the elbow never fully stretches
  EXPECT_DOUBLE_EQ(l.dq_max_rad_s[0], 2.1750);
  EXPECT_DOUBLE_EQ(l.dq_max_rad_s[6], 2.6100);
  EXPECT_DOUBLE_EQ(l.ddq_max_rad_s2[1], 7.5);
  EXPECT_DOUBLE_EQ(l.dddq_max_rad_s3[5], 10000.0);
  EXPECT_TRUE(within_position_limits(panda_ready_pose(), l));
  EXPECT_FALSE(within_position_limits(JointVector::Zero(), l));  // q4 = 0 is beyond −0.0698
}

}  // namespace
}  // namespace fovea::robot
