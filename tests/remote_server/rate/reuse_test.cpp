#include "fovea/server/rate/reuse.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <tuple>

#include "fovea/common/codec/codec.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/server/rate/quality.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"

namespace fovea::rate {
namespace {

Profile load(const char* name) { return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml"); }

Eigen::Vector3d rotated(const Eigen::Vector3d& d, double deg) {  // about the y axis
  const double a = deg * std::numbers::pi / 180;
  return {d.x() * std::cos(a) + d.z() * std::sin(a), d.y(), -d.x() * std::sin(a) + d.z() * std::cos(a)};
}

TEST(Reuse, ThresholdsFollowTheAcuityModel) {
  const Profile f3 = load("F3");  // m = 0.022, MAR0 = 1 arcmin: MAR0/m = 0.758°
  const double k = 0.1 / 1.1;
  EXPECT_NEAR(reuse_gaze_threshold_deg(f3, 0), k * (5 + 1.0 / 60 / 0.022), 1e-12);  // 0.52°: its outer edge
  EXPECT_NEAR(reuse_gaze_threshold_deg(f3, 1), k * (5 + 1.0 / 60 / 0.022), 1e-12);  // 0.52°
  EXPECT_NEAR(reuse_gaze_threshold_deg(f3, 2), k * (8 + 1.0 / 60 / 0.022), 1e-12);   // 0.80°
  EXPECT_NEAR(reuse_gaze_threshold_deg(f3, 3), k * (18 + 1.0 / 60 / 0.022), 1e-12);  // 1.71°
  EXPECT_NEAR(reuse_gaze_threshold_deg(f3, 4), k * (30 + 1.0 / 60 / 0.022), 1e-12);  // 2.80°
  EXPECT_NEAR(reuse_gaze_threshold_deg(f3, 5), k * (60 + 1.0 / 60 / 0.022), 1e-12);  // 5.52°
  // MAR at the moved edge is within 1/(1+eps) of the MAR there before.
  for (std::size_t r = 1; r < 6; ++r) {
    const double e = f3.regions[r].inner_deg, d = reuse_gaze_threshold_deg(f3, r);
    EXPECT_NEAR(f3.acuity.mar_deg(e - d) * 1.1, f3.acuity.mar_deg(e), 1e-12);
  }
}

TEST(Reuse, GazeMoveCountsRotationAndTranslation) {
  const GazeRay a{Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 1)};
  EXPECT_NEAR(gaze_move_deg(a, {a.eye, rotated(a.direction, 0.5)}, 2.0), 0.5, 1e-9);
  EXPECT_NEAR(gaze_move_deg(a, {a.eye, 3.0 * rotated(a.direction, 2.0)}, 2.0), 2.0, 1e-9);  // length does not matter
  EXPECT_NEAR(gaze_move_deg(a, {Eigen::Vector3d(0.02, 0, 0), a.direction}, 2.0), std::atan(0.01) * 180 / std::numbers::pi, 1e-9);
  EXPECT_NEAR(gaze_move_deg(a, a, 2.0), 0.0, 1e-12);
}

TEST(Reuse, DecisionNeedsSameMapSmallMoveSameD0AndASuffix) {
  const Profile f3 = load("F3");
  const GazeRay g0{Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, 1)};
  std::vector<RegionAnchor> anchors(6);
  for (auto& a : anchors) a = {true, 10, 7, g0, 2.0};
  // Unmoved, or fixational jitter: the whole frame.
  EXPECT_EQ(first_reused_region(f3, anchors, 7, g0, 2.0), 0u);
  EXPECT_EQ(first_reused_region(f3, anchors, 7, {g0.eye, rotated(g0.direction, 0.3)}, 2.0), 0u);
  // 0.6°: the fovea and the parafovea (0.52°) are rebuilt.
  EXPECT_EQ(first_reused_region(f3, anchors, 7, {g0.eye, rotated(g0.direction, 0.6)}, 2.0), 2u);
  // 1°: the perifovea (0.80°) must be rebuilt, near peripheral (1.71°) and beyond may stay.
  const GazeRay g1{g0.eye, rotated(g0.direction, 1.0)};
  EXPECT_EQ(first_reused_region(f3, anchors, 7, g1, 2.0), 3u);
  // 3°: only the far peripheral region (5.52°) stays.
  const GazeRay g3{g0.eye, rotated(g0.direction, 3.0)};
  EXPECT_EQ(first_reused_region(f3, anchors, 7, g3, 2.0), 5u);
  // 6°: nothing.
  EXPECT_EQ(first_reused_region(f3, anchors, 7, {g0.eye, rotated(g0.direction, 6.0)}, 2.0), 6u);
  // The map changed: nothing.
  EXPECT_EQ(first_reused_region(f3, anchors, 8, g0, 2.0), 6u);
  // d0 moved by more than 10 %: every voxel size changes by as much: nothing.
  EXPECT_EQ(first_reused_region(f3, anchors, 7, g0, 2.3), 6u);
  EXPECT_EQ(first_reused_region(f3, anchors, 7, g0, 2.1), 0u);
  // A suffix: the mid peripheral region not reusable (never sent) stops at the far one.
  anchors[4].valid = false;
  EXPECT_EQ(first_reused_region(f3, anchors, 7, g0, 2.0), 5u);
}

Cloud random_room(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-3, 3);
  Cloud c;
  for (std::size_t i = 0; i < n; ++i) {
    Point p{};
    p.x = u(rng);
    p.y = u(rng);
    p.z = u(rng);
    p.r = static_cast<std::uint8_t>(i);
    c.push_back(p);
  }
  return c;
}

