// The multi-resolution map and its selection by cone (issue 20) against the exact path
// (partition + voxel centroids) on a real Kinect cloud, incremental updates against a build from
// scratch, and a map kilometres from the map frame's origin.
#include "fovea/common/lod_map.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <random>
#include <tuple>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/cloud_tiles.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/metrics.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"

namespace fovea {
namespace {

Profile profile(const std::string& name) {
  return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml");
}

Cloud sorted(Cloud c) {
  std::sort(c.begin(), c.end(), [](const Point& a, const Point& b) {
    return std::tie(a.x, a.y, a.z, a.r, a.g, a.b) < std::tie(b.x, b.y, b.z, b.r, b.g, b.b);
  });
  return c;
}

const std::vector<GazeRay>& gazes() {
  static const std::vector<GazeRay> g = {
      {Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)},
      {Eigen::Vector3d::Zero(), Eigen::Vector3d(-0.35, 0.2, 1.0)},
      {Eigen::Vector3d(0.4, -0.2, -0.5), Eigen::Vector3d(0.2, 0.3, 1.0)},
      {Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(0.0, 0.0, 1.0)},  // eye inside the room
  };
  return g;
}

/// Compares one frame of the selection with the exact path's: the same d0 and voxel sizes, the
/// same partition (points per region), the fovea's points themselves, and per sampled region the
/// output count within `count_tol` and D1 PSNR against the exact output above `min_d1_db`.
void expect_like_exact(const FoveatedFrame& exact, const FoveatedFrame& lod, double count_tol, double min_d1_db,
                       const std::string& what) {
  SCOPED_TRACE(what);
  EXPECT_EQ(exact.d0.source, lod.d0.source);
  EXPECT_NEAR(exact.d0.d0_m, lod.d0.d0_m, 1e-6 * exact.d0.d0_m);
  ASSERT_EQ(exact.regions.size(), lod.regions.size());
  for (std::size_t k = 0; k < exact.regions.size(); ++k) {
    const FoveatedRegion& e = exact.regions[k];
    const FoveatedRegion& l = lod.regions[k];
    SCOPED_TRACE(e.spec->name);
    EXPECT_NEAR(e.voxel_size_m, l.voxel_size_m, 1e-6 * e.voxel_size_m);
    EXPECT_EQ(e.points_in, l.points_in);
    if (e.voxel_size_m == 0) {
      EXPECT_EQ(sorted(e.points), sorted(l.points));
      continue;
    }
    if (e.points.empty()) {
      EXPECT_TRUE(l.points.empty());
      continue;
    }
    const double n_e = static_cast<double>(e.points.size()), n_l = static_cast<double>(l.points.size());
    // Small regions (a few hundred voxels at their edges) vary more.
    EXPECT_NEAR(n_l / n_e, 1.0, n_e >= 1000 ? count_tol : 2 * count_tol) << "exact " << n_e << " lod " << n_l;
    // No voxel coarser than Eq. 12: lod's points are at most one voxel from the exact ones.
    if (e.points.size() >= 20) {
      EXPECT_GT(psnr_d1(e.points, l.points).psnr_db, min_d1_db);
    }
  }
}

/// Compares a frame selected with a tiny node_fraction with the exact path's: the same points in
/// unsampled regions, and in sampled ones the same voxels, one centroid each, matched by voxel
/// within 10 µm (sums in fixed point vs float) and colours within rounding.
void expect_same_voxels(const FoveatedFrame& e, const FoveatedFrame& l) {
  ASSERT_EQ(e.regions.size(), l.regions.size());
  for (std::size_t k = 0; k < e.regions.size(); ++k) {
    SCOPED_TRACE(e.regions[k].spec->name);
    EXPECT_EQ(e.regions[k].points_in, l.regions[k].points_in);
    const Cloud a = sorted(e.regions[k].points), b = sorted(l.regions[k].points);
    ASSERT_EQ(a.size(), b.size());
    if (e.regions[k].voxel_size_m == 0) {
      EXPECT_EQ(a, b);
      continue;
    }
    std::map<std::tuple<long, long, long>, Point> by_voxel;
    const double inv = 1.0 / e.regions[k].voxel_size_m;
    auto key = [&](const Point& q) {
      return std::tuple<long, long, long>{std::lround(std::floor(q.x * inv)), std::lround(std::floor(q.y * inv)),
                                          std::lround(std::floor(q.z * inv))};
    };
    for (const Point& q : a) by_voxel[key(q)] = q;
    std::size_t unmatched = 0;
    double worst = 0;
    for (const Point& q : b) {
      auto it = by_voxel.find(key(q));
      if (it == by_voxel.end()) {
        ++unmatched;
        continue;
      }
      worst = std::max(worst, static_cast<double>((Eigen::Vector3f(q.x, q.y, q.z) - Eigen::Vector3f(it->second.x, it->second.y, it->second.z)).norm()));
      EXPECT_LE(std::abs(q.r - it->second.r) + std::abs(q.g - it->second.g) + std::abs(q.b - it->second.b), 3);
    }
    EXPECT_EQ(unmatched, 0u);
    EXPECT_LT(worst, 1e-5);
  }
}

TEST(LodMap, BuildHoldsEveryPointAndExactCentroids) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  EXPECT_EQ(map.size(), cloud.size());
  EXPECT_EQ(map.points().size(), cloud.size());
  EXPECT_EQ(sorted(map.points()), sorted(cloud));
  // The roots hold every point; a level holds those below its nodes (leaves above keep the rest).
  std::size_t prev = cloud.size();
  for (int l = map.root_level(); l >= 0; --l) {
    std::size_t total = 0;
    for (const LodNodeView& n : map.nodes(l)) total += n.count;
    if (l == map.root_level()) {
      EXPECT_EQ(total, cloud.size());
    }
    EXPECT_LE(total, prev) << "level " << l;
    prev = total;
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const Point& p : cloud) mean += Eigen::Vector3d(p.x, p.y, p.z);
  mean /= static_cast<double>(cloud.size());
  EXPECT_LT((map.centroid() - mean).norm(), 1e-6);
  // Memory: nodes bounded by points·(levels), and what it holds per point stated in the header.
  const LodMemory m = map.memory();
  EXPECT_LE(m.nodes, cloud.size() * static_cast<std::size_t>(map.root_level() + 1));
  EXPECT_LT(static_cast<double>(m.bytes) / static_cast<double>(cloud.size()), 160.0);
}

