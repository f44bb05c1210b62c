// GazeRaycaster against hand-computed geometry. All positions are map frame, metres.
#include "fovea/server/gaze/raycaster.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace fovea::server {
namespace {

constexpr double kTol = 1e-4;  // metres

Disc disc(float x, float y, float z, float nx, float ny, float nz, float r) {
  return {{x, y, z}, {nx, ny, nz}, r};
}

/// Disc of radius 0.1 m at (x, y, z) facing −z (towards an eye on the z axis below it).
Disc facing_down(float x, float y, float z) { return disc(x, y, z, 0, 0, -1, 0.1f); }

void expect_point_near(const Eigen::Vector3d& got, const Eigen::Vector3d& want) {
  EXPECT_NEAR(got.x(), want.x(), kTol);
  EXPECT_NEAR(got.y(), want.y(), kTol);
  EXPECT_NEAR(got.z(), want.z(), kTol);
}

TEST(GazeRaycaster, SingleFacingDiscIsHitAtExactDistance) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};
  rc.build(discs);
  ASSERT_EQ(rc.size(), 1u);

  // Non-unit direction: the distance must still be in metres.
  const auto hit = rc.cast({0, 0, 0}, {0, 0, 2.5});
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->distance_m, 3.0, kTol);
  expect_point_near(hit->point, {0, 0, 3});
  EXPECT_EQ(hit->surfel_id, 0u);
}

TEST(GazeRaycaster, ObliqueRayHitsDiscPlaneAtExactPoint) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};
  rc.build(discs);

  const auto hit = rc.cast({0, 0, 0}, {0.02, -0.01, 1});
  ASSERT_TRUE(hit);
  expect_point_near(hit->point, {0.06, -0.03, 3});
  EXPECT_NEAR(hit->distance_m, 3.0 * std::sqrt(1 + 0.02 * 0.02 + 0.01 * 0.01), kTol);
}

TEST(GazeRaycaster, RayOutsideRadiusMissesAndInsideHits) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};  // radius 0.1
  rc.build(discs);

  EXPECT_FALSE(rc.cast({0.11, 0, 0}, {0, 0, 1}));
  EXPECT_FALSE(rc.cast({0, -0.11, 0}, {0, 0, 1}));
  EXPECT_TRUE(rc.cast({0.09, 0, 0}, {0, 0, 1}));
  // Pointing away from the disc.
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, -1}));
}

TEST(GazeRaycaster, DiscBehindEyeIsNotHit) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};
  rc.build(discs);
  EXPECT_FALSE(rc.cast({0, 0, 5}, {0, 0, 1}));
}

TEST(GazeRaycaster, NearestOfTwoDiscsIsReported) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 5), facing_down(0, 0, 2)};
  rc.build(discs);

  const auto up = rc.cast({0, 0, 0}, {0, 0, 1});
  ASSERT_TRUE(up);
  EXPECT_EQ(up->surfel_id, 1u);
  EXPECT_NEAR(up->distance_m, 2.0, kTol);

  // From above, looking down, the order flips (also exercises hitting a disc from its back).
  const auto down = rc.cast({0, 0, 10}, {0, 0, -1});
  ASSERT_TRUE(down);
  EXPECT_EQ(down->surfel_id, 0u);
  EXPECT_NEAR(down->distance_m, 5.0, kTol);
}

// Documents Embree's behaviour: oriented discs are two-sided.
TEST(GazeRaycaster, DiscIsHitFromBehind) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};
  rc.build(discs);
  const auto hit = rc.cast({0, 0, 4}, {0, 0, -1});
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->distance_m, 1.0, kTol);
}

TEST(GazeRaycaster, BuildFacingGridHitsPointClosestToRay) {
  // 11 × 11 grid at z = 2, spacing 5 cm, discs of radius 3 cm: only the nearest disc covers a ray.
  std::vector<Point> cloud;
  for (int iy = -5; iy <= 5; ++iy) {
    for (int ix = -5; ix <= 5; ++ix) {
      cloud.push_back({.x = 0.05f * ix, .y = 0.05f * iy, .z = 2.f});
    }
  }
  const Eigen::Vector3d eye(0, 0, 0);
  GazeRaycaster rc;
  rc.build_facing(cloud, eye, 0.03f);
  ASSERT_EQ(rc.size(), cloud.size());

  const Eigen::Vector3d dir(0.104, -0.057, 2.0);  // crosses z = 2 near grid point (0.10, −0.05)
  const auto hit = rc.cast(eye, dir);
  ASSERT_TRUE(hit);
  const Point& p = cloud[hit->surfel_id];
  EXPECT_FLOAT_EQ(p.x, 0.10f);
  EXPECT_FLOAT_EQ(p.y, -0.05f);
  EXPECT_NEAR(hit->distance_m, 2.0, 0.01);

  // Exact: the disc's plane is perpendicular to c (it faces the eye at the origin), so the
  // hit is at t = |c|² / (u · c).
  const Eigen::Vector3d c(p.x, p.y, p.z);
  const Eigen::Vector3d u = dir.normalized();
  EXPECT_NEAR(hit->distance_m, c.squaredNorm() / u.dot(c), kTol);
  expect_point_near(hit->point, eye + hit->distance_m * u);
}

