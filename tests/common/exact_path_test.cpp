// The exact path (Foveator::run: partition, d0, voxel-centroid sampling) against a straightforward
// implementation of the same rules: one classify() call and one push_back per point into region
// clouds, then a hash map of voxels per region. Both add each voxel's points in input order, so the
// frames must be equal to the bit: the same d0, the same points per region, the same voxels in the
// same order with the same centroids and colours.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <random>
#include <unordered_map>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/cloud_tiles.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/common/sampling.hpp"
#include "fovea_test_data.hpp"

namespace fovea {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

Profile profile(const std::string& name) { return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml"); }

PartitionResult reference_partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer,
                                    double fovea_deg) {
  const ConeClassifier cone(ray, outer, fovea_deg);
  PartitionResult r;
  r.regions.resize(cone.regions());
  double sx = 0, sy = 0, sz = 0;
  for (const Point& p : cloud) {
    bool in_fovea;
    r.regions[cone.classify(p, in_fovea)].push_back(p);
    if (in_fovea) {
      ++r.fovea_cone_points;
      sx += p.x, sy += p.y, sz += p.z;
    }
  }
  r.fovea_cone_sum = {sx, sy, sz};
  return r;
}

/// Voxel index floor(c · float(1 / v)) in float, clamped to the int32 range, as pcl::VoxelGrid.
std::int32_t cell(float c, float inv) {
  return static_cast<std::int32_t>(std::floor(std::clamp(c * inv, -2147483520.f, 2147483520.f)));
}

Cloud reference_sample(std::span<const Point> cloud, double voxel_m) {
  if (!(voxel_m > 0)) return Cloud(cloud.begin(), cloud.end());
  struct Acc {
    double x = 0, y = 0, z = 0;
    std::uint64_t r = 0, g = 0, b = 0, n = 0;
  };
  struct KeyHash {
    std::size_t operator()(const std::tuple<std::int32_t, std::int32_t, std::int32_t>& k) const {
      return std::hash<std::int64_t>()((std::int64_t(std::get<0>(k)) * 73856093) ^ (std::int64_t(std::get<1>(k)) * 19349663) ^
                                       (std::int64_t(std::get<2>(k)) * 83492791));
    }
  };
  const float inv = static_cast<float>(1.0 / voxel_m);
  std::unordered_map<std::tuple<std::int32_t, std::int32_t, std::int32_t>, std::size_t, KeyHash> index;
  std::vector<Acc> acc;
  for (const Point& p : cloud) {
    const auto [it, fresh] = index.try_emplace({cell(p.x, inv), cell(p.y, inv), cell(p.z, inv)}, acc.size());
    if (fresh) acc.emplace_back();
    Acc& a = acc[it->second];
    a.x += p.x, a.y += p.y, a.z += p.z, a.r += p.r, a.g += p.g, a.b += p.b, ++a.n;
  }
  Cloud out;
  for (const Acc& a : acc) {
    const double n = static_cast<double>(a.n);
    out.push_back({static_cast<float>(a.x / n), static_cast<float>(a.y / n), static_cast<float>(a.z / n),
                   static_cast<std::uint8_t>((a.r + a.n / 2) / a.n), static_cast<std::uint8_t>((a.g + a.n / 2) / a.n),
                   static_cast<std::uint8_t>((a.b + a.n / 2) / a.n), 255});
  }
  return out;
}

void expect_same_points(const Cloud& a, const Cloud& b) {
  ASSERT_EQ(a.size(), b.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < a.size(); ++i) differ += !(a[i] == b[i]);
  EXPECT_EQ(differ, 0u) << "of " << a.size() << " points";
}

/// Foveator::run against the reference on `map` for each profile and gaze.
void expect_like_reference(const Cloud& map, const std::vector<GazeRay>& gazes) {
  Foveator foveator;  // reused, as the server reuses it: stale state must not leak into a frame
  for (const char* name : {"F0", "F1", "F2", "F3", "FREF"}) {
    const Profile p = profile(name);
    std::vector<double> outer;
    for (const RegionSpec& r : p.regions) outer.push_back(r.outer_deg);
    for (std::size_t g = 0; g < gazes.size(); ++g) {
      SCOPED_TRACE(std::string(name) + " gaze " + std::to_string(g));
      const FoveatedFrame& f = foveator.run(map, gazes[g], p);
      const PartitionResult part = reference_partition(map, gazes[g], outer, kRetinalRegions[0].outer_deg);
      const D0 d0 = fovea_distance(part, map, gazes[g], nullptr);
      EXPECT_EQ(f.d0.d0_m, d0.d0_m);
      EXPECT_EQ(f.d0.source, d0.source);
      EXPECT_EQ(f.points_in, map.size());
      ASSERT_EQ(f.regions.size(), p.regions.size());
      std::size_t sampled = 0;
      for (std::size_t k = 0; k < p.regions.size(); ++k) {
        SCOPED_TRACE(p.regions[k].name);
        const FoveatedRegion& r = f.regions[k];
        EXPECT_EQ(r.spec, &p.regions[k]);
        EXPECT_EQ(r.voxel_size_m, region_voxel_m(p, p.regions[k], d0.d0_m));
        EXPECT_EQ(r.points_in, part.regions[k].size());
        expect_same_points(r.points, reference_sample(part.regions[k], r.voxel_size_m));
        sampled += r.voxel_size_m > 0 && r.points.size() > 100;
      }
      if (std::string(name) != "FREF") {
        EXPECT_GE(sampled, 1u);  // the comparison covered real sampling (FREF samples nothing)
      }
    }
  }
}

const std::vector<GazeRay>& office_gazes() {
  static const std::vector<GazeRay> g = {
      {Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)},
      {Eigen::Vector3d::Zero(), Eigen::Vector3d(-0.35, 0.2, 1.0)},
      {Eigen::Vector3d(0.4, -0.2, -0.5), Eigen::Vector3d(0.2, 0.3, 1.0)},
      {Eigen::Vector3d(0.0, 0.0, 2.0), Eigen::Vector3d(0.0, 0.0, 1.0)},   // eye inside the room
      {Eigen::Vector3d(0.3, 0.1, 6.0), Eigen::Vector3d(-0.1, 0.0, -1.0)},  // looking back at the camera
      {Eigen::Vector3d(0.0, 0.0, 0.0), Eigen::Vector3d(0.0, 0.0, -1.0)},  // every point behind the eye
  };
  return g;
}