TEST(LodMap, SelectionMatchesTheExactPathOnOffice1) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  LodSelector lod;
  Foveator exact;
  for (const char* name : {"F0", "F1", "F2", "F3", "FREF"}) {
    const Profile p = profile(name);
    for (std::size_t g = 0; g < gazes().size(); ++g) {
      const FoveatedFrame& e = exact.run(cloud, gazes()[g], p);
      const FoveatedFrame& l = lod.run(map, gazes()[g], p);
      EXPECT_EQ(e.points_in, l.points_in);
      expect_like_exact(e, l, 0.10, 40.0, std::string(name) + " gaze " + std::to_string(g));
      EXPECT_NEAR(static_cast<double>(l.points_out()) / static_cast<double>(e.points_out()), 1.0, 0.10);
    }
  }
}

TEST(LodMap, FinerNodesFollowTheExactCentroidsCloser) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  const Profile p = profile("F2");
  Foveator exact;
  const FoveatedFrame& e = exact.run(cloud, gazes()[0], p);
  auto d1 = [&](double fraction) {
    LodSelector s(LodSelectConfig{fraction});
    const FoveatedFrame& f = s.run(map, gazes()[0], p);
    return psnr_d1(e.regions.back().points, f.regions.back().points).psnr_db;
  };
  EXPECT_GT(d1(0.25), d1(1.0));
}

TEST(LodMap, NodesInOneVoxelGiveTheExactFrame) {
  // A node taken whole only when all its points fall into one voxel of the region's grid (a tiny
  // node_fraction): the sums are then the voxel's share exactly, so the frame is the exact path's:
  // the same voxels (counts per region), each centroid within float rounding, on a map whose
  // points are read from their runs (built) and from the leaves' lists (updated).
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap built;
  built.build(cloud);
  ASSERT_TRUE(built.ranges());
  LodMap updated;
  std::vector<KeyedPoint> keyed;
  for (std::size_t i = 0; i < cloud.size(); ++i) keyed.push_back({i, cloud[i]});
  updated.apply({}, keyed);
  ASSERT_FALSE(updated.ranges());
  LodMap compacted = updated;  // runs of points again
  compacted.compact();
  ASSERT_TRUE(compacted.ranges());
  const Profile p = profile("F2");
  Foveator exact;
  const FoveatedFrame& e = exact.run(cloud, gazes()[0], p);
  for (const LodMap* map : {&built, &updated, &compacted}) {
    SCOPED_TRACE(map == &built ? "built" : map == &updated ? "updated" : "compacted");
    LodSelector s(LodSelectConfig{1e-6});
    const FoveatedFrame& l = s.run(*map, gazes()[0], p);
    EXPECT_LT(s.stats().points_read, cloud.size() * 9 / 10);  // nodes inside a voxel were not read point by point
    EXPECT_GT(s.stats().nodes_used, 1000u);
    expect_same_voxels(e, l);
  }
}

/// `d` turned by `yaw` degrees about y and `pitch` about x.
Eigen::Vector3d turned(const Eigen::Vector3d& d, double yaw, double pitch) {
  const double a = yaw * std::numbers::pi / 180, b = pitch * std::numbers::pi / 180;
  const Eigen::Vector3d y(d.x() * std::cos(a) + d.z() * std::sin(a), d.y(), -d.x() * std::sin(a) + d.z() * std::cos(a));
  return {y.x(), y.y() * std::cos(b) - y.z() * std::sin(b), y.y() * std::sin(b) + y.z() * std::cos(b)};
}

/// What the exact path is given for a frame with keep cones: the points partition() puts in the
/// first region of {inside_deg, 180°} around each cone's ray, cone after cone.
Cloud kept_by_partition(const Cloud& cloud, std::span<const KeepCone> keep) {
  Cloud out = cloud;
  for (const KeepCone& k : keep) {
    const double bounds[2] = {k.inside_deg, 180.0};
    out = partition(out, k.ray, bounds).regions[0];
  }
  return out;
}

/// `p` cut to regions 0..k−1, the last extended to 180° (region reuse's rebuilt part).
Profile cut(Profile p, std::size_t k) {
  p.regions.resize(k);
  p.regions.back().outer_deg = 180;
  return p;
}

/// Region reuse's keep cones for rebuilding F2's regions 0..k−1 around gazes()[0] while regions
/// k.. stay, each held since an earlier gaze (turned by a few tenths of a degree to two degrees,
/// one from a moved head): cone j is anchor j's gaze with region j−1's outer edge.
std::vector<KeepCone> reuse_cones(const Profile& f2, std::size_t k) {
  const GazeRay g = gazes()[0];
  const GazeRay anchors[5] = {g,
                              {g.eye, turned(g.direction, 0.4, 0.1)},
                              {g.eye, turned(g.direction, -0.7, 0.5)},
                              {g.eye + Eigen::Vector3d(0.03, 0.01, 0), turned(g.direction, 1.2, -0.6)},
                              {g.eye, turned(g.direction, -2.0, 1.5)}};
  std::vector<KeepCone> cones;
  for (std::size_t j = k; j < f2.regions.size(); ++j) cones.push_back({anchors[j], f2.regions[j - 1].outer_deg});
  return cones;
}

