#include "fovea/common/partition.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <tuple>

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

/// Points at, just inside and just outside the bounds 5°, 8° and 18° of the +z gaze from the
/// origin (within the tolerance and beyond it), random points all around, some behind or at the eye,
/// and non-finite ones; `n` of them (not a multiple of four, so the scalar tail is exercised too).
std::vector<Point> awkward_cloud(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-3, 3);
  std::vector<Point> pts;
  const double bounds[] = {5, 8, 18};
  // Just inside and outside the bound and its tolerance (2e-6 on tan²): tan² × (1 + rel).
  auto near_bound = [&](double b, int i) {
    const double rel = i == 20 ? 1e-3 : (i - 10) * 5e-7;
    return std::atan(std::tan(b * kDeg) * std::sqrt(1 + rel)) / kDeg;
  };
  constexpr float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  for (std::size_t i = 0; pts.size() < n; ++i) {
    switch (i % 5) {
      case 0: pts.push_back(at_angle(near_bound(bounds[i / 5 % 3], static_cast<int>(i / 15 % 21)), 0.37 * i, 0.5 + 0.01 * (i % 300))); break;
      case 1: pts.push_back({0, 0, 0}); break;
      default: pts.push_back({u(rng), u(rng), u(rng)}); break;
    }
    if (i % 997 == 3) pts.back() = {nan, 0, 1};
    if (i % 991 == 5) pts.back() = {0, inf, 1};
    if (i % 983 == 7) pts.back() = {0, 0, inf};
    pts.back().r = static_cast<std::uint8_t>(i);
    pts.back().g = static_cast<std::uint8_t>(i >> 8);
  }
  return pts;
}

bool same_bytes(const std::vector<Point>& a, const std::vector<Point>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(Point)) == 0);
}

TEST(PartitionCone, FoveaConeIsClassifysCountAndSumToTheBit) {
  const std::vector<double> outer = {5, 8, 18, 30, 60, 180};
  for (std::size_t n : {0u, 1u, 3u, 6u, 4099u, 60001u}) {
    const std::vector<Point> pts = awkward_cloud(n, 7);
    for (const GazeRay& ray : {GazeRay{}, GazeRay{Eigen::Vector3d(0.1, -0.2, 0.05), Eigen::Vector3d(0.3, 0.1, 2)}}) {
      const ConeClassifier cone(ray, outer);
      ConeLabels labels;
      cone.classify(pts, labels);
      std::size_t points = 99;
      Eigen::Vector3d sum(1, 2, 3);
      cone.fovea_cone(pts, points, sum);
      EXPECT_EQ(points, labels.fovea_cone_points) << n;
      EXPECT_EQ(sum.x(), labels.fovea_cone_sum.x()) << n;  // the same doubles, not merely close
      EXPECT_EQ(sum.y(), labels.fovea_cone_sum.y()) << n;
      EXPECT_EQ(sum.z(), labels.fovea_cone_sum.z()) << n;
      if (n > 1000 && ray.direction == Eigen::Vector3d::UnitZ()) {
        EXPECT_GT(points, 100u) << "the cloud has fovea points";
      }
    }
  }
}

// An eye far from the origin, off the float grid, and points 0.3 mm to 1 cm in front of it:
// rounded to float, the eye moves by as much as such a point's offset, so only the exact test can
// judge them; fovea_cone() must count what classify() counts.
TEST(PartitionCone, FoveaConeNearAFarEyeIsClassifys) {
  // Half a float step off the grid (2^-14 at 512 and 1000, 2^-15 at 300), across the gaze.
  const Eigen::Vector3d eye(512 + 0.49 * 0x1p-14, -300 - 0.49 * 0x1p-15, 1000 + 0.49 * 0x1p-14);
  const GazeRay ray{eye, Eigen::Vector3d(1, 0, -1)};
  const Eigen::Vector3d u = ray.direction.normalized(), w = u.unitOrthogonal(), v = u.cross(w);
  std::vector<Point> pts;
  for (int i = 0; i < 4000; ++i) {
    const double deg = 0.01 * (i % 1000), depth = 0.0003 * std::pow(3.3, i / 1000), az = 0.7 * i;
    const Eigen::Vector3d q = eye + depth * (std::cos(deg * kDeg) * u + std::sin(deg * kDeg) * (std::cos(az) * w + std::sin(az) * v));
    pts.push_back({static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z())});
  }
  const double outer[] = {180};
  const ConeClassifier cone(ray, outer);
  ConeLabels labels;
  cone.classify(pts, labels);
  std::size_t points = 0;
  Eigen::Vector3d sum;
  cone.fovea_cone(pts, points, sum);
  EXPECT_EQ(points, labels.fovea_cone_points);
  EXPECT_EQ(sum, labels.fovea_cone_sum);
  EXPECT_GT(labels.fovea_cone_points, 100u);
  EXPECT_LT(labels.fovea_cone_points, pts.size());
}

