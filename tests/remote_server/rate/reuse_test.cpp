#include "fovea/server/rate/reuse.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <tuple>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/server/rate/cell_versions.hpp"
#include "fovea/server/rate/quality.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"
#include "reuse_reference.hpp"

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

// Regions 0..k−1 rebuilt around `ray` from the points the reused regions (k..) leave, as the
// server builds them (unsampled).
PartitionResult rebuilt_regions(const Cloud& map, const Profile& profile, const std::vector<RegionAnchor>& anchors,
                                std::size_t k, const GazeRay& ray) {
  Cloud keep;
  reuse_keep_inner(map, profile, anchors, k, keep);
  std::vector<double> outer;
  for (const RegionSpec& r : truncated_profile(profile, k).regions) outer.push_back(r.outer_deg);
  return partition(keep, ray, outer);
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
    const PartitionResult part = rebuilt_regions(map, f3, anchors, k, ray);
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

// The points of clouds with their colours, sorted: equal for the same points in any order.
std::vector<std::tuple<float, float, float, int>> sorted_coloured(const std::vector<const Cloud*>& clouds) {
  std::vector<std::tuple<float, float, float, int>> v;
  for (const Cloud* c : clouds)
    for (const Point& p : *c) v.emplace_back(p.x, p.y, p.z, p.r << 16 | p.g << 8 | p.b);
  std::sort(v.begin(), v.end());
  return v;
}

TEST(CellVersions, UnchangedCellsKeepTheirVersionWhateverThePointOrder) {
  Cloud map = random_room(20000, 11);
  const auto v1 = CellVersions::next(nullptr, map, 1);
  EXPECT_EQ(v1->changed_cells(), v1->cells());
  EXPECT_GT(v1->cells(), 1000u);  // 6 m cube in 0.25 m cells: 13824 cells, most hold a point
  std::mt19937 rng(3);
  std::shuffle(map.begin(), map.end(), rng);
  const auto v2 = CellVersions::next(v1.get(), map, 2);
  EXPECT_EQ(v2->changed_cells(), 0u) << "the same points in another order";
  EXPECT_EQ(v2->cells(), v1->cells());
  map[5].g = 200;  // one colour changed: its cell, and no other
  const auto v3 = CellVersions::next(v2.get(), map, 3);
  EXPECT_EQ(v3->changed_cells(), 1u);
  const Point moved = map[7];
  map.erase(map.begin() + 7);  // one point gone: its cell changed
  const auto v4 = CellVersions::next(v3.get(), map, 4);
  EXPECT_EQ(v4->changed_cells(), 1u);
  map.push_back(moved);  // and back: changed again (a new version), not back to its old one
  const auto v5 = CellVersions::next(v4.get(), map, 5);
  EXPECT_EQ(v5->changed_cells(), 1u);
  const auto v6 = CellVersions::next(v5.get(), Cloud{}, 6);  // the map emptied: every cell changed
  EXPECT_EQ(v6->changed_cells(), v5->cells());
  const auto v7 = CellVersions::next(v6.get(), Cloud{}, 7);
  EXPECT_EQ(v7->changed_cells(), 0u) << "empty and still empty";
  EXPECT_THROW(CellVersions::next(v7.get(), map, 7), std::invalid_argument) << "a version that does not grow";
  EXPECT_THROW(CellVersions::next(nullptr, map, 1, 0.0), std::invalid_argument);
  EXPECT_THROW(CellVersions::next(nullptr, map, 1, std::nan("")), std::invalid_argument);
}

TEST(CellVersions, ChangedWithinTestsTheConeBandOfTheChangedCellsOnly) {
  Cloud map;
  Point p{};
  p.x = 1.0f, p.y = 0.1f, p.z = 1.7f;  // about 30° off the gaze (+z) from the origin
  map.push_back(p);
  p.x = 0.02f, p.y = 0.01f, p.z = 3.0f;  // on the gaze
  map.push_back(p);
  const auto v1 = CellVersions::next(nullptr, map, 1);
  map[0].r = 9;  // only the point at 30° changes
  const auto v2 = CellVersions::next(v1.get(), map, 2);
  const GazeRay ray{Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ()};
  EXPECT_FALSE(v2->changed_within(1, ray, 0, 5)) << "the fovea's band holds no changed cell";
  EXPECT_FALSE(v2->changed_within(1, ray, 60, 180));
  EXPECT_TRUE(v2->changed_within(1, ray, 18, 60));
  EXPECT_FALSE(v2->changed_within(2, ray, 18, 60)) << "nothing changed after version 2";
  EXPECT_TRUE(v2->changed_within(0, ray, 0, 5)) << "since 0 the on-gaze cell is new too";
  const GazeRay inside{Eigen::Vector3d(1.0, 0.1, 1.7), Eigen::Vector3d::UnitX()};
  EXPECT_TRUE(v2->changed_within(1, inside, 170, 180)) << "an eye inside a changed cell sees it at every angle";
}

// A live map: every frame is a new map version, and an object moves either near the gaze or far
// behind the operator. With the cells' versions, the regions whose cone holds no change are reused
// from their own frames, and what the operator holds (reused regions from their frames, rebuilt
// ones from this one) is still exactly the current map: the points a from-scratch frame is built
// from, colours included. Under the whole-map rule (no cells) nothing is ever reused.
TEST(Reuse, OnALiveMapOnlyRegionsWhoseConeChangedAreRebuilt) {
  const Profile f3 = load("F3");
  const Cloud room = random_room(60000, 3);
  const GazeRay ray0{Eigen::Vector3d(0.1, 0, 0), Eigen::Vector3d(0, 0, 1)};
  // The moving object: 300 points in a 10 cm cube, 1° off the gaze at 2.5 m (in the fovea), or
  // behind the eye (far peripheral).
  auto object = [](std::size_t frame, bool near_gaze) {
    Cloud c;
    std::mt19937 rng(static_cast<unsigned>(frame));
    std::uniform_real_distribution<float> u(0, 0.1f);
    const float shift = 0.004f * static_cast<float>(frame);
    for (int i = 0; i < 300; ++i) {
      Point p{};
      p.x = (near_gaze ? 0.14f : 0.5f) + u(rng) + shift;
      p.y = u(rng);
      p.z = near_gaze ? 2.5f + u(rng) : -2.0f - u(rng);
      p.g = static_cast<std::uint8_t>(frame);
      c.push_back(p);
    }
    return c;
  };
  auto run = [&](bool with_cells, std::vector<std::size_t>* ks) {
    std::vector<RegionAnchor> anchors(f3.regions.size());
    std::vector<Cloud> held(f3.regions.size());
    std::shared_ptr<const CellVersions> cells;
    for (std::size_t frame = 0; frame < 24; ++frame) {
      const std::uint64_t version = frame + 1;
      Cloud map = room;
      const Cloud obj = object(frame, frame < 12);  // near the gaze, then behind the eye
      map.insert(map.end(), obj.begin(), obj.end());
      cells = CellVersions::next(cells.get(), map, version);
      // A fixation with tremor.
      const GazeRay ray{ray0.eye, rotated(ray0.direction, 0.05 * std::sin(static_cast<double>(frame)))};
      const double d0 = 2.0;
      const std::size_t k = first_reused_region(f3, anchors, version, ray, d0, kReuseTolerance, 0,
                                                with_cells ? cells.get() : nullptr);
      ks->push_back(k);
      const PartitionResult part = rebuilt_regions(map, f3, anchors, k, ray);
      for (std::size_t r = 0; r < k; ++r) {
        held[r] = part.regions[r];
        const bool last_built = r + 1 == k;
        anchors[r] = {true, frame, version, ray, d0, 0, last_built ? 180.0 : f3.regions[r].outer_deg};
      }
      std::vector<const Cloud*> clouds;
      for (const Cloud& c : held) clouds.push_back(&c);
      ASSERT_EQ(sorted_coloured(clouds), sorted_coloured({&map})) << "frame " << frame << ", reused from region " << k;
    }
  };
  std::vector<std::size_t> ks, whole;
  run(true, &ks);
  run(false, &whole);
  ASSERT_EQ(ks.size(), 24u);
  EXPECT_EQ(ks[0], f3.regions.size()) << "the first frame is built whole";
  // The object moves in the fovea: the fovea is rebuilt, and the regions next to it whose band a
  // changed cell's bounding sphere reaches (a 0.25 m cell at 2.5 m spans ±5°); from the near
  // peripheral (18°) on, every region is reused.
  for (std::size_t f = 1; f < 12; ++f) {
    EXPECT_GE(ks[f], 1u) << "frame " << f;
    EXPECT_LE(ks[f], 3u) << "frame " << f;
  }
  // It moves behind the eye (the far peripheral): everything is rebuilt (the reused regions are a
  // suffix), every frame.
  for (std::size_t f = 12; f < 24; ++f) EXPECT_EQ(ks[f], f3.regions.size()) << "frame " << f;
  for (std::size_t k : whole) EXPECT_EQ(k, f3.regions.size()) << "the whole-map rule reuses nothing on a live map";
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

namespace fovea::rate {
namespace {

bool same_bytes(const Cloud& a, const Cloud& b) {  // same points, colours and order
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(Point)) == 0);
}

// Points on the anchors' cone boundaries (the tolerance's either side), at and behind an eye, and
// non-finite ones, among a random room; an odd count.
Cloud awkward_map(const std::vector<RegionAnchor>& anchors, const Profile& profile, std::size_t n) {
  Cloud map = random_room(n, 17);
  std::size_t i = 0;
  for (std::size_t j = 1; j < anchors.size(); ++j) {
    const GazeRay& a = anchors[j].ray;
    const Eigen::Vector3d u = a.direction.normalized();
    const Eigen::Vector3d w = u.unitOrthogonal(), v = u.cross(w);
    const double b = profile.regions[j - 1].outer_deg * std::numbers::pi / 180;
    for (int step = 0; step <= 20; ++step)  // tan² × (1 + rel) across the bound and its tolerance (2e-6)
      for (int az = 0; az < 6; ++az) {
        const double rel = step == 20 ? 1e-3 : (step - 10) * 5e-7;
        const double t = std::atan(std::tan(b) * std::sqrt(1 + rel));
        const double depth = 0.7 + 0.3 * az;
        const Eigen::Vector3d q = a.eye + depth * (std::cos(t) * u + std::sin(t) * (std::cos(az) * w + std::sin(az) * v));
        map[i++ % map.size()] = Point{static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()), 1, 2, 3};
      }
    map[i++ % map.size()] = Point{static_cast<float>(a.eye.x()), static_cast<float>(a.eye.y()), static_cast<float>(a.eye.z())};
  }
  constexpr float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  map[map.size() / 3] = Point{nan, 0, 1};
  map[map.size() / 2] = Point{0, 0, inf};
  map[map.size() - 1] = Point{-inf, 1, 1};
  return map;
}

TEST(Reuse, KeepInnerIsThePartitionOncePerReusedRegionsPointsInTheirOrder) {
  Profile f3 = load("F3");
  const GazeRay g0{Eigen::Vector3d(0.1, 0, 0), Eigen::Vector3d(0, 0, 1)};
  // Each region built at another gaze (and eye), as a sequence of saccades leaves them.
  std::vector<RegionAnchor> anchors(f3.regions.size());
  for (std::size_t r = 0; r < anchors.size(); ++r) {
    const GazeRay ray{g0.eye + Eigen::Vector3d(0.01 * r, -0.02 * r, 0), rotated(g0.direction, 1.3 * r) * (1 + r)};
    anchors[r] = {true, r, 1, ray, 2.0};
  }
  const Cloud map = awkward_map(anchors, f3, 60001);
  std::size_t kept_some = 0;
  for (int variant = 0; variant < 2; ++variant) {
    if (variant == 1) f3.regions[3].outer_deg = 100;  // a keep bound past 90°: every point in front of the eye
    for (std::size_t k = 0; k <= f3.regions.size(); ++k) {
      Cloud want, got(3, Point{1, 1, 1});
      reference::reuse_keep_inner(map, f3, anchors, k, want);
      reuse_keep_inner(map, f3, anchors, k, got);
      EXPECT_TRUE(same_bytes(got, want)) << "variant " << variant << ", k " << k << ": " << got.size() << " points, want "
                                         << want.size();
      if (k > 0 && k < f3.regions.size()) kept_some += !want.empty() && want.size() < map.size();
    }
    // Fewer anchors than regions: only those there are select.
    Cloud want, got;
    reference::reuse_keep_inner(map, f3, std::span(anchors).first(4), 2, want);
    reuse_keep_inner(map, f3, std::span(anchors).first(4), 2, got);
    EXPECT_TRUE(same_bytes(got, want)) << "four anchors";
  }
  EXPECT_GE(kept_some, 8u) << "the reused regions cut the map";
  // The map has points across the 5° bound around anchor 1's gaze: d0 counts the same ones.
  EXPECT_EQ(frame_d0_m(map, anchors[1].ray, nullptr), reference::frame_d0_m(map, anchors[1].ray, nullptr));
  // A zero gaze is refused as partition() refuses it.
  anchors[5].ray.direction = Eigen::Vector3d::Zero();
  Cloud keep;
  EXPECT_THROW(reuse_keep_inner(map, f3, anchors, 3, keep), std::invalid_argument);
}

TEST(Reuse, KeepInnerOnOffice1IsTheOldAlgorithms) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud map = load_cloud(path);
  const Profile f2 = load("F2");
  std::vector<RegionAnchor> anchors(f2.regions.size());
  for (std::size_t r = 0; r < anchors.size(); ++r)
    anchors[r] = {true, r, 1, GazeRay{Eigen::Vector3d::Zero(), rotated(Eigen::Vector3d(0.1, 0.05, 1.0), 0.7 * r)}, 2.0};
  for (std::size_t k = 1; k < f2.regions.size(); ++k) {
    Cloud want, got;
    reference::reuse_keep_inner(map, f2, anchors, k, want);
    reuse_keep_inner(map, f2, anchors, k, got);
    EXPECT_TRUE(same_bytes(got, want)) << "k " << k << ": " << got.size() << " points, want " << want.size();
    EXPECT_LT(want.size(), map.size()) << "k " << k;
    EXPECT_GT(want.size(), 0u) << "k " << k;
  }
}