TEST(LodMap, KeepConesSelectTheExactFrameOfTheKeptPoints) {
  // Region reuse's rebuilt part (regions 0..k−1, the last to 180°) selected from the whole map
  // inside the reused regions' keep cones equals the exact path on the kept points: with a tiny
  // node_fraction the same points and voxels, with the default as close as lod always is; and it
  // reads far less than the map.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  const Profile f2 = profile("F2");
  const GazeRay g = gazes()[0];
  Foveator exact;
  LodSelector fine(LodSelectConfig{1e-6}), lod;
  // Reuse's cones nest (the inner ones within the outer ones, its thresholds); two that do not
  // (a lens between gazes 8° apart, one from a moved head) test that a point must be in both.
  struct Case {
    std::string what;
    std::size_t k;
    std::vector<KeepCone> cones;
  };
  const std::vector<Case> cases = {
      {"reuse from region 1", 1, reuse_cones(f2, 1)},
      {"reuse from region 2", 2, reuse_cones(f2, 2)},
      {"reuse from region 4", 4, reuse_cones(f2, 4)},
      {"lens", 2, {{{g.eye, turned(g.direction, 4, 0)}, 8.0}, {{g.eye + Eigen::Vector3d(0.05, 0, 0), turned(g.direction, -4, 1)}, 9.0}}}};
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    const std::vector<KeepCone>& cones = c.cones;
    const Profile p = cut(f2, c.k);
    const Cloud kept = kept_by_partition(cloud, cones);
    ASSERT_GT(kept.size(), 1000u);
    ASSERT_LT(kept.size(), cloud.size());
    if (c.what == "lens") {  // both cones cut
      EXPECT_LT(kept.size() * 10, kept_by_partition(cloud, std::span(cones).first(1)).size() * 9);
      EXPECT_LT(kept.size() * 10, kept_by_partition(cloud, std::span(cones).last(1)).size() * 9);
    }
    const FoveatedFrame& e = exact.run(kept, g, p);
    const FoveatedFrame& f = fine.run(map, g, p, nullptr, cones);
    EXPECT_EQ(f.points_in, kept.size());
    EXPECT_EQ(f.d0.source, e.d0.source);
    EXPECT_NEAR(f.d0.d0_m, e.d0.d0_m, 1e-6 * e.d0.d0_m);
    expect_same_voxels(e, f);
    if (kept.size() < cloud.size() / 4) {  // the cones' nodes alone are read
      EXPECT_LT(fine.stats().points_read, cloud.size() / 2);
    }
    const FoveatedFrame& l = lod.run(map, g, p, nullptr, cones);
    EXPECT_EQ(l.points_in, kept.size());
    expect_like_exact(e, l, 0.10, 40.0, "node_fraction 0.5");
  }
  // Keep cones that hold no point: an empty frame, d0 from the gaze hit, else none.
  const std::vector<KeepCone> away = {{{Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, -1)}, 10.0}};
  const Eigen::Vector3d hit(0, 0, 2);
  const FoveatedFrame& h = lod.run(map, g, f2, &hit, away);
  EXPECT_EQ(h.points_in, 0u);
  EXPECT_EQ(h.points_out(), 0u);
  EXPECT_EQ(h.d0.source, D0Source::gaze_hit);
  EXPECT_EQ(lod.run(map, g, f2, nullptr, away).d0.source, D0Source::none);
}

TEST(LodMap, D0AloneIsTheSelectionsD0) {
  // LodSelector::d0() (region reuse decides with it before selecting) is the d0 of the frame run()
  // selects for the same ray, bit for bit: from the 5° cone, from the gaze hit or the map's
  // centroid when that cone is empty, and from the kept points with keep cones; and the exact
  // path's d0 to a micrometre.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  const Profile f2 = profile("F2");
  LodSelector lod;
  Foveator exact;
  std::vector<GazeRay> rays = gazes();
  rays.push_back({Eigen::Vector3d::Zero(), Eigen::Vector3d(0, 0, -1)});  // away from the room: the 5° cone is empty
  const Eigen::Vector3d hit(0.3, 0.1, 2.5);
  std::size_t sources[4] = {};
  for (std::size_t r = 0; r < rays.size(); ++r) {
    SCOPED_TRACE("ray " + std::to_string(r));
    for (const Eigen::Vector3d* h : {static_cast<const Eigen::Vector3d*>(nullptr), &hit}) {
      const D0 d = LodSelector::d0(map, rays[r], h);
      const D0 full = lod.run(map, rays[r], f2, h).d0;
      EXPECT_EQ(d.d0_m, full.d0_m);
      EXPECT_EQ(d.source, full.source);
      const D0 e = exact.run(cloud, rays[r], f2, h).d0;
      EXPECT_EQ(d.source, e.source);
      EXPECT_NEAR(d.d0_m, e.d0_m, 1e-6 * e.d0_m);
      ++sources[static_cast<int>(d.source)];
    }
  }
  EXPECT_GT(sources[static_cast<int>(D0Source::fovea_centroid)], 0u);
  EXPECT_EQ(sources[static_cast<int>(D0Source::gaze_hit)], 1u);
  EXPECT_EQ(sources[static_cast<int>(D0Source::cloud_centroid)], 1u);
  // With keep cones: the kept points' d0, also when their 5° cone is empty (their centroid).
  const std::vector<KeepCone> cones = reuse_cones(f2, 1);
  const Profile p = cut(f2, 1);
  for (const GazeRay& ray : {gazes()[0], rays.back()}) {
    const D0 d = LodSelector::d0(map, ray, nullptr, cones);
    const D0 full = lod.run(map, ray, p, nullptr, cones).d0;
    EXPECT_EQ(d.d0_m, full.d0_m);
    EXPECT_EQ(d.source, full.source);
    const D0 e = exact.run(kept_by_partition(cloud, cones), ray, p).d0;
    EXPECT_EQ(d.source, e.source);
    EXPECT_NEAR(d.d0_m, e.d0_m, 1e-6 * e.d0_m);
  }
}

TEST(LodMap, BadKeepConesAreRefused) {
  LodMap map;
  map.build(Cloud{{0.f, 0.f, 1.f, 1, 2, 3, 255}});
  const Profile f2 = profile("F2");
  LodSelector s;
  auto error_of = [&](std::vector<KeepCone> keep) -> std::string {
    try {
      s.run(map, gazes()[0], f2, nullptr, keep);
    } catch (const std::invalid_argument& e) {
      EXPECT_THROW(LodSelector::d0(map, gazes()[0], nullptr, keep), std::invalid_argument);
      return e.what();
    }
    return "";
  };
  const GazeRay g = gazes()[0];
  EXPECT_NE(error_of({{g, 5.0}, {g, 0.0}}).find("keep cone 1: inside_deg must be in (0, 180]"), std::string::npos);
  EXPECT_NE(error_of({{g, -3.0}}).find("keep cone 0"), std::string::npos);
  EXPECT_NE(error_of({{g, 181.0}}).find("keep cone 0"), std::string::npos);
  EXPECT_NE(error_of({{g, std::nan("")}}).find("keep cone 0"), std::string::npos);
  EXPECT_NE(error_of({{{g.eye, Eigen::Vector3d::Zero()}, 5.0}}).find("keep cone 0: its eye is not finite or its direction zero"), std::string::npos);
  EXPECT_NE(error_of(std::vector<KeepCone>(33, {g, 10.0})).find("more than 32 keep cones"), std::string::npos);
  // 180° keeps everything in front of the eye: the one point.
  const std::vector<KeepCone> all = {{g, 180.0}};
  EXPECT_EQ(s.run(map, g, f2, nullptr, all).points_in, 1u);
}

