// Surfel fusion on hand-made frames with known answers, and on the synthetic living room against
// the scene model's true surfaces.
#include "fovea/server/fusion/surfel_map.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <filesystem>

#include <set>
#include <unordered_map>
#include <unordered_set>

#include "fovea/common/cloud_io.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/capture/synthetic.hpp"
#include "fovea_test_data.hpp"
#include "scene_distance.hpp"

namespace fovea::server::fusion {
namespace {

constexpr int kW = 64, kH = 48;

capture::Frame wall_frame(float depth_m, std::uint8_t grey, std::int64_t t_ns) {
  capture::Frame f;
  f.intrinsics.width = kW, f.intrinsics.height = kH;
  f.intrinsics.fx = f.intrinsics.fy = 50.0;
  f.intrinsics.cx = 31.5, f.intrinsics.cy = 23.5;
  f.resize_buffers();
  std::fill(f.depth_m.begin(), f.depth_m.end(), depth_m);
  std::fill(f.rgb.begin(), f.rgb.end(), grey);
  f.timestamp_ns = t_ns;
  return f;
}

/// Sets a rectangle of pixels (u0 ≤ u < u1, v0 ≤ v < v1) to `depth_m`.
void paint(capture::Frame& f, int u0, int u1, int v0, int v1, float depth_m) {
  for (int v = v0; v < v1; ++v)
    for (int u = u0; u < u1; ++u) f.depth_m[static_cast<std::size_t>(v * kW + u)] = depth_m;
}

constexpr std::size_t kInterior = (kW - 4) * (kH - 4);  // pixels with four neighbours 2 px away

/// Hand-made frames are fused at their own resolution (one measurement per frame pixel).
FusionConfig pixel_config() {
  FusionConfig c;
  c.scale = 1;
  return c;
}
const Eigen::Isometry3d kIdentity = Eigen::Isometry3d::Identity();

TEST(SurfelMap, FirstFrameAddsOneSurfelPerValidPixelWithKnownFields) {
  SurfelMap map(pixel_config());
  const auto st = map.fuse(wall_frame(1.0f, 100, 5000), kIdentity);
  EXPECT_EQ(st.added, kInterior);
  EXPECT_EQ(st.associated, 0u);
  ASSERT_EQ(map.size(), kInterior);
  for (const Surfel& s : map.surfels()) {
    EXPECT_NEAR(s.position.z(), 1.0f, 1e-5f);
    EXPECT_NEAR(s.normal.z(), -1.0f, 1e-5f);  // facing the camera
    EXPECT_NEAR(s.colour.x(), 100.f, 1e-4f);
    EXPECT_NEAR(s.radius_m, std::sqrt(2.f) * 1.0f / 50.f, 1e-5f);  // √2·z/f head on
    EXPECT_GT(s.confidence, 0.f);
    EXPECT_LE(s.confidence, 1.f);
    EXPECT_EQ(s.init_time_ns, 5000);
    EXPECT_EQ(s.update_time_ns, 5000);
  }
}

TEST(SurfelMap, SecondFrameAssociatesAndAveragesByConfidence) {
  SurfelMap map(pixel_config());
  map.fuse(wall_frame(1.0f, 100, 0), kIdentity);
  std::unordered_map<std::uint64_t, Surfel> first;  // by key: the array's order may change between frames
  for (const Surfel& s : map.surfels()) first[s.key] = s;
  const auto st = map.fuse(wall_frame(1.01f, 200, 33'000'000), kIdentity);
  EXPECT_EQ(st.added, 0u);
  EXPECT_EQ(st.associated, kInterior);
  ASSERT_EQ(map.size(), kInterior);
  for (std::size_t i = 0; i < map.size(); ++i) {
    const Surfel& s = map.surfels()[i];
    ASSERT_EQ(first.count(s.key), 1u) << "key " << s.key;
    // Same pixel, same measurement confidence α: the plain mean.
    EXPECT_NEAR(s.position.z(), 1.005f, 1e-4f);
    EXPECT_NEAR(s.colour.x(), 150.f, 1e-3f);
    EXPECT_NEAR(s.confidence, 2 * first[s.key].confidence, 1e-5f);
    EXPECT_EQ(s.init_time_ns, 0);
    EXPECT_EQ(s.update_time_ns, 33'000'000);
  }
}

TEST(SurfelMap, ShiftedCameraAssociatesInsteadOfDuplicating) {
  SurfelMap map(pixel_config());
  map.fuse(wall_frame(1.0f, 100, 0), kIdentity);
  Eigen::Isometry3d moved = kIdentity;
  moved.translation() = Eigen::Vector3d(0.005, 0.003, 0);  // a quarter pixel at 1 m
  const auto st = map.fuse(wall_frame(1.0f, 100, 1), moved);
  EXPECT_GT(st.associated, kInterior * 9 / 10);
  EXPECT_LT(map.size(), kInterior * 11 / 10);
}

TEST(SurfelMap, UnmatchedPixelsBecomeNewSurfels) {
  SurfelMap map(pixel_config());
  map.fuse(wall_frame(1.0f, 100, 0), kIdentity);
  capture::Frame f = wall_frame(1.0f, 100, 1);
  paint(f, 20, 30, 10, 20, 0.6f);  // a 10×10 box in front of the wall
  const auto st = map.fuse(f, kIdentity);
  // Interior of the box (6×6 with four valid neighbours 2 px away at the same depth) is new.
  EXPECT_EQ(st.added, 36u);
  std::size_t near = 0;
  for (const Surfel& s : map.surfels()) near += std::abs(s.position.z() - 0.6f) < 1e-4f;
  EXPECT_EQ(near, 36u);
}

TEST(SurfelMap, SeenThroughSurfelsLeaveSoMovingObjectsLeaveNoTrail) {
  SurfelMap map(pixel_config());
  capture::Frame f = wall_frame(1.0f, 100, 0);
  paint(f, 20, 30, 10, 20, 0.6f);
  for (int i = 0; i < 3; ++i) {
    f.timestamp_ns = i;
    map.fuse(f, kIdentity);
  }
  auto count_box = [&] {
    return std::count_if(map.surfels().begin(), map.surfels().end(),
                         [](const Surfel& s) { return std::abs(s.position.z() - 0.6f) < 0.01f; });
  };
  ASSERT_EQ(count_box(), 36);
  // The box has moved away: the camera now sees the wall through where it was.
  const auto st = map.fuse(wall_frame(1.0f, 100, 10), kIdentity);
  EXPECT_EQ(count_box(), 0);
  EXPECT_EQ(st.removed_free_space, 36u);
}

TEST(SurfelMap, UnstableSurfelsAreRemovedAfterTheWindowStableOnesStay) {
  FusionConfig cfg = pixel_config();
  cfg.unstable_window_s = 1.0;
  SurfelMap map(cfg);
  for (int i = 0; i < 30; ++i) {
    const auto st = map.fuse(wall_frame(1.0f, 100, i * 1'000'000), kIdentity);
    ASSERT_EQ(map.size(), kInterior) << "frame " << i << ": " << st.merged << " merged, " << st.removed_free_space
                                     << " free space, " << st.removed_unstable << " unstable, " << st.added << " added";
  }
  const std::size_t stable = map.stable_count();
  ASSERT_GT(stable, 0u);
  ASSERT_LT(stable, map.size());  // the image corners have low α and stay unstable
  capture::Frame empty = wall_frame(0.0f, 0, 500'000'000);
  const auto mid = map.fuse(empty, kIdentity);
  EXPECT_EQ(map.size(), kInterior) << mid.merged << " merged, " << mid.removed_free_space << " free space, "
                                   << mid.removed_unstable << " unstable";  // within the window: nothing removed yet
  empty.timestamp_ns = 1'100'000'000;
  const auto st = map.fuse(empty, kIdentity);
  EXPECT_EQ(map.size(), stable);
  EXPECT_EQ(map.stable_count(), stable);
  EXPECT_EQ(st.removed_unstable, kInterior - stable);
}

TEST(SurfelMap, UnstableSurfelsOutOfViewStillExpireStableOnesStay) {
  // The camera turns away from the wall: its unstable surfels must still leave once the window has
  // passed (what any culling of the projection to the view has to keep).
  FusionConfig cfg = pixel_config();
  cfg.unstable_window_s = 1.0;
  SurfelMap map(cfg);
  for (int i = 0; i < 30; ++i) map.fuse(wall_frame(1.0f, 100, i * 1'000'000), kIdentity);
  const std::size_t stable = map.stable_count();
  ASSERT_GT(stable, 0u);
  ASSERT_LT(stable, map.size());
  Eigen::Isometry3d away = Eigen::Isometry3d::Identity();
  away.rotate(Eigen::AngleAxisd(3.14159265358979323846, Eigen::Vector3d::UnitY()));
  const Prediction none = map.predict(wall_frame(0.f, 0, 0).intrinsics, away, false);
  EXPECT_TRUE(std::all_of(none.index.begin(), none.index.end(), [](std::int32_t i) { return i < 0; }));
  capture::Frame empty = wall_frame(0.0f, 0, 500'000'000);
  EXPECT_EQ(map.fuse(empty, away).removed_unstable, 0u);  // within the window
  EXPECT_EQ(map.size(), kInterior);
  empty.timestamp_ns = 1'100'000'000;
  const auto st = map.fuse(empty, away);
  EXPECT_EQ(st.removed_unstable, kInterior - stable);
  EXPECT_EQ(map.size(), stable);
  EXPECT_EQ(map.stable_count(), stable);
  // Looking back: the stable wall is there, as before.
  const Prediction back = map.predict(wall_frame(0.f, 0, 0).intrinsics, kIdentity, true);
  EXPECT_EQ(static_cast<std::size_t>(std::count_if(back.index.begin(), back.index.end(), [](std::int32_t i) { return i >= 0; })),
            stable);
}

/// The projection without culling: per pixel the nearest front-facing surfel (z bits, then index),
/// the same arithmetic as SurfelMap::project.
std::vector<std::int32_t> predict_every_surfel(const SurfelMap& map, const capture::Intrinsics& k,
                                               const Eigen::Isometry3d& T_world_camera) {
  std::vector<std::uint64_t> cells(static_cast<std::size_t>(k.width) * static_cast<std::size_t>(k.height), ~std::uint64_t{0});
  const Eigen::Isometry3f T_cw = T_world_camera.inverse().cast<float>();
  const Eigen::Matrix3f R = T_cw.linear();
  const Eigen::Vector3f t = T_cw.translation();
  const float fxs = static_cast<float>(k.fx), fys = static_cast<float>(k.fy);
  const float cxs = static_cast<float>(k.cx) + 0.5f, cys = static_cast<float>(k.cy) + 0.5f;
  const float Wc = static_cast<float>(k.width), Hc = static_cast<float>(k.height);
  for (std::size_t i = 0; i < map.size(); ++i) {
    const Surfel& s = map.surfels()[i];
    const Eigen::Vector3f p = R * s.position + t;
    if (!(p.z() > 0.05f)) continue;
    const float inv = 1.f / p.z();
    const float fu = fxs * p.x() * inv + cxs, fv = fys * p.y() * inv + cys;
    if (!(fu >= 0.f && fu < Wc && fv >= 0.f && fv < Hc)) continue;
    if ((R * s.normal).dot(p) > 0) continue;
    const std::size_t cell = static_cast<std::size_t>(static_cast<int>(fv)) * static_cast<std::size_t>(k.width) +
                             static_cast<std::size_t>(static_cast<int>(fu));
    cells[cell] = std::min(cells[cell], (static_cast<std::uint64_t>(std::bit_cast<std::uint32_t>(p.z())) << 32) | i);
  }
  std::vector<std::int32_t> out(cells.size());
  for (std::size_t i = 0; i < cells.size(); ++i)
    out[i] = cells[i] == ~std::uint64_t{0} ? -1 : static_cast<std::int32_t>(static_cast<std::uint32_t>(cells[i]));
  return out;
}

TEST(SurfelMap, PredictionFromTurnedPosesIsTheProjectionOfEverySurfel) {
  // A living-room map of 40 frames, seen from its camera poses turned by 0–180° and moved: the
  // prediction equals the projection of every surfel, pixel for pixel (a guard for culling the
  // projection to the view).
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = 40;
  capture::synth::SyntheticSource room(o);
  SurfelMap map(FusionConfig{});
  capture::Frame f;
  std::vector<Eigen::Isometry3d> poses;
  while (room.read(f)) {
    map.fuse(f, *f.T_world_camera);
    poses.push_back(*f.T_world_camera);
  }
  ASSERT_GT(map.size(), 20'000u);
  const capture::Intrinsics k = f.intrinsics;
  std::size_t seen = 0, views = 0;
  for (std::size_t i = 0; i < poses.size(); i += 13)
    for (const double deg : {0.0, 25.0, 60.0, 120.0, 180.0})
      for (const double back_m : {0.0, 1.5}) {
        Eigen::Isometry3d T = poses[i];
        T.rotate(Eigen::AngleAxisd(deg * 3.14159265358979323846 / 180.0, Eigen::Vector3d::UnitY()));
        T.translate(Eigen::Vector3d(0, 0, -back_m));
        const Prediction p = map.predict(k, T, false);
        const std::vector<std::int32_t> want = predict_every_surfel(map, k, T);
        ASSERT_EQ(p.index, want) << "pose " << i << " turned " << deg << " deg, " << back_m << " m back";
        seen += static_cast<std::size_t>(std::count_if(want.begin(), want.end(), [](std::int32_t x) { return x >= 0; }));
        ++views;
      }
  EXPECT_GT(seen, views * 1000);  // most views see part of the map
}

TEST(SurfelMap, VoxelCullAndExpiryFollowEverySurfelUnderEvictionMergingAndMovingObjects) {
  // The projection visits only the voxels in view and the expiry only the voxels whose bound says an
  // unstable surfel may be due; both must still see every surfel while surfels move, merge, are seen
  // through, evicted and swap-removed. Balloons (moving objects) under a small memory cap and a short
  // window; from frame 30 on the camera is turned away, so what it fused first expires out of view.
  capture::synth::SyntheticOptions o;
  o.scene = "balloon";
  o.frames = 45;
  capture::synth::SyntheticSource source(o);
  FusionConfig cfg;
  cfg.max_surfels = 40'000;
  cfg.unstable_window_s = 0.3;
  SurfelMap map(cfg);
  const auto window_ns = static_cast<std::int64_t>(cfg.unstable_window_s * 1e9);
  capture::Frame f;
  std::size_t expired = 0, expired_turned = 0, evicted = 0, merged = 0, seen_through = 0, frames = 0;
  while (source.read(f)) {
    Eigen::Isometry3d T = *f.T_world_camera;
    const bool turned = frames >= 30;
    if (turned) T.rotate(Eigen::AngleAxisd(3.14159265358979323846, Eigen::Vector3d::UnitY()));
    std::size_t due = 0;  // every unstable surfel past its window, wherever it is
    for (const Surfel& s : map.surfels()) due += !map.stable(s) && f.timestamp_ns - s.update_time_ns > window_ns;
    const FuseStats st = map.fuse(f, T);
    ASSERT_EQ(st.removed_unstable, due) << "frame " << frames;
    expired += due, expired_turned += turned ? due : 0;
    evicted += st.evicted, merged += st.merged, seen_through += st.removed_free_space;
    const capture::Intrinsics k = map.view().k;
    for (const double deg : {0.0, 90.0, 180.0}) {
      Eigen::Isometry3d V = T;
      V.rotate(Eigen::AngleAxisd(deg * 3.14159265358979323846 / 180.0, Eigen::Vector3d::UnitY()));
      ASSERT_EQ(map.predict(k, V, false).index, predict_every_surfel(map, k, V)) << "frame " << frames << ", " << deg << " deg";
    }
    ++frames;
  }
  std::printf("voxel cull: %zu expired (%zu with the camera turned away), %zu evicted, %zu merged, %zu seen through\n",
              expired, expired_turned, evicted, merged, seen_through);
  EXPECT_GT(expired_turned, 500u);
  EXPECT_GT(evicted, 0u);
  EXPECT_GT(merged, 0u);
  EXPECT_GT(seen_through, 0u);
}

TEST(SurfelMap, RedundantNeighboursMerge) {
  SurfelMap map(pixel_config());
  map.fuse(wall_frame(1.0f, 100, 0), kIdentity);
  // The same wall seen from half a pixel aside: many new surfels land next to old ones.
  Eigen::Isometry3d moved = kIdentity;
  moved.translation() = Eigen::Vector3d(0.01, 0.01, 0);
  FuseStats total;
  for (int i = 1; i < 6; ++i) {
    const auto st = map.fuse(wall_frame(1.0f, 100, i), i % 2 ? moved : kIdentity);
    total.merged += st.merged;
  }
  // Merging keeps the map at about one surfel per pixel footprint.
  EXPECT_LT(map.size(), kInterior * 13 / 10);
}

TEST(SurfelMap, MemoryCapEvictsTheLeastRecentlyUpdated) {
  FusionConfig cfg = pixel_config();
  cfg.max_surfels = 4000;
  SurfelMap map(cfg);
  for (int i = 0; i < 5; ++i) map.fuse(wall_frame(1.0f, 100, i), kIdentity);
  ASSERT_EQ(map.size(), kInterior);
  Eigen::Isometry3d elsewhere = kIdentity;
  elsewhere.translation() = Eigen::Vector3d(10, 0, 0);  // no overlap with the first wall
  const auto st = map.fuse(wall_frame(1.0f, 50, 1'000'000'000), elsewhere);
  EXPECT_EQ(map.size(), 4000u);
  EXPECT_EQ(st.evicted, 2 * kInterior - 4000);
  const auto fresh = std::count_if(map.surfels().begin(), map.surfels().end(),
                                   [](const Surfel& s) { return s.update_time_ns == 1'000'000'000; });
  EXPECT_EQ(static_cast<std::size_t>(fresh), kInterior);  // what the camera sees now survives
  for (int i = 0; i < 5; ++i) {
    map.fuse(wall_frame(1.0f, 50, 2'000'000'000 + i), elsewhere);
    EXPECT_LE(map.size(), 4000u);
  }
}

TEST(SurfelMap, ExportsStableSurfelsToPlyAndPcd) {
  SurfelMap map(pixel_config());
  for (int i = 0; i < 20; ++i) map.fuse(wall_frame(1.0f, 100, i), kIdentity);
  const auto dir = std::filesystem::temp_directory_path() / ("fovea_fusion_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  for (const char* ext : {".ply", ".pcd"}) {
    const std::string path = (dir / (std::string("map") + ext)).string();
    map.save(path);
    const Cloud c = load_cloud(path);
    EXPECT_EQ(c.size(), map.stable_count()) << ext;
    ASSERT_FALSE(c.empty());
    EXPECT_NEAR(c[0].z, 1.0f, 1e-4f);
    EXPECT_EQ(c[0].r, 100);
  }
  EXPECT_THROW(map.save((dir / "map.xyz").string()), InputError);
  std::filesystem::remove_all(dir);
}

TEST(SurfelMap, BadFramesAreErrorsWithAReason) {
  SurfelMap map(pixel_config());
  capture::Frame f = wall_frame(1.0f, 100, 0);
  f.origin = "wall.png";
  f.depth_m.resize(f.depth_m.size() - kW);  // one row short
  try {
    map.fuse(f, kIdentity);
    FAIL() << "a short depth image was fused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("wall.png"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("depth"), std::string::npos) << e.what();
  }
  f = wall_frame(1.0f, 100, 0);
  f.intrinsics.fx = 0;
  try {
    map.fuse(f, kIdentity);
    FAIL() << "fx = 0 was fused";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("intrinsics"), std::string::npos) << e.what();
  }
  EXPECT_EQ(map.size(), 0u);
}

using test::distance_to_scene;

TEST(SurfelMap, SyntheticLivingRoomWithTruePosesLiesOnTheTrueSurfaces) {
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = 60;
  capture::synth::SyntheticSource source(o);
  SurfelMap map;
  capture::Frame f;
  while (source.read(f)) {
    const auto st = map.fuse(f, *f.T_world_camera);
    if (f.index % 10 == 0 || std::getenv("FOVEA_FUSION_VERBOSE"))
      std::printf("frame %llu: %zu meas, %zu assoc, %zu added, %zu redundant, %zu merged, %zu/%zu removed, %zu surfels\n",
                  static_cast<unsigned long long>(f.index), st.measurements, st.associated, st.added, st.redundant,
                  st.merged, st.removed_unstable, st.removed_free_space, map.size());
  }
  const Cloud stable = map.to_cloud(true);
  // Measurement maps at half resolution (fusion.scale 2): about one surfel per 2×2 frame pixels, and
  // fewer unstable than stable ones.
  ASSERT_GT(stable.size(), 20'000u);
  EXPECT_LT(map.size() - stable.size(), stable.size());
  double sum = 0;
  std::size_t far = 0;
  for (const Point& p : stable) {
    const double d = distance_to_scene(source.scene(), Eigen::Vector3d(p.x, p.y, p.z));
    sum += d;
    far += d > 0.05;
  }
  const double mean = sum / static_cast<double>(stable.size());
  RecordProperty("mean_distance_mm", std::to_string(mean * 1000));
  std::printf("living room: %zu surfels, %zu stable, mean distance %.2f mm, %zu beyond 5 cm\n", map.size(),
              stable.size(), mean * 1000, far);
  EXPECT_LE(mean, 0.01);
  EXPECT_LT(static_cast<double>(far), 0.01 * static_cast<double>(stable.size()));
}

/// Surfels of `a` that `b` lacks or holds with another value of some field (matched by key), plus
/// those of `b` that `a` lacks: 0 when both hold the same set of surfels, in whatever order.
std::size_t differing_surfels(const std::vector<Surfel>& a, const std::vector<Surfel>& b) {
  std::unordered_map<std::uint64_t, const Surfel*> by_key;
  for (const Surfel& s : b) by_key[s.key] = &s;
  std::size_t differ = a.size() > b.size() ? a.size() - b.size() : b.size() - a.size();
  for (const Surfel& s : a) {
    const auto it = by_key.find(s.key);
    if (it == by_key.end()) {
      ++differ;
      continue;
    }
    const Surfel& t = *it->second;
    differ += s.position != t.position || s.normal != t.normal || s.colour != t.colour ||
              s.confidence != t.confidence || s.radius_m != t.radius_m || s.init_time_ns != t.init_time_ns ||
              s.update_time_ns != t.update_time_ns;
  }
  return differ;
}

std::size_t replay(const DiscChanges& c, std::unordered_map<std::uint64_t, Disc>& replica);
void expect_replica_matches(const SurfelMap& map, const std::unordered_map<std::uint64_t, Disc>& replica);

TEST(SurfelMap, SeveralThreadsGiveTheSameMapEveryRun) {
  // Bands of rows share no surfel in any stage (association claims, merging), so the result of a
  // given thread count does not depend on the scheduling. Four bands on two cores: their borders
  // are where racing claims once made runs (and ICP trajectories after them) differ.
  auto fuse_room = [] {
    capture::synth::SyntheticOptions o;
    o.scene = "living_room";
    o.frames = 40;
    capture::synth::SyntheticSource source(o);
    FusionConfig fc;
    fc.threads = 4;
    SurfelMap map(fc);
    capture::Frame f;
    std::size_t compactions = 0;
    while (source.read(f)) compactions += map.fuse(f, *f.T_world_camera).compacted > 0;
    EXPECT_GT(compactions, 0u);  // the storage order changed on the way
    return map.surfels();
  };
  const std::vector<Surfel> first = fuse_room();
  ASSERT_GT(first.size(), 10'000u);
  for (int run = 1; run < 3; ++run) {
    const std::vector<Surfel> again = fuse_room();
    // The same set of surfels (by key, every field bit for bit), in the same order too.
    EXPECT_EQ(differing_surfels(first, again), 0u) << "run " << run << ": surfels that differ from the first run";
    std::size_t order = 0;
    for (std::size_t i = 0; i < std::min(first.size(), again.size()); ++i) order += first[i].key != again[i].key;
    EXPECT_EQ(order, 0u) << "run " << run << ": surfels in another place of the array";
  }
}

TEST(SurfelMap, CompactionKeepsTheSurfelsAndTheFeedAndPutsEachVoxelTogether) {
  // Living room fused without taking the feed, then compacted by hand: the same surfels (by key,
  // bit for bit), each voxel's surfels one contiguous run, the prediction still that of every surfel
  // (indices relabelled), and the pending feed (which names surfels by index inside) replays to
  // exactly the stable set.
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = 20;
  capture::synth::SyntheticSource room(o);
  SurfelMap map;
  std::unordered_map<std::uint64_t, Disc> replica;
  capture::Frame f;
  for (int i = 0; room.read(f); ++i) {
    map.fuse(f, *f.T_world_camera);
    if (i == 9) replay(map.take_stable_changes(), replica);  // half of it reported: the rest still pending
  }
  const std::vector<Surfel> before = map.surfels();
  map.compact();
  EXPECT_EQ(differing_surfels(before, map.surfels()), 0u);
  auto voxel = [](const Surfel& s) {
    Eigen::Vector3i c;
    for (int a = 0; a < 3; ++a) c[a] = static_cast<int>(std::floor(s.position[a] / 0.25f));
    return c;
  };
  std::set<std::array<int, 3>> done;  // voxels whose run has ended
  std::size_t runs = 0;
  for (std::size_t i = 0; i < map.size(); ++i) {
    const Eigen::Vector3i c = voxel(map.surfels()[i]);
    if (i > 0 && c == voxel(map.surfels()[i - 1])) continue;
    ASSERT_TRUE(done.insert({c.x(), c.y(), c.z()}).second) << "voxel of surfel " << i << " met a second time";
    ++runs;
  }
  EXPECT_GT(runs, 20u);
  EXPECT_LT(runs * 100, map.size());  // voxels hold many surfels each
  std::size_t moved = 0;
  for (std::size_t i = 0; i < map.size(); ++i) moved += map.surfels()[i].key != before[i].key;
  EXPECT_GT(moved, map.size() / 2);  // the order did change
  const capture::Intrinsics k = map.view().k;
  EXPECT_EQ(map.predict(k, *f.T_world_camera, false).index, predict_every_surfel(map, k, *f.T_world_camera));
  replay(map.take_stable_changes(), replica);
  expect_replica_matches(map, replica);
  // Fusing on after the compaction keeps the feed exact.
  capture::synth::SyntheticSource more(o);
  for (int i = 0; i < 5 && more.read(f); ++i) map.fuse(f, *f.T_world_camera);
  replay(map.take_stable_changes(), replica);
  expect_replica_matches(map, replica);
}

TEST(SurfelMap, MovingBalloonsLeaveNoTrailInView) {
  capture::synth::SyntheticOptions o;
  o.scene = "balloon";
  o.frames = 150;  // 5 s: the balloons drift about 2 m
  capture::synth::SyntheticSource source(o);
  SurfelMap map;
  capture::Frame f;
  while (source.read(f)) map.fuse(f, *f.T_world_camera);
  // Stable surfels in the last view must lie on the scene as it is now, not where the balloons were.
  const capture::synth::Scene now = source.scene().at(static_cast<double>(f.timestamp_ns) * 1e-9);
  // "In the last view" at the map's own resolution (its measurement maps'): at the frame's finer
  // one, a surfel occluded in that view would count as seen through.
  const Prediction view = map.predict(map.measure(f).k, *f.T_world_camera, true);
  std::size_t visible = 0, off = 0;
  std::vector<std::uint8_t> seen(map.size(), 0);
  for (const std::int32_t id : view.index) {
    if (id < 0 || seen[static_cast<std::size_t>(id)]) continue;
    seen[static_cast<std::size_t>(id)] = 1;
    ++visible;
    off += distance_to_scene(now, map.surfels()[static_cast<std::size_t>(id)].position.cast<double>()) > 0.05;
  }
  std::printf("balloon: %zu stable surfels in the last view, %zu more than 5 cm off the current scene\n", visible, off);
  ASSERT_GT(visible, 10'000u);
  EXPECT_LT(static_cast<double>(off), 0.01 * static_cast<double>(visible));
}

/// The consumer's side of the change feed: applies one DiscChanges, checking its contract (a key at
/// most once, removed keys were reported before), and returns how many changes it carried.
std::size_t replay(const DiscChanges& c, std::unordered_map<std::uint64_t, Disc>& replica) {
  std::unordered_set<std::uint64_t> seen;
  for (const std::uint64_t k : c.removed) {
    EXPECT_TRUE(seen.insert(k).second) << "key " << k << " twice";
    EXPECT_EQ(replica.erase(k), 1u) << "removed key " << k << " was never upserted";
  }
  for (const auto& [k, d] : c.upserted) {
    EXPECT_TRUE(seen.insert(k).second) << "key " << k << " twice";
    EXPECT_GE(k, 1u);
    replica[k] = d;
  }
  return c.removed.size() + c.upserted.size();
}

/// The replica holds exactly the map's stable surfels, each disc within the feed's tolerances.
void expect_replica_matches(const SurfelMap& map, const std::unordered_map<std::uint64_t, Disc>& replica) {
  std::size_t stable = 0, bad = 0;
  std::unordered_set<std::uint64_t> keys;
  for (const Surfel& s : map.surfels()) {
    ASSERT_TRUE(keys.insert(s.key).second) << "duplicate key " << s.key;
    if (!map.stable(s)) {
      bad += replica.count(s.key);
      continue;
    }
    ++stable;
    const auto it = replica.find(s.key);
    if (it == replica.end()) {
      ++bad;
      continue;
    }
    const Disc& d = it->second;
    const float r = std::min(d.radius_m, s.radius_m);
    bad += (d.center - s.position).norm() > SurfelMap::kFeedMoveFraction * r * 1.0001f ||
           d.normal.dot(s.normal) < std::cos(SurfelMap::kFeedNormalDeg * 3.14159265f / 180.f) - 1e-5f ||
           std::abs(d.radius_m - s.radius_m) > SurfelMap::kFeedRadiusFraction * d.radius_m * 1.0001f;
  }
  EXPECT_EQ(replica.size(), stable);
  EXPECT_EQ(bad, 0u);
}

TEST(SurfelMapFeed, HandMadeFramesReportStableSurfelsOnceAndTheirRemoval) {
  SurfelMap map(pixel_config());
  std::unordered_map<std::uint64_t, Disc> replica;
  EXPECT_TRUE(map.take_stable_changes().empty());
  capture::Frame f = wall_frame(1.0f, 100, 0);
  paint(f, 20, 30, 10, 20, 0.6f);
  for (int i = 0; i < 20; ++i) {
    f.timestamp_ns = i;
    map.fuse(f, kIdentity);
  }
  // First call: the whole stable set, every key once.
  const DiscChanges first = map.take_stable_changes();
  EXPECT_TRUE(first.removed.empty());
  EXPECT_EQ(first.upserted.size(), map.stable_count());
  replay(first, replica);
  expect_replica_matches(map, replica);
  // Nothing changed since: nothing to tell. The same frame again: the reported surfels have
  // converged and move too little to be told again; only newly stable ones (image corners, low α)
  // come.
  EXPECT_TRUE(map.take_stable_changes().empty());
  f.timestamp_ns = 20;
  map.fuse(f, kIdentity);
  const DiscChanges again = map.take_stable_changes();
  EXPECT_TRUE(again.removed.empty());
  for (const auto& [k, d] : again.upserted) EXPECT_EQ(replica.count(k), 0u) << "key " << k << " told again";
  EXPECT_LT(again.upserted.size(), first.upserted.size() / 10);
  replay(again, replica);
  expect_replica_matches(map, replica);
  // The box goes: its surfels are seen through, lose confidence and leave the set.
  std::size_t removed = 0;
  for (int i = 0; i < 10; ++i) {
    map.fuse(wall_frame(1.0f, 100, 21 + i), kIdentity);
    const DiscChanges c = map.take_stable_changes();
    removed += c.removed.size();
    replay(c, replica);
    expect_replica_matches(map, replica);
  }
  EXPECT_EQ(removed, 36u);
  // clear(): everything reported goes.
  map.clear();
  const DiscChanges gone = map.take_stable_changes();
  EXPECT_TRUE(gone.upserted.empty());
  replay(gone, replica);
  EXPECT_TRUE(replica.empty());
}

/// Fuses `frames` with ground-truth poses, taking the changes every `take_every` frames, and checks
/// the replica against the map after each take. Returns the mean changes per take.
double replay_source(capture::FrameSource& source, FusionConfig cfg, int take_every, std::size_t max_frames,
                     std::size_t* evicted = nullptr) {
  SurfelMap map(cfg);
  std::unordered_map<std::uint64_t, Disc> replica;
  capture::Frame f;
  std::size_t changes = 0, takes = 0, frames = 0;
  while (frames < max_frames && source.read(f)) {
    const auto st = map.fuse(f, *f.T_world_camera);
    if (evicted) *evicted += st.evicted;
    if (++frames % static_cast<std::size_t>(take_every) != 0) continue;
    changes += replay(map.take_stable_changes(), replica);
    ++takes;
    expect_replica_matches(map, replica);
    if (::testing::Test::HasFailure()) break;
  }
  EXPECT_GT(replica.size(), 1000u);
  return static_cast<double>(changes) / static_cast<double>(std::max<std::size_t>(takes, 1));
}

TEST(SurfelMapFeed, ReplayedFeedEqualsTheStableSetOnRedkitchen) {
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.pose.txt");
  capture::SourceConfig sc;
  sc.type = "frames";
  sc.path = fovea::test::data_dir() + "/redkitchen";
  sc.realtime = false;
  auto source = capture::make_source(sc);
  const double per_frame = replay_source(*source, FusionConfig{}, 1, 25);
  std::printf("redkitchen: %.0f feed changes per frame\n", per_frame);
  RecordProperty("feed_changes_per_frame", std::to_string(per_frame));
}

TEST(SurfelMapFeed, ReplayedFeedEqualsTheStableSetUnderEvictionAndMovingObjects) {
  // Living room with a small memory cap (eviction), changes taken every 3rd frame (coalescing).
  capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = 30;
  capture::synth::SyntheticSource room(o);
  FusionConfig cfg;
  cfg.max_surfels = 40'000;
  std::size_t evicted = 0;
  replay_source(room, cfg, 3, 30, &evicted);
  EXPECT_GT(evicted, 0u);
  // Balloons: surfels seen through leave the set.
  o.scene = "balloon";
  o.frames = 45;
  capture::synth::SyntheticSource balloon(o);
  replay_source(balloon, FusionConfig{}, 1, 45);
}

}  // namespace
}  // namespace fovea::server::fusion