TEST(GazeRaycaster, BuildFacingSkipsNonFinitePointsButKeepsInputIndices) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  const std::vector<Point> cloud{
      {.x = nan, .y = 0, .z = 2}, {.x = 0, .y = inf, .z = 2}, {.x = 0, .y = 0, .z = 0},  // at eye
      {.x = 0, .y = 0, .z = 3}};
  GazeRaycaster rc;
  rc.build_facing(cloud, {0, 0, 0}, 0.05f);
  EXPECT_EQ(rc.size(), 1u);

  const auto hit = rc.cast({0, 0, 0}, {0, 0, 1});
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->surfel_id, 3u);
  EXPECT_NEAR(hit->distance_m, 3.0, kTol);
}

TEST(GazeRaycaster, BuildSkipsInvalidDiscsButKeepsInputIndices) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<Disc> discs{disc(0, 0, 1, 0, 0, 0, 0.1f),     // zero normal
                                disc(0, 0, 1.5f, 0, 0, -1, 0.f),  // zero radius
                                disc(0, nan, 2, 0, 0, -1, 0.1f),  // non-finite centre
                                facing_down(0, 0, 4)};
  GazeRaycaster rc;
  rc.build(discs);
  EXPECT_EQ(rc.size(), 1u);
  const auto hit = rc.cast({0, 0, 0}, {0, 0, 1});
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->surfel_id, 3u);
  EXPECT_NEAR(hit->distance_m, 4.0, kTol);
}

TEST(GazeRaycaster, BuildFacingRejectsBadRadiusAndEye) {
  const std::vector<Point> cloud{{.x = 0, .y = 0, .z = 2}};
  GazeRaycaster rc;
  EXPECT_THROW(rc.build_facing(cloud, {0, 0, 0}, 0.f), std::invalid_argument);
  EXPECT_THROW(rc.build_facing(cloud, {0, 0, 0}, std::nanf("")), std::invalid_argument);
  EXPECT_THROW(rc.build_facing(cloud, {0, std::nan(""), 0}, 0.1f), std::invalid_argument);
}

TEST(GazeRaycaster, EmptySceneNeverHits) {
  GazeRaycaster rc;
  EXPECT_EQ(rc.size(), 0u);
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 1}));  // never built

  rc.build({});
  EXPECT_EQ(rc.size(), 0u);
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 1}));

  rc.build_facing({}, {0, 0, 0}, 0.1f);
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 1}));
}

TEST(GazeRaycaster, DegenerateRayReturnsNullopt) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};
  rc.build(discs);
  const double nan = std::numeric_limits<double>::quiet_NaN();

  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 0}));
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, nan}));
  EXPECT_FALSE(rc.cast({nan, 0, 0}, {0, 0, 1}));
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 1}, 0.0));
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 1}, nan));
}

TEST(GazeRaycaster, RebuildReplacesOldScene) {
  GazeRaycaster rc;
  const std::vector<Disc> first{facing_down(0, 0, 2)};
  rc.build(first);
  ASSERT_TRUE(rc.cast({0, 0, 0}, {0, 0, 1}));

  const std::vector<Disc> second{facing_down(1, 0, 4)};
  rc.build(second);
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 1}));
  const auto hit = rc.cast({1, 0, 0}, {0, 0, 1});
  ASSERT_TRUE(hit);
  EXPECT_EQ(hit->surfel_id, 0u);
  EXPECT_NEAR(hit->distance_m, 4.0, kTol);

  rc.build({});
  EXPECT_FALSE(rc.cast({1, 0, 0}, {0, 0, 1}));
}

TEST(GazeRaycaster, MaxDistanceCutsHitOff) {
  GazeRaycaster rc;
  const std::vector<Disc> discs{facing_down(0, 0, 3)};
  rc.build(discs);
  // Direction of length 10: the cut-off is in metres, not in units of |dir|.
  EXPECT_FALSE(rc.cast({0, 0, 0}, {0, 0, 10}, 2.9));
  const auto hit = rc.cast({0, 0, 0}, {0, 0, 10}, 3.1);
  ASSERT_TRUE(hit);
  EXPECT_NEAR(hit->distance_m, 3.0, kTol);
  EXPECT_TRUE(rc.cast({0, 0, 0}, {0, 0, 1}, std::numeric_limits<double>::infinity()));
}

}  // namespace
}  // namespace fovea::server