TEST(LodMap, IncrementalUpdatesEqualABuildFromScratch) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMapConfig cfg;
  cfg.anchor = Eigen::Vector3d(0.3, -0.2, 2.0);
  // Live map: keys unique for the map's lifetime. Start with every other point, then in batches
  // remove some, move some (same key, new position and colour) and add the rest.
  std::vector<KeyedPoint> live;
  for (std::size_t i = 0; i < cloud.size(); i += 2) live.push_back({i, cloud[i]});
  LodMap inc(cfg);
  inc.apply({}, live);
  std::mt19937 rng(7);
  std::map<std::uint64_t, Point> truth;
  for (const KeyedPoint& k : live) truth[k.key] = k.point;
  for (int batch = 0; batch < 6; ++batch) {
    std::vector<std::uint64_t> removed;
    std::vector<KeyedPoint> upserted;
    std::uniform_int_distribution<std::size_t> pick(0, cloud.size() - 1);
    for (int i = 0; i < 3000; ++i) {
      const std::uint64_t key = pick(rng);
      if (std::find(removed.begin(), removed.end(), key) != removed.end()) continue;
      if (std::any_of(upserted.begin(), upserted.end(), [&](const KeyedPoint& k) { return k.key == key; })) continue;
      if (i % 3 == 0) {
        removed.push_back(key);  // unknown keys are ignored
        truth.erase(key);
      } else {
        Point p = cloud[key];
        p.x += 0.01f * static_cast<float>(i % 7), p.z -= 0.02f, p.r = static_cast<std::uint8_t>(i);
        upserted.push_back({key, p});
        truth[key] = p;
      }
    }
    if (batch == 5)  // the last batch adds every remaining odd point
      for (std::size_t i = 1; i < cloud.size(); i += 2)
        if (!truth.count(i) && std::find(removed.begin(), removed.end(), i) == removed.end()) {
          upserted.push_back({i, cloud[i]});
          truth[i] = cloud[i];
        }
    inc.apply(removed, upserted);
    if (batch == 2) {  // laid out again mid-way: later updates start from the compacted layout
      const Cloud before = sorted(inc.points());
      const std::vector<LodNodeView> level3 = inc.nodes(3);
      inc.compact();
      ASSERT_TRUE(inc.ranges());
      EXPECT_EQ(sorted(inc.points()), before);
      EXPECT_EQ(inc.nodes(3), level3);
    }
  }
  std::vector<KeyedPoint> final_points;
  for (const auto& [k, p] : truth) final_points.push_back({k, p});
  LodMap scratch(cfg);
  scratch.build(final_points);
  ASSERT_EQ(inc.size(), scratch.size());
  for (int l = 0; l <= inc.root_level(); ++l) EXPECT_EQ(inc.nodes(l), scratch.nodes(l)) << "level " << l;
  EXPECT_EQ(sorted(inc.points()), sorted(scratch.points()));
  // The selections agree: the unsampled regions as sets (the order of points within a leaf is the
  // order they came in), the sampled ones within the selection's tolerance (the updated map's
  // nodes have no runs, so it walks down to their points; the built one reads its cell arrays).
  LodSelector a, b;
  const Profile p = profile("F3");
  const FoveatedFrame fa = a.run(inc, gazes()[1], p);
  EXPECT_EQ(a.stats().cells_used, 0u);
  const FoveatedFrame& fb = b.run(scratch, gazes()[1], p);
  EXPECT_GT(b.stats().cells_used, 0u);
  for (std::size_t k = 0; k < fa.regions.size(); ++k) {
    EXPECT_EQ(fa.regions[k].points_in, fb.regions[k].points_in);
    if (fa.regions[k].voxel_size_m == 0) {
      EXPECT_EQ(sorted(fa.regions[k].points), sorted(fb.regions[k].points));
    } else if (fb.regions[k].points.size() >= 1000) {
      EXPECT_NEAR(static_cast<double>(fa.regions[k].points.size()) / static_cast<double>(fb.regions[k].points.size()), 1.0, 0.05);
      EXPECT_GT(psnr_d1(fb.regions[k].points, fa.regions[k].points).psnr_db, 50.0);
    }
  }
  // Compacted, it holds runs of points again and selects the same frame (as a set) with them.
  LodMap packed = inc;
  ASSERT_FALSE(packed.ranges());
  packed.compact();
  ASSERT_TRUE(packed.ranges());
  for (int l = 0; l <= packed.root_level(); ++l) EXPECT_EQ(packed.nodes(l), scratch.nodes(l)) << "level " << l;
  EXPECT_EQ(packed.memory().nodes, scratch.memory().nodes);
  LodSelector c;
  const FoveatedFrame& fc = c.run(packed, gazes()[1], p);
  for (std::size_t k = 0; k < fa.regions.size(); ++k) {
    EXPECT_EQ(fc.regions[k].points_in, fb.regions[k].points_in);
    EXPECT_EQ(sorted(fc.regions[k].points), sorted(fb.regions[k].points));
  }
  // Removing everything leaves an empty structure.
  std::vector<std::uint64_t> all;
  for (const auto& [k, pt] : truth) all.push_back(k);
  inc.apply(all, {});
  EXPECT_EQ(inc.size(), 0u);
  EXPECT_TRUE(inc.roots().empty());
  EXPECT_EQ(inc.memory().nodes, 0u);
}

/// Every part of every region is a run of `region.points` that equals the map's slots it names,
/// by offset and disjoint, of at least `min_points`; sampled regions have none. Returns the points
/// in parts.
std::size_t expect_parts_are_runs(const LodMap& map, const FoveatedFrame& f, std::uint32_t min_points, const std::string& what) {
  SCOPED_TRACE(what);
  EXPECT_EQ(f.layout_id, map.layout_id());
  std::size_t in_parts = 0;
  for (const FoveatedRegion& r : f.regions) {
    if (r.voxel_size_m > 0) {
      EXPECT_TRUE(r.parts.empty()) << r.spec->name << ": a sampled region has no parts";
      continue;
    }
    std::size_t end = 0;
    for (const RegionPart& q : r.parts) {
      EXPECT_GE(q.offset, end) << r.spec->name << ": parts by offset, disjoint";
      EXPECT_GE(q.count, min_points);
      if (std::size_t{q.offset} + q.count > r.points.size() || std::size_t{q.slot} + q.count > map.size()) {
        ADD_FAILURE() << r.spec->name << ": a part beyond the region's points or the map's slots";
        return 0;
      }
      for (std::uint32_t i = 0; i < q.count; ++i)
        if (!(r.points[q.offset + i] == map.point(q.slot + i))) {
          ADD_FAILURE() << r.spec->name << ": part at " << q.offset << ", point " << i << " is not its slot's";
          return 0;
        }
      end = q.offset + q.count;
      in_parts += q.count;
    }
  }
  return in_parts;
}