std::vector<std::tuple<float, float, float>> sorted_points(const std::vector<const Cloud*>& clouds) {
  std::vector<std::tuple<float, float, float>> v;
  for (const Cloud* c : clouds)
    for (const Point& p : *c) v.emplace_back(p.x, p.y, p.z);
  std::sort(v.begin(), v.end());
  return v;
}

// Over a scripted sequence of small and large gaze moves, the regions the operator holds (reused
// ones from their own frames, rebuilt ones from this frame) always partition the map: no point
// missing, none twice; and the fovea holds every point of the current fovea cone but its outer
// crescent of the reuse threshold.
TEST(Reuse, ReusedAndRebuiltRegionsPartitionTheMapExactly) {
  const Profile f3 = load("F3");
  const Cloud map = random_room(60000, 3);
  const auto all = sorted_points({&map});
  std::vector<RegionAnchor> anchors(f3.regions.size());
  std::vector<Cloud> held(f3.regions.size());  // the points (unsampled) of each region the operator holds
  const double angles[] = {0, 0.2, 0.4, 0.9, 1.2, 1.3, 3.0, 3.1, 0.0, 8.0, 8.3, 8.5, 8.9, 9.6};
  std::size_t reused_total = 0;
  for (std::size_t frame = 0; frame < std::size(angles); ++frame) {
    const GazeRay ray{Eigen::Vector3d(0.1, 0, 0), rotated(Eigen::Vector3d(0, 0, 1), angles[frame])};
    const double d0 = 2.0;  // a fixed d0: this test is about the point sets
    const std::size_t k = first_reused_region(f3, anchors, 1, ray, d0);
    reused_total += f3.regions.size() - k;
    Cloud keep;
    reuse_keep_inner(map, f3, anchors, k, keep);
    const Profile inner = truncated_profile(f3, k);
    std::vector<double> outer;
    for (const RegionSpec& r : inner.regions) outer.push_back(r.outer_deg);
    const PartitionResult part = partition(keep, ray, outer);
    for (std::size_t r = 0; r < k; ++r) {
      held[r] = part.regions[r];
      anchors[r] = {true, frame, 1, ray, d0};
    }
    std::vector<const Cloud*> clouds;
    for (const Cloud& c : held) clouds.push_back(&c);
    ASSERT_EQ(sorted_points(clouds), all) << "frame " << frame << ", reused from region " << k;
    // Every point within 5° − delta_0 of the current gaze is in the fovea the operator holds.
    const double fov[2] = {5.0 - reuse_gaze_threshold_deg(f3, 0), 180.0};
    const auto inner_cone = sorted_points({&partition(map, ray, fov).regions[0]});
    const auto fovea_held = sorted_points({&held[0]});
    EXPECT_TRUE(std::includes(fovea_held.begin(), fovea_held.end(), inner_cone.begin(), inner_cone.end())) << "frame " << frame;
  }
  EXPECT_GT(reused_total, 10u) << "the script reuses regions";
}

TEST(Reuse, TruncatedProfileExtendsItsLastRegion) {
  const Profile f2 = load("F2");
  const Profile t = truncated_profile(f2, 3);
  ASSERT_EQ(t.regions.size(), 3u);
  EXPECT_EQ(t.regions[2].inner_deg, 8);
  EXPECT_EQ(t.regions[2].outer_deg, 180);
  EXPECT_EQ(t.regions[2].voxel_eccentricity_deg, f2.regions[2].voxel_eccentricity_deg);
  EXPECT_NO_THROW(validate_profile(t, "truncated"));
}

}  // namespace
}  // namespace fovea::rate

namespace fovea::rate {
namespace {

TEST(Reuse, FrameD0IsTheFoveatorsAndLevelSetHoldsEveryLevel) {
  const Profile f2 = load("F2");
  const Cloud map = random_room(20000, 5);
  const GazeRay ray{Eigen::Vector3d(0.1, 0.2, 0), Eigen::Vector3d(0.2, 0.1, 1)};
  EXPECT_DOUBLE_EQ(frame_d0_m(map, ray, nullptr), foveate(map, ray, f2).d0.d0_m);
  const LevelSet set(f2, "F2");
  EXPECT_EQ(set.max_level(), max_quality_level());
  for (int l = 0; l <= set.max_level(); ++l) {
    ASSERT_TRUE(set.codec(l));
    EXPECT_EQ(set.truncated(l, 5).regions.size(), 5u);
    EXPECT_EQ(set.truncated(l, 2).regions.back().outer_deg, 180);
    EXPECT_EQ(set.truncated(l, 2).regions[1].voxel_eccentricity_deg, set.profile(l).regions[1].voxel_eccentricity_deg);
  }
  EXPECT_EQ(set.codec(0)->settings(), codec::make_codec(f2.codec, "F2")->settings());
  EXPECT_NE(set.codec(3)->settings(), set.codec(0)->settings());
}

}  // namespace
}  // namespace fovea::rate