TEST(ExactPath, FramesEqualTheReferenceOnOffice1) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  expect_like_reference(load_cloud(path), office_gazes());
}

TEST(ExactPath, FramesEqualTheReferenceOnAShiftedTiledMap) {
  // Negative coordinates (voxel and block indices below zero) and four copies side by side.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  Cloud map = tile_cloud(load_cloud(path), 2, 2);
  for (Point& p : map) p.x -= 4.3f, p.y -= 1.7f, p.z -= 3.1f;
  const std::vector<GazeRay> gazes = {
      {Eigen::Vector3d(-4.3, -1.7, -3.1), Eigen::Vector3d(0.1, 0.05, 1.0)},
      {Eigen::Vector3d(-1.0, -1.0, -1.0), Eigen::Vector3d(-0.5, 0.1, 0.4)},
  };
  expect_like_reference(map, gazes);
}

TEST(ExactPath, BatchClassificationMatchesThePerPointRuleOnBoundaries) {
  // Points on and a hair either side of every bound (and of the fovea cone), from oblique eyes and
  // gazes, in groups of four and more so that the vector path sees them: classify(span) must give
  // every point the region (and fovea flag) classify(point) gives it.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1, 1);
  const std::vector<double> outer = {3, 5, 8, 18, 30, 60, 90, 180};
  for (int trial = 0; trial < 8; ++trial) {
    const Eigen::Vector3d eye(u(rng), u(rng), u(rng));
    const Eigen::Vector3d dir = Eigen::Vector3d(u(rng), u(rng), 1.0 + u(rng)).normalized();
    const GazeRay ray{eye, dir * (0.5 + trial)};  // not unit
    const Eigen::Vector3d e1 = dir.unitOrthogonal(), e2 = dir.cross(e1);
    Cloud pts;
    for (double bound : {3.0, 5.0, 8.0, 18.0, 30.0, 60.0, 89.999}) {
      for (double off : {-1e-6, -1e-7, 0.0, 1e-7, 1e-6}) {
        for (int a = 0; a < 7; ++a) {
          const double az = 0.9 * a + 0.1 * trial, depth = 0.3 + 0.7 * a;
          const Eigen::Vector3d q = eye + depth * dir + depth * std::tan((bound + off) * kDeg) *
                                                            (std::cos(az) * e1 + std::sin(az) * e2);
          pts.push_back({float(q.x()), float(q.y()), float(q.z()), std::uint8_t(a), 0, 0, 255});
        }
      }
    }
    pts.push_back({float(eye.x()), float(eye.y()), float(eye.z()), 0, 0, 0, 255});  // at the eye
    const Eigen::Vector3d behind = eye - dir;
    pts.push_back({float(behind.x()), float(behind.y()), float(behind.z()), 0, 0, 0, 255});
    const ConeClassifier cone(ray, outer);
    ConeLabels labels;
    cone.classify(pts, labels);
    ASSERT_EQ(labels.labels.size(), pts.size());
    std::size_t n_fovea = 0;
    double sx = 0, sy = 0, sz = 0;
    std::vector<int> seen(outer.size(), 0);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      bool in_fovea;
      const std::uint8_t k = cone.classify(pts[i], in_fovea);
      EXPECT_EQ(labels.labels[i], k) << "trial " << trial << " point " << i;
      ++seen[k];
      if (in_fovea) ++n_fovea, sx += pts[i].x, sy += pts[i].y, sz += pts[i].z;
    }
    EXPECT_EQ(labels.fovea_cone_points, n_fovea);
    EXPECT_EQ(labels.fovea_cone_sum, Eigen::Vector3d(sx, sy, sz));
    for (std::size_t k = 0; k + 1 < outer.size(); ++k) EXPECT_GT(seen[k], 0) << "region " << k;
    // partition() keeps every region's points in input order.
    const PartitionResult got = partition(pts, ray, outer), want = reference_partition(pts, ray, outer, 5.0);
    ASSERT_EQ(got.regions.size(), want.regions.size());
    for (std::size_t k = 0; k < got.regions.size(); ++k) expect_same_points(got.regions[k], want.regions[k]);
    EXPECT_EQ(got.fovea_cone_points, want.fovea_cone_points);
    EXPECT_EQ(got.fovea_cone_sum, want.fovea_cone_sum);
  }
}