TEST(LodMap, PartsAreTheMapsNodeRunsNamedByItsLayout) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  ASSERT_NE(map.layout_id(), 0u);
  LodSelectConfig small;
  small.part_min_points = 256;
  LodSelectConfig none;
  none.part_min_points = 0;
  LodSelector parts, few(small), without(none);
  for (const char* name : {"F2", "F3", "FREF"}) {
    const Profile p = profile(name);
    for (std::size_t g = 0; g < gazes().size(); ++g) {
      const std::string what = std::string(name) + " gaze " + std::to_string(g);
      const FoveatedFrame& a = parts.run(map, gazes()[g], p);
      const std::size_t in_parts = expect_parts_are_runs(map, a, LodSelectConfig{}.part_min_points, what);
      const FoveatedFrame& b = few.run(map, gazes()[g], p);
      EXPECT_GE(expect_parts_are_runs(map, b, 256, what + ", 256"), in_parts) << "smaller parts cover at least as much";
      const FoveatedFrame& c = without.run(map, gazes()[g], p);
      for (std::size_t k = 0; k < a.regions.size(); ++k) {
        EXPECT_TRUE(c.regions[k].parts.empty());
        EXPECT_EQ(c.regions[k].points, a.regions[k].points) << what << ": parts do not change the frame";
      }
      if (std::string(name) == "F2" && g == 0) {
        // A good share of this frame's fovea is whole nodes of 256 points or more: what a server
        // can encode once.
        std::size_t small_parts = 0;
        for (const RegionPart& q : b.regions[0].parts) small_parts += q.count;
        EXPECT_GT(small_parts, b.regions[0].points.size() / 3) << b.regions[0].points.size() << " fovea points";
      }
    }
  }
  // The stamp: a copy and apply() keep it (the runs that stand still hold their points), a build
  // and a compact() that lays the map out anew give a new one, unique in the process.
  const std::uint64_t id = map.layout_id();
  LodMap copy = map;
  EXPECT_EQ(copy.layout_id(), id);
  copy.compact();  // already laid out: a no-op
  EXPECT_EQ(copy.layout_id(), id);
  std::vector<KeyedPoint> moved;
  for (std::uint64_t k = 0; k < cloud.size(); k += 97) {
    Point q = cloud[k];
    q.x += 0.05f;
    moved.push_back({k, q});
  }
  const std::vector<std::uint64_t> removed = {1, 2, 3};
  copy.apply(removed, moved);
  EXPECT_EQ(copy.layout_id(), id);
  const FoveatedFrame& u = parts.run(copy, gazes()[0], profile("F2"));
  expect_parts_are_runs(copy, u, LodSelectConfig{}.part_min_points, "updated copy");  // the runs left are the original slots
  copy.compact();
  EXPECT_NE(copy.layout_id(), id);
  expect_parts_are_runs(copy, parts.run(copy, gazes()[0], profile("F2")), LodSelectConfig{}.part_min_points, "compacted copy");
  LodMap again;
  again.build(cloud);
  EXPECT_NE(again.layout_id(), id);
  EXPECT_NE(again.layout_id(), copy.layout_id());
  EXPECT_EQ(LodMap().layout_id(), 0u);
}

TEST(LodMap, KilometresFromTheOriginKeepTheFoveasMillimetres) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud near = load_cloud(path);
  const Eigen::Vector3d offset(2500.0, 40.0, -1800.0);  // a site 3 km from the map frame's origin
  Cloud far;
  for (Point p : near) {
    p.x = static_cast<float>(p.x + offset.x()), p.y = static_cast<float>(p.y + offset.y()),
    p.z = static_cast<float>(p.z + offset.z());
    far.push_back(p);
  }
  LodMap map;
  map.build(far);
  EXPECT_LT((map.anchor() - offset).norm(), 5.0);
  const Profile p = profile("F2");
  GazeRay ray = gazes()[0];
  ray.eye += offset;
  Foveator exact;
  LodSelector lod;
  const FoveatedFrame& e = exact.run(far, ray, p);
  const FoveatedFrame& l = lod.run(map, ray, p);
  expect_like_exact(e, l, 0.10, 40.0, "3 km");
  // The same frame at the origin: d0 and the partition do not move with the site.
  LodMap near_map;
  near_map.build(near);
  LodSelector lod_near;
  const FoveatedFrame& n = lod_near.run(near_map, gazes()[0], p);
  EXPECT_NEAR(n.d0.d0_m, l.d0.d0_m, 1e-3);
  for (std::size_t k = 0; k < n.regions.size(); ++k)
    EXPECT_NEAR(static_cast<double>(n.regions[k].points_in), static_cast<double>(l.regions[k].points_in),
                1e-3 * static_cast<double>(near.size()));
  // The codec quantises on a grid anchored at the origin: 3 km away the fovea still decodes within
  // 1 mm (its 1 mm step / 2 plus the float spacing of 0.25 mm there).
  const Cloud& fovea = l.regions[0].points;
  ASSERT_GT(fovea.size(), 1000u);
  const auto codec = codec::make_codec(p.codec, "F2");
  const std::vector<std::uint8_t> bytes = codec::encode(*codec, fovea);
  const codec::DecodeResult d = codec::decode(bytes, codec::DecodeLimits{});
  ASSERT_TRUE(d.ok) << d.error;
  ASSERT_EQ(d.points.size(), fovea.size());
  const Cloud a = sorted(fovea), b = sorted(d.points);
  double worst = 0;
  for (const Point& q : b) {
    // nearest source point (sorted by x: search a window)
    auto it = std::lower_bound(a.begin(), a.end(), q.x - 0.002f, [](const Point& s, float x) { return s.x < x; });
    double best = 1e9;
    for (; it != a.end() && it->x <= q.x + 0.002f; ++it)
      best = std::min(best, Eigen::Vector3d(it->x - q.x, it->y - q.y, it->z - q.z).norm());
    worst = std::max(worst, best);
  }
  EXPECT_LT(worst, 1e-3);
}