TEST(Reuse, FrameD0IsTheOldOneAndTheFoveatorsToTheBit) {
  const Profile f2 = load("F2");
  const Eigen::Vector3d hit(0.5, 0.4, 2.5);
  const GazeRay rays[] = {{Eigen::Vector3d(0.1, 0.2, 0), Eigen::Vector3d(0.2, 0.1, 1)},
                          {Eigen::Vector3d(-0.3, 0, 0.2), Eigen::Vector3d(-1, 0.3, 0.4)},
                          {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0, 0, 1)}};
  for (std::size_t n : {1u, 3u, 4u, 4103u, 50001u}) {
    const Cloud map = random_room(n, 21);
    for (const GazeRay& ray : rays)
      for (const Eigen::Vector3d* h : {static_cast<const Eigen::Vector3d*>(nullptr), &hit}) {
        const double d0 = frame_d0_m(map, ray, h);
        EXPECT_EQ(d0, reference::frame_d0_m(map, ray, h)) << n << " points";  // bit for bit, not merely close
        EXPECT_EQ(d0, foveate(map, ray, f2, h).d0.d0_m) << n << " points";
        EXPECT_GT(d0, 0) << n;
      }
  }
  // An empty fovea cone: the gaze hit, else the map's centroid; an empty map without a hit: 0.
  const Cloud aside = {Point{3, 0, 1}, Point{-3, 0, 1}, Point{0, 3, 1}};
  EXPECT_EQ(frame_d0_m(aside, rays[2], &hit), hit.norm());
  EXPECT_EQ(frame_d0_m(aside, rays[2], nullptr), reference::frame_d0_m(aside, rays[2], nullptr));
  EXPECT_NEAR(frame_d0_m(aside, rays[2], nullptr), std::hypot(1.0, 1.0), 1e-6);
  EXPECT_EQ(frame_d0_m(Cloud{}, rays[2], nullptr), 0.0);
  // The map's position sum known beforehand (a static map's, taken at load) gives the same bits.
  const Eigen::Vector3d aside_sum = cloud_position_sum(aside);
  EXPECT_EQ(frame_d0_m(aside, rays[2], nullptr, &aside_sum), frame_d0_m(aside, rays[2], nullptr));
}

TEST(Reuse, FrameD0OnOffice1IsTheOldOne) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud map = load_cloud(path);
  for (double deg : {0.0, 3.0, 20.0}) {
    const GazeRay ray{Eigen::Vector3d::Zero(), rotated(Eigen::Vector3d(0.1, 0.05, 1.0), deg)};
    const double d0 = frame_d0_m(map, ray, nullptr);
    EXPECT_EQ(d0, reference::frame_d0_m(map, ray, nullptr)) << deg << "°";
    EXPECT_GT(d0, 0.3) << deg << "°";
  }
}

}  // namespace
}  // namespace fovea::rate
