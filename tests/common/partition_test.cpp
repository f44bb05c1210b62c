#include "fovea/common/partition.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace fovea {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::vector<double> kF3Outer = {5, 8, 18, 30, 60, 180};

/// A point at eccentricity `deg` (azimuth `az`) and depth `depth` along +z from an eye at `eye`.
Point at_angle(double deg, double az, double depth, Eigen::Vector3d eye = Eigen::Vector3d::Zero()) {
  const double r = std::tan(deg * kDeg) * depth;
  return {static_cast<float>(eye.x() + r * std::cos(az)), static_cast<float>(eye.y() + r * std::sin(az)),
          static_cast<float>(eye.z() + depth), 10, 20, 30, 255};
}

int region_of(const PartitionResult& r) {
  for (std::size_t k = 0; k < r.regions.size(); ++k)
    if (!r.regions[k].empty()) return static_cast<int>(k);
  return -1;
}

int classify(double deg, double az = 0.3, double depth = 2.0) {
  const Point p = at_angle(deg, az, depth);
  return region_of(partition(std::span(&p, 1), GazeRay{}, kF3Outer));
}

TEST(Partition, PointsAtKnownAnglesLandInTheirRegion) {
  EXPECT_EQ(classify(0.0), 0);
  EXPECT_EQ(classify(2.5), 0);
  EXPECT_EQ(classify(6.5), 1);
  EXPECT_EQ(classify(12), 2);
  EXPECT_EQ(classify(25), 3);
  EXPECT_EQ(classify(45), 4);
  EXPECT_EQ(classify(75), 5);
  EXPECT_EQ(classify(89.5), 5);
}

TEST(Partition, BoundariesBelongToTheInnerRegion) {
  const double bounds[] = {5, 8, 18, 30, 60};
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(classify(bounds[k]), k) << "on the " << bounds[k] << " deg boundary";
    EXPECT_EQ(classify(bounds[k] + 1e-3), k + 1) << "just outside " << bounds[k] << " deg";
    EXPECT_EQ(classify(bounds[k] - 1e-3), k) << "just inside " << bounds[k] << " deg";
  }
}

TEST(Partition, PointsBehindOrBesideTheEyeGoToTheOutermostRegion) {
  const std::vector<Point> pts = {{0, 0, -1}, {1, 0, 0}, {0, 0, 0}, {0.01f, 0, -5}};
  const PartitionResult r = partition(pts, GazeRay{}, kF3Outer);
  EXPECT_EQ(r.regions[5].size(), 4u);
}

TEST(Partition, ArbitraryEyeAndUnnormalizedGaze) {
  const Eigen::Vector3d eye(1, -2, 3);
  const Eigen::Vector3d dir = Eigen::Vector3d(1, 1, 0) * 7.0;  // gaze along +x+y
  // Rotate test points so that they sit at 3° and 10° from this gaze.
  const Eigen::Vector3d u = dir.normalized();
  const Eigen::Vector3d w = Eigen::Vector3d(0, 0, 1);
  auto make = [&](double deg) {
    const Eigen::Vector3d q = eye + 4.0 * (std::cos(deg * kDeg) * u + std::sin(deg * kDeg) * w);
    return Point{float(q.x()), float(q.y()), float(q.z())};
  };
  const std::vector<Point> pts = {make(3), make(10), make(100)};
  const PartitionResult r = partition(pts, GazeRay{eye, dir}, kF3Outer);
  EXPECT_EQ(r.regions[0].size(), 1u);
  EXPECT_EQ(r.regions[2].size(), 1u);
  EXPECT_EQ(r.regions[5].size(), 1u);
}

TEST(Partition, KeepsEveryPointAndItsColour) {
  std::vector<Point> pts;
  for (int i = 0; i < 1000; ++i) pts.push_back(at_angle(i * 0.09, i * 0.7, 1.0 + i * 0.001));
  const PartitionResult r = partition(pts, GazeRay{}, kF3Outer);
  std::size_t total = 0;
  for (const auto& c : r.regions) total += c.size();
  EXPECT_EQ(total, pts.size());
  EXPECT_EQ(r.regions[0].front().g, 20);
}

TEST(Partition, ZeroGazeIsRejected) {
  const Point p{0, 0, 1};
  EXPECT_THROW(partition(std::span(&p, 1), GazeRay{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()}, kF3Outer),
               std::invalid_argument);
}

TEST(FoveaDistance, UsesTheFoveaConeCentroidWhateverTheProfile) {
  // Two points in the 5° cone at depth 1 and 3, one outside at depth 10.
  const std::vector<Point> pts = {{0, 0, 1}, {0, 0, 3}, {5, 0, 10}};
  const std::vector<double> single = {180};  // F0/FREF-like: one region
  const PartitionResult r = partition(pts, GazeRay{}, single);
  EXPECT_EQ(r.fovea_cone_points, 2u);
  const D0 d0 = fovea_distance(r, pts, GazeRay{}, nullptr);
  EXPECT_EQ(d0.source, D0Source::fovea_centroid);
  EXPECT_DOUBLE_EQ(d0.d0_m, 2.0);
}

TEST(FoveaDistance, FallsBackToGazeHitThenCloudCentroid) {
  const std::vector<Point> pts = {{3, 0, 1}, {-3, 0, 1}};  // both far outside the fovea cone
  const PartitionResult r = partition(pts, GazeRay{}, kF3Outer);
  ASSERT_EQ(r.fovea_cone_points, 0u);
  const Eigen::Vector3d hit(0, 0, 4);
  const D0 a = fovea_distance(r, pts, GazeRay{}, &hit);
  EXPECT_EQ(a.source, D0Source::gaze_hit);
  EXPECT_DOUBLE_EQ(a.d0_m, 4.0);
  const D0 b = fovea_distance(r, pts, GazeRay{}, nullptr);
  EXPECT_EQ(b.source, D0Source::cloud_centroid);
  EXPECT_DOUBLE_EQ(b.d0_m, 1.0);
}

}  // namespace
}  // namespace fovea