TEST(LodMap, BadInputIsRefusedWithAClearError) {
  LodMapConfig cfg;
  cfg.anchor = Eigen::Vector3d::Zero();
  LodMap map(cfg);
  const std::vector<KeyedPoint> far = {{1, Point{200000.f, 0.f, 0.f}}};
  try {
    map.apply({}, far);
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("131 km from the anchor"), std::string::npos) << e.what();
  }
  EXPECT_EQ(map.size(), 0u);
  const std::vector<KeyedPoint> twice = {{5, Point{0.f, 0.f, 1.f}}, {5, Point{0.f, 1.f, 1.f}}};
  EXPECT_THROW(map.build(twice), std::invalid_argument);
  EXPECT_THROW(LodMap(LodMapConfig{0.0, 12}), std::invalid_argument);
  EXPECT_THROW(LodMap(LodMapConfig{0.002, 12, 0}), std::invalid_argument);
  EXPECT_THROW(LodSelector(LodSelectConfig{0.0}), std::invalid_argument);
  LodSelectConfig no_chunks;
  no_chunks.chunks = 0;
  EXPECT_THROW(LodSelector{no_chunks}, std::invalid_argument);
  no_chunks.chunks = 1025;
  EXPECT_THROW(LodSelector{no_chunks}, std::invalid_argument);
  // An empty map selects nothing, whatever the profile.
  LodMap empty;
  LodSelector s;
  const FoveatedFrame& f = s.run(empty, gazes()[0], profile("F2"));
  EXPECT_EQ(f.points_out(), 0u);
  EXPECT_EQ(f.d0.source, D0Source::none);
}

TEST(LodMap, ParallelSelectionIsTheSameFrameWhateverTheThreads) {
  // The walk cut into chunks (the default 16) gives the same frame, bit for bit, on the calling
  // thread, on 2 and 4 threads and with its tasks run in reverse order; against one serial walk
  // (chunks 1) it has the same voxels in the same order with the same counts and colours, and
  // positions within float rounding (a voxel two chunks add to sums its shares in another order).
  // On a built map (runs of points) and one made by apply() (leaf lists), F0-FREF, four gazes.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap built;
  built.build(cloud);
  LodMap updated;
  std::vector<KeyedPoint> keyed;
  for (std::size_t i = 0; i < cloud.size(); ++i) keyed.push_back({i, cloud[i]});
  updated.apply({}, keyed);
  WorkerPool one(1), three(3);
  const ParallelFor reversed = [](std::size_t n, const ParallelBody& body) {
    for (std::size_t i = n; i-- > 0;) body(i);
  };
  LodSelectConfig walk;
  walk.chunks = 1;
  LodSelector serial_walk(walk), chunked;
  LodSelector on2(LodSelectConfig{}, one.executor()), on4(LodSelectConfig{}, three.executor()), backwards(LodSelectConfig{}, reversed);
  Foveator exact;
  std::size_t moved = 0, voxels = 0, merged = 0;
  for (const LodMap* map : {&built, &updated}) {
    for (const char* name : {"F0", "F1", "F2", "F3", "FREF"}) {
      const Profile p = profile(name);
      for (std::size_t g = 0; g < gazes().size(); ++g) {
        const std::string what = std::string(map == &built ? "built " : "updated ") + name + " gaze " + std::to_string(g);
        SCOPED_TRACE(what);
        const FoveatedFrame w = serial_walk.run(*map, gazes()[g], p);
        const FoveatedFrame c = chunked.run(*map, gazes()[g], p);
        const LodSelectStats stats = chunked.stats();
        merged += stats.voxels_merged;
        EXPECT_EQ(serial_walk.stats().voxels_merged, 0u);
        for (LodSelector* s : {&on2, &on4, &backwards}) {
          const FoveatedFrame& o = s->run(*map, gazes()[g], p);
          EXPECT_EQ(o.d0.d0_m, c.d0.d0_m);
          ASSERT_EQ(o.regions.size(), c.regions.size());
          for (std::size_t k = 0; k < c.regions.size(); ++k) {
            EXPECT_EQ(o.regions[k].points_in, c.regions[k].points_in);
            EXPECT_EQ(o.regions[k].points, c.regions[k].points) << c.regions[k].spec->name;  // bit for bit, in order
          }
          EXPECT_EQ(s->stats().nodes_used, stats.nodes_used);
          EXPECT_EQ(s->stats().points_read, stats.points_read);
          EXPECT_EQ(s->stats().voxels_merged, stats.voxels_merged);
        }
        EXPECT_EQ(w.d0.d0_m, c.d0.d0_m);
        EXPECT_EQ(serial_walk.stats().nodes_used, stats.nodes_used);
        ASSERT_EQ(w.regions.size(), c.regions.size());
        for (std::size_t k = 0; k < w.regions.size(); ++k) {
          const Cloud& a = w.regions[k].points;
          const Cloud& b = c.regions[k].points;
          EXPECT_EQ(w.regions[k].points_in, c.regions[k].points_in);
          ASSERT_EQ(a.size(), b.size()) << w.regions[k].spec->name;
          for (std::size_t i = 0; i < a.size(); ++i) {
            ASSERT_TRUE(a[i].r == b[i].r && a[i].g == b[i].g && a[i].b == b[i].b) << w.regions[k].spec->name << " point " << i;
            const float d = std::max({std::abs(a[i].x - b[i].x), std::abs(a[i].y - b[i].y), std::abs(a[i].z - b[i].z)});
            ASSERT_LE(d, 2e-6f * std::max({1.f, std::abs(a[i].x), std::abs(a[i].y), std::abs(a[i].z)}))
                << w.regions[k].spec->name << " point " << i;
            moved += d > 0;
          }
          voxels += w.regions[k].voxel_size_m > 0 ? a.size() : 0;
        }
        if (std::string(name) == "F2") {
          const FoveatedFrame& e = exact.run(cloud, gazes()[g], p);
          expect_like_exact(e, on4.run(*map, gazes()[g], p), 0.10, 40.0, what);
        }
      }
    }
  }
  EXPECT_GT(voxels, 100000u);
  EXPECT_GT(merged, 100u);        // the chunks did share voxels
  EXPECT_LT(moved, voxels / 100);  // only voxels on the chunks' seams may differ, by float rounding  // only voxels on the chunks' seams may differ, by float rounding
}