TEST(PartitionCone, SelectFirstRegionKeepsWhatEveryConePutsInRegionZero) {
  const double b5[] = {5, 180}, b18[] = {18, 180}, b100[] = {100, 180}, one[] = {180};
  const ConeClassifier c5(GazeRay{}, b5);
  const ConeClassifier c18(GazeRay{Eigen::Vector3d(0.05, 0, 0), Eigen::Vector3d(0.1, 0, 1)}, b18);
  const ConeClassifier wide(GazeRay{Eigen::Vector3d(0, 0, -1), Eigen::Vector3d(0, 0.2, 1)}, b100);  // a bound past 90°
  const ConeClassifier all(GazeRay{}, one);
  for (std::size_t n : {0u, 2u, 7u, 4097u, 40003u}) {
    const std::vector<Point> pts = awkward_cloud(n, 9);
    for (const std::vector<ConeClassifier>& cones : {std::vector{c5}, std::vector{c18, wide}, std::vector{wide, c5, c18},
                                                     std::vector{all, c18}}) {
      std::vector<Point> want;
      for (const Point& p : pts) {
        bool keep = true, f;
        for (const ConeClassifier& c : cones) keep = keep && c.classify(p, f) == 0;
        if (keep) want.push_back(p);
      }
      std::vector<Point> got(5, Point{1, 2, 3});  // replaced, not appended to
      ConeClassifier::select_first_region(cones, pts, got);
      EXPECT_TRUE(same_bytes(got, want)) << n << " points, " << cones.size() << " cones: " << got.size() << " kept, want "
                                         << want.size();
      if (n > 1000) {
        EXPECT_GT(want.size(), 10u) << "some points are kept";
        EXPECT_LT(want.size(), n / 2) << "most are not";
      }
    }
    std::vector<Point> got;
    ConeClassifier::select_first_region(std::span<const ConeClassifier>(&all, 1), pts, got);
    EXPECT_TRUE(same_bytes(got, pts)) << "one region holds every point";
    ConeClassifier::select_first_region({}, pts, got);
    EXPECT_TRUE(same_bytes(got, pts)) << "no cone holds every point";
  }
}

TEST(ConeLabels, RunsAreTheLabelsConsecutiveEqualStretches) {
  // for_each_run() against the one-label-at-a-time scan: runs of every length from 1 to past a
  // 64-bit word, at every alignment, ending at the last label, and labels that differ in one bit.
  std::mt19937 rng(3);
  for (int trial = 0; trial < 200; ++trial) {
    ConeLabels l;
    const std::size_t n = rng() % 300;
    while (l.labels.size() < n) {
      const std::uint8_t v = static_cast<std::uint8_t>(rng() % 3 == 0 ? 1u << (rng() % 8) : rng() % 6);
      const std::size_t len = 1 + rng() % (rng() % 4 == 0 ? 40 : 9);
      for (std::size_t k = 0; k < len && l.labels.size() < n; ++k) l.labels.push_back(v);
    }
    std::vector<std::tuple<std::uint8_t, std::size_t, std::size_t>> want, got;
    for (std::size_t i = 0, j; i < n; i = j) {
      for (j = i + 1; j < n && l.labels[j] == l.labels[i];) ++j;
      want.emplace_back(l.labels[i], i, j);
    }
    l.for_each_run([&](std::uint8_t k, std::size_t i, std::size_t j) { got.emplace_back(k, i, j); });
    ASSERT_EQ(got, want) << "trial " << trial << ", " << n << " labels";
  }
}

}  // namespace
}  // namespace fovea
