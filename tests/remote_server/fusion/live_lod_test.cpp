// The live map's multi-resolution map: followed through the change feed of real fused frames, it
// holds the feed's stable set (positions and colours), stays immutable once handed out, and its
// selection gives the exact path's frame of the live map within the static map's tolerances.
#include "fovea/server/fusion/live_lod.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <tuple>
#include <unordered_map>

#include "fovea/common/foveate.hpp"
#include "fovea/common/metrics.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/fusion/surfel_map.hpp"
#include "fovea_test_data.hpp"

namespace fovea::server::fusion {
namespace {

Cloud sorted(Cloud c) {
  std::sort(c.begin(), c.end(), [](const Point& a, const Point& b) {
    return std::tie(a.x, a.y, a.z, a.r, a.g, a.b) < std::tie(b.x, b.y, b.z, b.r, b.g, b.b);
  });
  return c;
}

std::unique_ptr<capture::FrameSource> redkitchen() {
  capture::SourceConfig sc;
  sc.type = "frames";
  sc.path = fovea::test::data_dir() + "/redkitchen";
  sc.realtime = false;
  return capture::make_source(sc);
}

TEST(LiveLod, FollowsTheFeedOfRealFramesAndHandedOutMapsStayAsTheyWere) {
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.pose.txt");
  auto source = redkitchen();
  SurfelMap map{FusionConfig{}};
  LiveLod lod;
  std::unordered_map<std::uint64_t, Point> replica;  // the feed's stable set, as keyed coloured points
  std::vector<std::pair<std::shared_ptr<const LodMap>, Cloud>> held;  // maps kept by a "reader"
  capture::Frame f;
  std::size_t frames = 0, copies = 0, compactions = 0;
  while (frames < 20 && source->read(f)) {
    map.fuse(f, *f.T_world_camera);
    const DiscChanges c = map.take_stable_changes();
    for (const std::uint64_t k : c.removed) replica.erase(k);
    for (const auto& [k, d] : c.upserted) {
      Point p;
      p.x = d.center.x(), p.y = d.center.y(), p.z = d.center.z();
      p.r = d.rgb[0], p.g = d.rgb[1], p.b = d.rgb[2];
      replica[k] = p;
    }
    const std::shared_ptr<const LodMap> m = lod.commit(c);
    copies += lod.last_commit().copied;
    ++frames;
    ASSERT_EQ(m->size(), map.stable_count()) << "frame " << frames;
    // Laid out again once its changes since the last compaction reach 1/8 of it: a published map
    // is never further from a compacted one.
    EXPECT_LT(LiveLod::kCompactShare * m->changes_since_compact(), std::max<std::size_t>(m->size(), 1)) << "frame " << frames;
    if (lod.last_commit().compacted) {
      ++compactions;
      EXPECT_TRUE(m->ranges()) << "frame " << frames;
    }
    // A reader holds every 4th map for 6 frames: the pool must work around it.
    if (frames % 4 == 1) held.emplace_back(m, sorted(m->points()));
    if (held.size() > 1 && frames % 4 == 3) held.erase(held.begin());
    for (const auto& [h, pts] : held) ASSERT_EQ(sorted(h->points()), pts) << "a held map changed, frame " << frames;
  }
  ASSERT_EQ(frames, 20u);
  EXPECT_GT(compactions, 1u);
  // The feed carries colours: the map's points are the feed's discs with their surfels' colours,
  // and the pyramid equals one built at once from them (every level, bit for bit).
  const std::shared_ptr<const LodMap> last = lod.commit(DiscChanges{});
  Cloud want;
  std::vector<KeyedPoint> keyed;
  for (const auto& [k, p] : replica) want.push_back(p), keyed.push_back({k, p});
  EXPECT_EQ(sorted(last->points()), sorted(want));
  std::size_t coloured = 0;
  for (const Point& p : want) coloured += (p.r | p.g | p.b) != 0;
  EXPECT_GT(coloured, want.size() * 9 / 10);
  LodMapConfig cfg;
  cfg.anchor = last->anchor();
  LodMap built(cfg);
  built.build(keyed);
  for (int l = 0; l <= built.root_level(); ++l) ASSERT_EQ(last->nodes(l), built.nodes(l)) << "level " << l;
  EXPECT_EQ(copies, 0u);  // three maps are enough for one reader holding one at a time
  EXPECT_GT(lod.memory_bytes(), 0u);
}

TEST(LiveLod, EveryMapHeldCopiesTheFreshestAndARefusedSettingIsAClearError) {
  LiveLod lod({}, 2);
  DiscChanges c;
  c.upserted.push_back({7, Disc{{1.f, 2.f, 3.f}, {0.f, 0.f, 1.f}, 0.01f, {10, 20, 30}}});
  const auto a = lod.commit(c);
  c.upserted = {{8, Disc{{1.5f, 2.f, 3.f}, {0.f, 0.f, 1.f}, 0.01f, {40, 50, 60}}}};
  const auto b = lod.commit(c);  // a is held: the other map
  EXPECT_NE(a, b);
  EXPECT_FALSE(lod.last_commit().copied);
  EXPECT_EQ(lod.last_commit().frames_applied, 2u);
  c.upserted.clear();
  c.removed = {7};
  const auto d = lod.commit(c);  // both held: a copy of b, with the removal
  EXPECT_TRUE(lod.last_commit().copied);
  EXPECT_EQ(a->size(), 1u);
  EXPECT_EQ(b->size(), 2u);
  ASSERT_EQ(d->size(), 1u);
  EXPECT_EQ(d->points()[0].r, 40);
  EXPECT_THROW(LiveLod(LodMapConfig{}, 1), std::invalid_argument);
  LodMapConfig bad;
  bad.leaf_points = 0;
  EXPECT_THROW(LiveLod{bad}, std::invalid_argument);
  // A point farther than 131 km from the anchor: refused with the map's reason.
  LiveLod far;
  c.removed.clear();
  c.upserted = {{1, Disc{{0.f, 0.f, 0.f}, {0.f, 0.f, 1.f}, 0.01f, {}}}};
  far.commit(c);
  c.upserted = {{2, Disc{{2e5f, 0.f, 0.f}, {0.f, 0.f, 1.f}, 0.01f, {}}}};
  try {
    far.commit(c);
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("131"), std::string::npos) << e.what();
  }
}

/// The live frame from the pyramid against the exact path over the same snapshot's points (its
/// stable surfels now): the feed's discs lag the surfels by at most a quarter radius, so the
/// partition is not the same point for point; counts within 10 % and D1 close, as for a static map.
TEST(LiveLod, LodLiveFrameMatchesTheExactLiveFrame) {
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.pose.txt");
  auto source = redkitchen();
  SurfelMap map{FusionConfig{}};
  LiveLod lod;
  capture::Frame f;
  std::shared_ptr<const LodMap> m;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  for (int i = 0; i < 60 && source->read(f); ++i) {
    map.fuse(f, *f.T_world_camera);
    pose = *f.T_world_camera;
    m = lod.commit(map.take_stable_changes());
  }
  ASSERT_TRUE(m);
  const Cloud live = map.to_cloud();
  ASSERT_GT(live.size(), 20'000u);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const Point& p : live) mean += Eigen::Vector3d(p.x, p.y, p.z);
  mean /= static_cast<double>(live.size());
  const Eigen::Vector3d eye = pose.translation();
  Foveator exact;
  LodSelector sel;
  for (const char* name : {"F1", "F2", "FREF"}) {
    const Profile p = load_profile(fovea::test::source_dir() + "/config/profiles/" + name + ".yaml");
    for (const Eigen::Vector3d& off : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.3, -0.2, 0.1)}) {
      SCOPED_TRACE(std::string(name) + " gaze offset " + std::to_string(off.x()));
      const GazeRay ray{eye, (mean + off - eye).normalized()};
      const FoveatedFrame& e = exact.run(live, ray, p);
      const FoveatedFrame& l = sel.run(*m, ray, p);
      EXPECT_NEAR(l.d0.d0_m / e.d0.d0_m, 1.0, 0.01);
      ASSERT_EQ(e.regions.size(), l.regions.size());
      Cloud all_e, all_l;
      for (std::size_t k = 0; k < e.regions.size(); ++k) {
        const auto& re = e.regions[k].points;
        const auto& rl = l.regions[k].points;
        all_e.insert(all_e.end(), re.begin(), re.end());
        all_l.insert(all_l.end(), rl.begin(), rl.end());
        if (re.size() >= 1000) {
          EXPECT_NEAR(static_cast<double>(rl.size()) / static_cast<double>(re.size()), 1.0, 0.10) << "region " << k;
          EXPECT_GT(psnr_d1(re, rl).psnr_db, 40.0) << "region " << k;
        }
      }
      EXPECT_NEAR(static_cast<double>(l.points_out()) / static_cast<double>(e.points_out()), 1.0, 0.10);
      const double d1 = psnr_d1(all_e, all_l).psnr_db;
      EXPECT_GT(d1, 45.0);
      std::printf("%s offset %.1f: exact %zu points, lod %zu, D1 %.2f dB\n", name, off.x(), e.points_out(),
                  l.points_out(), d1);
    }
  }
}

}  // namespace
}  // namespace fovea::server::fusion