/// The map's fixed-point cell of `p` at a level of edge `edge_m` (as LodMap computes it: offsets
/// from the anchor in 2^-20 m steps, floored to the cell).
std::array<std::int64_t, 3> fixed_cell(const LodMap& map, const Point& p, double edge_m) {
  const auto steps = static_cast<std::int64_t>(std::llround(edge_m * 1048576.0));
  const double d[3] = {p.x - map.anchor().x(), p.y - map.anchor().y(), p.z - map.anchor().z()};
  std::array<std::int64_t, 3> c{};
  for (int a = 0; a < 3; ++a) {
    const std::int64_t f = std::llround(d[a] * 1048576.0);
    c[a] = f >= 0 ? f / steps : -((-f + steps - 1) / steps);
  }
  return c;
}

TEST(LodMap, CellArraysAreThePointsGroupedByCell) {
  // Every built level's cell array equals a brute-force grouping of the map's points into that
  // level's cells: as many cells, each with its points' count, colour sums and centroid (float),
  // its slots all inside it; the finest level built is the finest with at most half as many cells
  // as points; the memory is as stated.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap map;
  map.build(cloud);
  int finest = -1, built = 0;
  std::size_t cells = 0;
  for (int l = 0; l < map.root_level(); ++l) {
    struct Sums {
      std::size_t n = 0;
      std::uint64_t r = 0, g = 0, b = 0;
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    };
    std::map<std::array<std::int64_t, 3>, Sums> truth;
    for (const Point& p : cloud) {
      Sums& t = truth[fixed_cell(map, p, map.edge_m(l))];
      ++t.n, t.r += p.r, t.g += p.g, t.b += p.b;
      t.sum += Eigen::Vector3d(p.x, p.y, p.z);
    }
    const LodLevelCells* lv = map.cells(l);
    if (!lv) {
      EXPECT_EQ(finest, -1) << "level " << l << ": no cells above a level with cells";
      EXPECT_GT(truth.size(), cloud.size() / 2) << "level " << l;
      continue;
    }
    SCOPED_TRACE("level " + std::to_string(l));
    if (finest < 0) finest = l;
    ++built;
    ASSERT_EQ(lv->level, l);
    EXPECT_LE(truth.size(), cloud.size() / 2);
    ASSERT_EQ(lv->size(), truth.size());
    ASSERT_EQ(lv->first.size(), lv->size() + 1);
    EXPECT_EQ(lv->first.front(), 0u);
    EXPECT_EQ(lv->first.back(), cloud.size());
    cells += lv->size();
    std::size_t bad = 0;
    for (std::size_t i = 0; i < lv->size(); ++i) {
      ASSERT_LT(lv->first[i], lv->first[i + 1]);
      const auto key = fixed_cell(map, map.point(lv->first[i]), map.edge_m(l));
      for (std::uint32_t s = lv->first[i]; s < lv->first[i + 1]; ++s) bad += fixed_cell(map, map.point(s), map.edge_m(l)) != key;
      const auto it = truth.find(key);
      ASSERT_NE(it, truth.end());
      const auto& [n, r, g, b, sum] = std::tie(it->second.n, it->second.r, it->second.g, it->second.b, it->second.sum);
      ASSERT_EQ(lv->count(i), n);
      EXPECT_EQ(lv->cells[i].sr, r);
      EXPECT_EQ(lv->cells[i].sg, g);
      EXPECT_EQ(lv->cells[i].sb, b);
      const Eigen::Vector3d c = map.anchor() + Eigen::Vector3d(lv->cells[i].x, lv->cells[i].y, lv->cells[i].z);
      ASSERT_LT((c - sum / static_cast<double>(n)).norm(), 1e-5) << "cell " << i;
    }
    EXPECT_EQ(bad, 0u);
  }
  EXPECT_GE(finest, 1);
  EXPECT_EQ(built, map.root_level() - finest);
  const LodMemory m = map.memory();
  EXPECT_EQ(m.cells, cells);
  EXPECT_EQ(m.cell_bytes, cells * (sizeof(LodCell) + sizeof(std::uint32_t)) + built * sizeof(std::uint32_t));
  EXPECT_LE(m.cell_bytes, cloud.size() * 20);  // docs/LOD.md: at most 28 B a cell, at most 0.7 cells a point here
  // None asked for: none built, and none counted.
  LodMapConfig none;
  none.level_cells_max = 0;
  LodMap bare(none);
  bare.build(cloud);
  for (int l = 0; l <= bare.root_level(); ++l) EXPECT_EQ(bare.cells(l), nullptr);
  EXPECT_EQ(bare.memory().cell_bytes, 0u);
  EXPECT_EQ(bare.memory().bytes + m.cell_bytes + built * sizeof(LodLevelCells), m.bytes);  // memory() counts them
}

/// Calls f(node, level) for every node of the map.
template <class F>
void for_each_node(const LodMap& map, F&& f) {
  auto walk = [&](auto&& self, std::uint32_t i, int l) -> void {
    const LodMap::Node& n = map.node(i);
    f(n, l);
    if (map.is_leaf(n.count, l)) return;
    for (std::uint32_t c : map.children(n))
      if (c != LodMap::kNone) self(self, c, l - 1);
  };
  for (const LodMap::Root& r : map.roots()) walk(walk, r.node, map.root_level());
}

/// Checks that every node with a run holds exactly the cells of each finer built level whose first
/// slot lies in its run: the cell found by binary search starts at its first slot, and the cells up
/// to its end sum to its count and colour sums and average to its centroid. Returns the nodes checked.
std::size_t expect_runs_hold_their_cells(const LodMap& map) {
  std::size_t checked = 0, bad = 0;
  for_each_node(map, [&](const LodMap::Node& n, int level) {
    if (n.first == LodMap::kNone || n.count == 0) return;
    for (int l = 0; l < level; ++l) {
      const LodLevelCells* lv = map.cells(l);
      if (!lv) continue;
      auto j = static_cast<std::size_t>(std::lower_bound(lv->first.begin(), lv->first.end(), n.first) - lv->first.begin());
      if (lv->first[j] != n.first) {
        ++bad;
        continue;
      }
      std::uint64_t count = 0, r = 0, g = 0, b = 0;
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (; lv->first[j] < n.first + n.count; ++j) {
        const LodCell& c = lv->cells[j];
        count += lv->count(j), r += c.sr, g += c.sg, b += c.sb;
        sum += static_cast<double>(lv->count(j)) * Eigen::Vector3d(c.x, c.y, c.z);
      }
      const bool ok = count == n.count && lv->first[j] == n.first + n.count && r == n.sr && g == n.sg && b == n.sb;
      bad += !ok;
      ++checked;
      if (ok && n.count > 0) {  // the cells' centroids average to the node's points' (float rounding)
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (const Point& q : map.range(n)) mean += Eigen::Vector3d(q.x, q.y, q.z);
        bad += (mean / n.count - (map.anchor() + sum / static_cast<double>(count))).norm() > 1e-5;
      }
    }
  });
  EXPECT_EQ(bad, 0u);
  return checked;
}