TEST(ExactPath, SamplerMatchesTheReferenceFromFineToCoarseAndAtTheClamp) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-3, 3);
  std::uniform_int_distribution<int> c(0, 255);
  Cloud pts(20000);
  for (Point& p : pts) p = {u(rng), u(rng), u(rng), std::uint8_t(c(rng)), std::uint8_t(c(rng)), std::uint8_t(c(rng)), 255};
  for (int i = 0; i < 200; ++i) pts[i].x = i % 2 ? 3e9f : -3e9f;  // beyond ±2^31 voxels: the edge voxel
  VoxelSampler sampler, portable;
  portable.set_portable(true);  // the form that runs where AVX2 does not
  for (double v : {1e-9, 0.004, 0.05, 0.3, 2.0, 100.0}) {
    SCOPED_TRACE("voxel " + std::to_string(v));
    const Cloud want = reference_sample(pts, v);
    for (VoxelSampler* s : {&sampler, &portable}) {
      Cloud out;
      s->sample(pts, v, out);
      expect_same_points(out, want);
      // In pieces, as Foveator::run hands a region's runs over: the same result.
      s->open(v);
      for (std::size_t i = 0; i < pts.size(); i += 777) s->put(std::span(pts).subspan(i, std::min<std::size_t>(777, pts.size() - i)));
      s->close(out);
      expect_same_points(out, want);
    }
  }
}

TEST(ExactPath, BothSamplerFormsMatchTheReferenceOnOffice1) {
  // A real cloud in depth-image order (blocks revisited row after row, long runs in one voxel), at
  // the voxel sizes the profiles give it, in pieces of varying length; both forms of the sampler
  // against the reference, one sampler of each reused across sizes as the Foveator reuses them.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud map = load_cloud(path);
  VoxelSampler vector_form, portable;
  portable.set_portable(true);
  for (double v : {0.003, 0.0107, 0.035, 0.11}) {
    SCOPED_TRACE("voxel " + std::to_string(v));
    const Cloud want = reference_sample(map, v);
    for (VoxelSampler* s : {&vector_form, &portable}) {
      Cloud out;
      s->open(v);
      for (std::size_t i = 0, len = 1; i < map.size(); i += len, len = len * 7 % 4093 + 1)
        s->put(std::span(map).subspan(i, std::min(len, map.size() - i)));
      s->close(out);
      expect_same_points(out, want);
    }
  }
}

TEST(ExactPath, D0FromTheMapsKnownSumIsTheOneTheFrameSumsItself) {
  // No point in the fovea cone and no gaze hit: d0 is the distance to the whole map's centroid
  // (Eq. 10's last fallback). A map that many frames foveate hands its position sum over
  // (MapSnapshot::points_sum) instead of summing it each frame: the same frame, bit for bit.
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(-2, 2);
  Cloud map(30000);
  for (Point& p : map) p = {u(rng), u(rng), 3.0f + u(rng), 120, 60, 30, 255};  // all in front (+z)
  const GazeRay away{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.05, 0.02, -1.0)};  // every point behind the eye
  const Profile f2 = profile("F2");
  Foveator summing, given;
  const FoveatedFrame& a = summing.run(map, away, f2);
  const Eigen::Vector3d sum = cloud_position_sum(map);
  const FoveatedFrame& b = given.run(map, away, f2, nullptr, &sum);
  ASSERT_EQ(a.d0.source, D0Source::cloud_centroid);
  EXPECT_EQ(b.d0.source, D0Source::cloud_centroid);
  EXPECT_EQ(a.d0.d0_m, b.d0.d0_m);
  ASSERT_EQ(a.regions.size(), b.regions.size());
  for (std::size_t k = 0; k < a.regions.size(); ++k) {
    EXPECT_EQ(a.regions[k].voxel_size_m, b.regions[k].voxel_size_m) << "region " << k;
    expect_same_points(a.regions[k].points, b.regions[k].points);
  }
  // The sum given is the one used: another sum moves d0.
  const Eigen::Vector3d shifted = sum + Eigen::Vector3d(0, 0, static_cast<double>(map.size()));
  EXPECT_NE(given.run(map, away, f2, nullptr, &shifted).d0.d0_m, a.d0.d0_m);
  // With a fovea point or a gaze hit the sum is not consulted.
  const Eigen::Vector3d hit(0, 0, -2);
  EXPECT_EQ(given.run(map, away, f2, &hit, &shifted).d0.source, D0Source::gaze_hit);
}

}  // namespace
}  // namespace fovea
