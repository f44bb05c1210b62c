// Frame helpers: intrinsics (with distortion), back-projection into the world, rigid poses.
#include "fovea/server/capture/frame.hpp"

#include <gtest/gtest.h>

namespace fovea::server::capture {
namespace {

Frame tiny_frame() {
  Frame f;
  f.intrinsics.width = 4;
  f.intrinsics.height = 3;
  f.intrinsics.fx = f.intrinsics.fy = 2.0;
  f.intrinsics.cx = 1.5;
  f.intrinsics.cy = 1.0;
  f.resize_buffers();
  for (std::size_t i = 0; i < f.pixels(); ++i) {
    f.depth_m[i] = 1.0f + 0.5f * static_cast<float>(i);
    f.rgb[3 * i] = static_cast<std::uint8_t>(i);
    f.rgb[3 * i + 1] = 100;
    f.rgb[3 * i + 2] = 200;
  }
  return f;
}

TEST(Intrinsics, RayAndProjectAreInverseWithDistortion) {
  Intrinsics k;
  k.k1 = -0.25, k.k2 = 0.08, k.p1 = 0.0015, k.p2 = -0.001;
  for (double u : {0.0, 100.5, 319.5, 639.0})
    for (double v : {0.0, 239.5, 479.0}) {
      const Eigen::Vector3d r = k.ray(u, v);
      EXPECT_DOUBLE_EQ(r.z(), 1.0);
      const Eigen::Vector2d p = k.project(3.7 * r);
      EXPECT_NEAR(p.x(), u, 1e-6);
      EXPECT_NEAR(p.y(), v, 1e-6);
    }
  Intrinsics plain;
  EXPECT_TRUE(plain.ray(319.5, 239.5).isApprox(Eigen::Vector3d(0, 0, 1)));
  EXPECT_TRUE(plain.ray(319.5 + 525, 239.5).isApprox(Eigen::Vector3d(1, 0, 1)));  // x right
  EXPECT_TRUE(plain.ray(319.5, 239.5 + 525).isApprox(Eigen::Vector3d(0, 1, 1)));  // y down
}

TEST(DepthToCloud, BackProjectsIntoTheWorldFrame) {
  const Frame f = tiny_frame();
  const Cloud c0 = depth_to_cloud(f, Eigen::Isometry3d::Identity());
  ASSERT_EQ(c0.size(), 12u);
  // Pixel (u=3, v=2), index 11: z = 6.5, x = (3 − 1.5)/2·z, y = (2 − 1)/2·z.
  EXPECT_FLOAT_EQ(c0[11].z, 6.5f);
  EXPECT_FLOAT_EQ(c0[11].x, 0.75f * 6.5f);
  EXPECT_FLOAT_EQ(c0[11].y, 0.5f * 6.5f);
  EXPECT_EQ(c0[11].r, 11);
  EXPECT_EQ(c0[11].b, 200);

  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(1, 2, 3);
  const Cloud c1 = depth_to_cloud(f, T);
  for (std::size_t i = 0; i < c0.size(); ++i) {
    const Eigen::Vector3d want = T * Eigen::Vector3d(c0[i].x, c0[i].y, c0[i].z);
    EXPECT_NEAR(c1[i].x, want.x(), 1e-5);
    EXPECT_NEAR(c1[i].y, want.y(), 1e-5);
    EXPECT_NEAR(c1[i].z, want.z(), 1e-5);
  }
}

TEST(DepthToCloud, StrideAndInvalidDepthAndBadInput) {
  Frame f = tiny_frame();
  f.depth_m[0] = 0.f;
  f.depth_m[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(depth_to_cloud(f, Eigen::Isometry3d::Identity()).size(), 10u);
  EXPECT_EQ(depth_to_cloud(f, Eigen::Isometry3d::Identity(), 2).size(),
            2u);  // of (0,0) (2,0) (0,2) (2,2): 0 and NaN dropped
  EXPECT_THROW(depth_to_cloud(f, Eigen::Isometry3d::Identity(), 0), std::invalid_argument);
  f.depth_m.pop_back();
  EXPECT_THROW(depth_to_cloud(f, Eigen::Isometry3d::Identity()), std::invalid_argument);
}

TEST(RigidFromMatrix, AcceptsRigidRejectsTheRestNamingFileAndFrame) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  m.topRightCorner<3, 1>() = Eigen::Vector3d(0.1, -2, 5);
  const Eigen::Isometry3d T = rigid_from_matrix(m, "pose.txt", 7);
  EXPECT_TRUE(T.matrix().isApprox(m, 1e-12));
  // Slightly off (as text files with 8 digits are) is re-orthonormalized.
  Eigen::Matrix4d noisy = m;
  noisy(0, 1) += 2e-4;
  const Eigen::Matrix3d R = rigid_from_matrix(noisy, "pose.txt", 7).linear();
  EXPECT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);

  Eigen::Matrix4d scaled = m;
  scaled.topLeftCorner<3, 3>() *= 1.05;
  try {
    rigid_from_matrix(scaled, "dir/frame-000007.pose.txt", 7);
    FAIL();
  } catch (const FrameError& e) {
    EXPECT_NE(std::string(e.what()).find("dir/frame-000007.pose.txt: frame 7: pose is not a rigid transform"),
              std::string::npos)
        << e.what();
  }
  Eigen::Matrix4d mirror = m;
  mirror.col(0) *= -1;
  EXPECT_THROW(rigid_from_matrix(mirror, "p", 0), FrameError);
  Eigen::Matrix4d nan = m;
  nan(1, 3) = std::nan("");
  EXPECT_THROW(rigid_from_matrix(nan, "p", 0), FrameError);
}

}  // namespace
}  // namespace fovea::server::capture