TEST(LodMap, ANodesRunHoldsExactlyItsCells) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMapConfig cfg;
  cfg.anchor = Eigen::Vector3d(0.3, -0.2, 2.0);  // the same cells for both maps
  LodMap map(cfg);
  map.build(cloud);
  EXPECT_GT(expect_runs_hold_their_cells(map), 50000u);
  // A map made by apply() and compacted: its leaves' points laid out in Morton order too.
  std::vector<KeyedPoint> keyed;
  for (std::size_t i = 0; i < cloud.size(); ++i) keyed.push_back({i, cloud[(i * 7919) % cloud.size()]});
  LodMap updated(cfg);
  updated.apply({}, keyed);
  EXPECT_EQ(updated.cells(map.root_level() - 1), nullptr);  // never laid out: no cells
  updated.compact();
  ASSERT_TRUE(updated.ranges());
  EXPECT_GT(expect_runs_hold_their_cells(updated), 50000u);
  for (int l = 0; l < map.root_level(); ++l) {
    ASSERT_EQ(map.cells(l) == nullptr, updated.cells(l) == nullptr) << "level " << l;
    if (map.cells(l)) {
      EXPECT_EQ(map.cells(l)->size(), updated.cells(l)->size()) << "level " << l;
    }
  }
}

TEST(LodMap, UpdatedNodesFallBackToTheWalkAndTheFrameIsAFreshBuilds) {
  // A built map updated by apply(): the nodes it changed lose their runs and are walked, the others
  // still read their cells; the frame then equals (the unsampled regions as sets, the sampled ones
  // within the selection's tolerance) the frame of a map built at once from the same points, and
  // compacted it is that frame exactly (as sets).
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  std::vector<KeyedPoint> keyed;
  for (std::size_t i = 0; i < cloud.size(); ++i) keyed.push_back({i, cloud[i]});
  LodMap map;
  map.build(keyed);
  std::map<std::uint64_t, Point> truth;
  for (const KeyedPoint& k : keyed) truth[k.key] = k.point;
  std::vector<std::uint64_t> removed;
  std::vector<KeyedPoint> upserted;
  for (std::size_t i = 0; i < cloud.size(); i += 37) {
    if (i % 2 == 0) {
      removed.push_back(i);
      truth.erase(i);
    } else {
      Point p = cloud[i];
      p.x += 0.03f, p.r = 7;
      upserted.push_back({i, p});
      truth[i] = p;
    }
  }
  map.apply(removed, upserted);
  ASSERT_FALSE(map.ranges());
  expect_runs_hold_their_cells(map);  // the nodes that kept their runs still hold their cells
  std::vector<KeyedPoint> now;
  for (const auto& [k, p] : truth) now.push_back({k, p});
  LodMap fresh;
  fresh.build(now);
  Cloud now_cloud;
  for (const KeyedPoint& k : now) now_cloud.push_back(k.point);
  Foveator exact;
  for (const char* name : {"F2", "F3"}) {
    const Profile p = profile(name);
    for (std::size_t g = 0; g < 2; ++g) {
      SCOPED_TRACE(std::string(name) + " gaze " + std::to_string(g));
      LodSelector a, b, c;
      const FoveatedFrame& fu = a.run(map, gazes()[g], p);
      EXPECT_GT(a.stats().cells_used, 1000u);  // the unchanged nodes still read their cells
      const FoveatedFrame& ff = b.run(fresh, gazes()[g], p);
      EXPECT_GT(b.stats().cells_used, a.stats().cells_used);
      ASSERT_EQ(fu.regions.size(), ff.regions.size());
      for (std::size_t k = 0; k < fu.regions.size(); ++k) {
        EXPECT_EQ(fu.regions[k].points_in, ff.regions[k].points_in);
        if (fu.regions[k].voxel_size_m == 0) {
          EXPECT_EQ(sorted(fu.regions[k].points), sorted(ff.regions[k].points));
        } else if (ff.regions[k].points.size() >= 1000) {
          const double ratio = static_cast<double>(fu.regions[k].points.size()) / static_cast<double>(ff.regions[k].points.size());
          EXPECT_NEAR(ratio, 1.0, 0.03) << fu.regions[k].spec->name;
          EXPECT_GT(psnr_d1(ff.regions[k].points, fu.regions[k].points).psnr_db, 50.0) << fu.regions[k].spec->name;
        }
      }
      expect_like_exact(exact.run(now_cloud, gazes()[g], p), fu, 0.10, 40.0, "updated against exact");
      LodMap packed = map;
      packed.compact();
      const FoveatedFrame& fp = c.run(packed, gazes()[g], p);
      EXPECT_EQ(c.stats().cells_used, b.stats().cells_used);
      for (std::size_t k = 0; k < fp.regions.size(); ++k)
        EXPECT_EQ(sorted(fp.regions[k].points), sorted(ff.regions[k].points)) << fp.regions[k].spec->name;
    }
  }
}

TEST(LodMap, TiledMapIsTheCloudRepeated) {
  const Cloud c = {{0, 0, 0, 1, 2, 3, 255}, {1, 2, 3, 4, 5, 6, 255}};
  const Cloud t = tile_cloud(c, 2, 3);
  ASSERT_EQ(t.size(), 12u);
  EXPECT_EQ(t[2].x, 1.f);   // copy (1, 0): x offset by the width 1
  EXPECT_EQ(t[4].z, 3.f);   // copy (0, 1): z offset by the depth 3
  EXPECT_EQ(t[11].x, 2.f);  // copy (1, 2), second point: 1 + 1
  EXPECT_EQ(t[11].z, 9.f);  // 3 + 2·3
  EXPECT_THROW(tile_cloud(c, 0, 1), std::invalid_argument);
}

}  // namespace
}  // namespace fovea
