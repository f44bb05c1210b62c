// Region reuse with the multi-resolution map (pipeline.sampling: lod, docs/LOD.md "Region reuse
// with lod"): the rebuilt regions selected from the whole map inside the reused regions' keep cones
// (reuse_keep_cones) are what the exact path builds from reuse_keep_inner()'s points, and with the
// reused ones they partition the map: no point missing, none twice. On office1.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <tuple>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/lod_map.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/rate/reuse.hpp"
#include "fovea_test_data.hpp"
#include "remote_server/point_multiset.hpp"

namespace fovea::rate {
namespace {

Profile load(const char* name) { return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml"); }

/// A profile's regions, every one unsampled: the frame's regions are then map points themselves.
Profile unsampled(Profile p) {
  for (RegionSpec& r : p.regions) r.sampled = false;
  return p;
}

Eigen::Vector3d rotated(const Eigen::Vector3d& d, double deg) {  // about the y axis
  const double a = deg * std::numbers::pi / 180;
  return {d.x() * std::cos(a) + d.z() * std::sin(a), d.y(), -d.x() * std::sin(a) + d.z() * std::cos(a)};
}

using test::sorted_points;

struct ReuseLod : ::testing::Test {
  void SetUp() override {
    const std::string path = test::data_dir() + "/pcl/office1.pcd";
    if (!std::filesystem::exists(path)) {
      if (test::data_required()) FAIL() << "required test data missing: office1.pcd";
      GTEST_SKIP() << "test data missing: office1.pcd";
    }
    static const Cloud c = load_cloud(path);
    static const LodMap m = [] {
      LodMap l;
      l.build(c);
      return l;
    }();
    cloud = &c;
    map = &m;
  }
  const Cloud* cloud = nullptr;
  const LodMap* map = nullptr;
};

// Over a scripted sequence of small and large gaze moves (as Reuse.ReusedAndRebuiltRegionsPartition-
// TheMapExactly for the exact path), the regions the operator holds, reused ones from their own
// frames and rebuilt ones selected from the lod map inside the keep cones, always partition the
// map; and each rebuilt part is the exact path's on reuse_keep_inner()'s points.
TEST_F(ReuseLod, LodRebuiltAndReusedRegionsPartitionTheMapExactly) {
  const Profile f3 = unsampled(load("F3"));
  const auto all = sorted_points({cloud});
  std::vector<RegionAnchor> anchors(f3.regions.size());
  std::vector<Cloud> held(f3.regions.size());
  const double angles[] = {0, 0.2, 0.4, 0.9, 1.2, 1.3, 3.0, 3.1, 0.0, 8.0, 8.3, 8.5, 8.9, 9.6};
  LodSelector lod;
  Foveator exact;
  std::vector<KeepCone> cones;
  Cloud keep;
  std::size_t partial = 0;
  for (std::size_t frame = 0; frame < std::size(angles); ++frame) {
    SCOPED_TRACE("frame " + std::to_string(frame));
    const GazeRay ray{Eigen::Vector3d(0.02, 0, 0), rotated(Eigen::Vector3d(0.1, 0.05, 1), angles[frame])};
    const double d0 = 2.0;  // a fixed d0: this test is about the point sets
    const std::size_t k = first_reused_region(f3, anchors, 1, ray, d0);
    if (k == 0) continue;  // the whole frame stands
    partial += k < f3.regions.size();
    const Profile p = truncated_profile(f3, k);
    reuse_keep_cones(f3, anchors, k, cones);
    EXPECT_EQ(cones.size(), f3.regions.size() - k);
    const FoveatedFrame& l = lod.run(*map, ray, p, nullptr, cones);
    reuse_keep_inner(*cloud, f3, anchors, k, keep);
    EXPECT_EQ(l.points_in, keep.size());
    const FoveatedFrame& e = exact.run(keep, ray, p);
    ASSERT_EQ(l.regions.size(), k);
    for (std::size_t r = 0; r < k; ++r) {
      EXPECT_EQ(sorted_points({&l.regions[r].points}), sorted_points({&e.regions[r].points})) << "region " << r;
      held[r] = l.regions[r].points;
      anchors[r] = {true, frame, 1, ray, d0};
    }
    std::vector<const Cloud*> clouds;
    for (const Cloud& c : held) clouds.push_back(&c);
    ASSERT_EQ(sorted_points(clouds), all) << "reused from region " << k;
  }
  EXPECT_GE(partial, 5u) << "the script rebuilds part of a frame";
}

// The cones are reuse_keep_inner()'s: the points the lod selection keeps (a one-region profile to
// 180° takes them all) are its points, whatever the anchors; none when the whole frame is reused.
TEST_F(ReuseLod, KeepConesHoldReuseKeepInnersPoints) {
  const Profile f2 = load("F2");
  std::vector<RegionAnchor> anchors(f2.regions.size());
  const GazeRay g{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1)};
  for (std::size_t j = 0; j < anchors.size(); ++j)
    anchors[j] = {true, 1, 1, {g.eye + Eigen::Vector3d(0.01 * j, 0, 0), rotated(g.direction, 0.6 * j)}, 2.0};
  const Profile whole = unsampled(truncated_profile(f2, 1));
  LodSelector lod;
  std::vector<KeepCone> cones;
  Cloud keep;
  for (std::size_t k = 1; k < f2.regions.size(); ++k) {
    reuse_keep_cones(f2, anchors, k, cones);
    ASSERT_EQ(cones.size(), f2.regions.size() - k);
    EXPECT_EQ(cones.front().inside_deg, f2.regions[k - 1].outer_deg);
    reuse_keep_inner(*cloud, f2, anchors, k, keep);
    ASSERT_GT(keep.size(), 100u);
    EXPECT_EQ(sorted_points({&lod.run(*map, g, whole, nullptr, cones).regions[0].points}), sorted_points({&keep}))
        << "reused from region " << k;
  }
  reuse_keep_cones(f2, anchors, 0, cones);
  EXPECT_TRUE(cones.empty());
}

}  // namespace
}  // namespace fovea::rate
