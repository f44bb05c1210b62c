#include "fovea/common/frames.hpp"

#include <gtest/gtest.h>

namespace fovea::frames {
namespace {

Eigen::Isometry3d some_pose() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()) *
                Eigen::AngleAxisd(-0.4, Eigen::Vector3d::UnitY()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.3, -1.2, 2.5);
  return T;
}

TEST(Frames, BasisFlipsHandedness) {
  const Eigen::Matrix3d M = basis_U_from_O();
  EXPECT_NEAR(M.determinant(), -1.0, 1e-15);
  EXPECT_TRUE((M * M.transpose()).isIdentity(1e-15));
}

TEST(Frames, AxesMapAsDocumented) {
  // OpenGL forward (−z), right (+x), up (+y) become Unreal +x, +y, +z; metres become centimetres.
  EXPECT_TRUE(point_U_from_O({0, 0, -1}).isApprox(Eigen::Vector3d(100, 0, 0)));
  EXPECT_TRUE(point_U_from_O({1, 0, 0}).isApprox(Eigen::Vector3d(0, 100, 0)));
  EXPECT_TRUE(point_U_from_O({0, 1, 0}).isApprox(Eigen::Vector3d(0, 0, 100)));
  EXPECT_TRUE(dir_O_from_U({1, 0, 0}).isApprox(Eigen::Vector3d(0, 0, -1)));
}

TEST(Frames, PointsAndDirectionsRoundTrip) {
  const Eigen::Vector3d p(0.3, -2.0, 5.5);
  EXPECT_TRUE(point_O_from_U(point_U_from_O(p)).isApprox(p, 1e-15));
  EXPECT_TRUE(dir_O_from_U(dir_U_from_O(p)).isApprox(p, 1e-15));
}

TEST(Frames, PosesRoundTripAndStayRigid) {
  const Eigen::Isometry3d T = some_pose();
  const Eigen::Isometry3d U = pose_U_from_O(T);
  EXPECT_NEAR(U.linear().determinant(), 1.0, 1e-12);  // B·P·B⁻¹ is a proper rotation again
  EXPECT_TRUE(pose_O_from_U(U).matrix().isApprox(T.matrix(), 1e-12));
  // Eq. 3 is consistent with the point maps: transforming then converting equals converting then transforming.
  const Eigen::Vector3d x(0.1, 0.2, -0.3);
  EXPECT_TRUE((U * point_U_from_O(x)).isApprox(point_U_from_O(T * x), 1e-12));
}

TEST(Frames, GazeFromHeadAndIntoCamera) {
  Eigen::Isometry3d head = Eigen::Isometry3d::Identity();
  head.linear() = Eigen::AngleAxisd(EIGEN_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();  // yaw 90° in U
  head.translation() = Eigen::Vector3d(10, 20, 170);
  // Eq. 2: the eye looking forward in E looks along U's +y after a 90° yaw; translation does not apply.
  EXPECT_TRUE(gaze_U_from_head(head, {1, 0, 0}).isApprox(Eigen::Vector3d(0, 1, 0), 1e-12));
  // Eq. 6: a camera at (0, 0, 2) in O, rotated 180° about y, sees the world origin 2 m in front (−z).
  Eigen::Isometry3d cam = Eigen::Isometry3d::Identity();
  cam.linear() = Eigen::AngleAxisd(EIGEN_PI, Eigen::Vector3d::UnitY()).toRotationMatrix();
  cam.translation() = Eigen::Vector3d(0, 0, -2);
  EXPECT_TRUE(point_C_from_O(cam, Eigen::Vector3d::Zero()).isApprox(Eigen::Vector3d(0, 0, -2), 1e-12));
  EXPECT_TRUE(dir_C_from_O(cam, {0, 0, 1}).isApprox(Eigen::Vector3d(0, 0, -1), 1e-12));
  const Eigen::Vector3d p(0.5, 1.0, 1.5);
  EXPECT_TRUE((cam * point_C_from_O(cam, p)).isApprox(p, 1e-12));
}

}  // namespace
}  // namespace fovea::frames
