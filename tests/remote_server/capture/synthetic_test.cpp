// The synthetic source against the scene's analytic geometry: rendered depth equals the analytic
// ray/box and ray/sphere intersections without noise, and stays within the noise model's bounds
// (with the model's statistics and dropouts) with it. Determinism, poses and the camera path too.
#include "fovea/server/capture/synthetic.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <limits>
#include <set>

#include "capture_test_util.hpp"

namespace fovea::server::capture::synth {
namespace {

using test::small_synthetic;

struct AnalyticHit {
  double z = 0;                                 ///< depth along the optical axis, 0 = nothing
  Eigen::Vector3d n = Eigen::Vector3d::Zero();  ///< unit normal at the hit
  int prim = -1;                                ///< box index, or boxes + sphere index
};

/// Nearest intersection of o + t·d (t > 1e-3) with the scene's boxes and spheres, computed
/// independently of Embree (slabs in each box's frame, the quadratic for spheres).
AnalyticHit intersect(const Scene& s, const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  double best = std::numeric_limits<double>::infinity();
  Eigen::Vector3d best_n = Eigen::Vector3d::Zero();
  int best_prim = -1, prim = -1;
  for (const Box& b : s.boxes) {
    ++prim;
    const Eigen::Matrix3d R = Eigen::AngleAxisd(b.yaw_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const Eigen::Vector3d q = R.transpose() * (o - b.center_m), dl = R.transpose() * d;
    double tmin = -std::numeric_limits<double>::infinity(), tmax = std::numeric_limits<double>::infinity();
    int axis_min = 0, axis_max = 0;
    for (int a = 0; a < 3; ++a) {
      double t1 = (-b.half_extent_m[a] - q[a]) / dl[a], t2 = (b.half_extent_m[a] - q[a]) / dl[a];
      if (t1 > t2) std::swap(t1, t2);
      if (t1 > tmin) tmin = t1, axis_min = a;
      if (t2 < tmax) tmax = t2, axis_max = a;
    }
    if (tmax < tmin) continue;
    double t;
    int axis;
    if (tmin > 1e-3) {
      t = tmin, axis = axis_min;
    } else if (tmax > 1e-3) {
      t = tmax, axis = axis_max;
    } else {
      continue;
    }
    if (t < best) {
      best = t;
      best_prim = prim;
      Eigen::Vector3d nl = Eigen::Vector3d::Zero();
      nl[axis] = 1;
      best_n = R * nl;
    }
  }
  for (const Sphere& sp : s.spheres) {
    ++prim;
    const Eigen::Vector3d oc = o - sp.center_m;
    const double a = d.squaredNorm(), b = oc.dot(d), c = oc.squaredNorm() - sp.radius_m * sp.radius_m;
    const double disc = b * b - a * c;
    if (disc < 0) continue;
    const double r = std::sqrt(disc);
    double t = (-b - r) / a;
    if (t <= 1e-3) t = (-b + r) / a;
    if (t <= 1e-3 || t >= best) continue;
    best = t;
    best_prim = prim;
    best_n = (o + t * d - sp.center_m).normalized();
  }
  AnalyticHit h;
  if (std::isfinite(best)) {
    h.z = best;  // d = R·(x, y, 1): t is the camera-frame z
    h.n = best_n;
    h.prim = best_prim;
  }
  return h;
}

struct AnalyticImage {
  std::vector<double> z, theta;
  std::vector<int> prim;
};

AnalyticImage analytic_image(const SyntheticSource& src, const Frame& f) {
  const Scene s = src.scene().at(static_cast<double>(f.timestamp_ns) * 1e-9);
  const Intrinsics& k = f.intrinsics;
  const Eigen::Isometry3d& T = *f.T_world_camera;
  AnalyticImage img;
  img.z.resize(f.pixels());
  img.theta.resize(f.pixels());
  img.prim.resize(f.pixels());
  for (int v = 0; v < k.height; ++v) {
    for (int u = 0; u < k.width; ++u) {
      const Eigen::Vector3d d = T.linear() * k.ray(u, v);
      const AnalyticHit h = intersect(s, T.translation(), d);
      const std::size_t i = static_cast<std::size_t>(v) * k.width + u;
      img.z[i] = h.z;
      img.prim[i] = h.prim;
      img.theta[i] = h.z > 0 ? std::acos(std::min(1.0, std::abs(h.n.dot(d.normalized())))) : 0.0;
    }
  }
  return img;
}

/// True when one of pixel i's 8 neighbours sees another primitive: at such a boundary a ray that
/// grazes an edge may correctly hit either surface (float rounding decides).
bool near_silhouette(const AnalyticImage& a, int W, int H, std::size_t i) {
  const int u = static_cast<int>(i % W), v = static_cast<int>(i / W);
  for (int dv = -1; dv <= 1; ++dv)
    for (int du = -1; du <= 1; ++du) {
      const int uu = u + du, vv = v + dv;
      if (uu < 0 || vv < 0 || uu >= W || vv >= H) continue;
      if (a.prim[static_cast<std::size_t>(vv) * W + uu] != a.prim[i]) return true;
    }
  return false;
}

TEST(AnalyticIntersect, HandComputedBoxAndSphere) {
  Scene s;
  s.boxes.push_back({{0, 0, -5}, {1, 1, 1}, 0.0, 0, -1});
  s.spheres.push_back({{0, 0, -2}, 0.5, 0, -1});
  EXPECT_NEAR(intersect(s, {0, 0, 0}, {0, 0, -1}).z, 1.5, 1e-12);    // sphere in front
  EXPECT_NEAR(intersect(s, {0.8, 0, 0}, {0, 0, -1}).z, 4.0, 1e-12);  // misses the sphere
  s.boxes[0].yaw_rad = M_PI / 4;                                     // corner towards the eye
  EXPECT_NEAR(intersect(s, {0.8, 0, 0}, {0, 0, -1}).z, 5.0 - std::sqrt(2.0) + 0.8, 1e-9);
}

class SceneGeometry : public ::testing::TestWithParam<const char*> {};

TEST_P(SceneGeometry, NoiseFreeDepthEqualsAnalyticGeometry) {
  auto o = small_synthetic(GetParam(), 0, /*noise=*/false, 320, 240);
  SyntheticSource src(o);
  for (std::uint64_t index : {0ull, 131ull, 407ull, 650ull}) {
    Frame f;
    src.render(index, f);
    const AnalyticImage a = analytic_image(src, f);
    std::size_t compared = 0, silhouette_mismatch = 0;
    for (std::size_t i = 0; i < f.pixels(); ++i) {
      ASSERT_GT(a.z[i], 0) << "the room is closed: every ray hits something";
      const double got = f.depth_m[i];
      if (std::abs(got - a.z[i]) <= 2e-4 + 1e-5 * a.z[i]) {
        ++compared;
        continue;
      }
      ASSERT_TRUE(near_silhouette(a, f.width(), f.height(), i))
          << GetParam() << " frame " << index << " pixel " << i % f.width() << "," << i / f.width() << ": rendered "
          << got << " m, analytic " << a.z[i] << " m";
      ++silhouette_mismatch;
    }
    EXPECT_LT(silhouette_mismatch, f.pixels() / 200) << "too many edge pixels disagree";
    EXPECT_GT(compared, f.pixels() * 99 / 100);
  }
}

TEST_P(SceneGeometry, NoisyDepthStaysWithinTheNoiseModel) {
  auto o = small_synthetic(GetParam(), 0, /*noise=*/true, 320, 240);
  SyntheticSource src(o);
  const NoiseModel& nm = src.options().noise;
  Frame f;
  src.render(200, f);
  const AnalyticImage a = analytic_image(src, f);
  std::size_t valid = 0, checked = 0;
  for (std::size_t i = 0; i < f.pixels(); ++i) {
    const double z = f.depth_m[i];
    if (z == 0) continue;
    ++valid;
    if (near_silhouette(a, f.width(), f.height(), i)) continue;
    ++checked;
    EXPECT_GE(a.z[i], nm.min_depth_m - 1e-6);
    EXPECT_LE(a.z[i], nm.max_depth_m + 1e-6);
    // The model's bound: |n| <= 2√3 standard deviations plus half a disparity step.
    ASSERT_LE(std::abs(z - a.z[i]), nm.max_error_m(a.z[i], a.theta[i]) + 2e-4)
        << GetParam() << " pixel " << i % f.width() << "," << i / f.width() << " exact " << a.z[i] << " theta "
        << a.theta[i];
  }
  EXPECT_GT(valid, f.pixels() * 3 / 4);
  EXPECT_GT(checked, f.pixels() * 2 / 3);
}

INSTANTIATE_TEST_SUITE_P(Scenes, SceneGeometry, ::testing::Values("living_room", "office", "balloon"));

/// Colour PSNR (dB) of b against a, 8-bit.
double psnr(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  double se = 0;
  for (std::size_t i = 0; i < a.size(); ++i) se += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
  return se == 0 ? 99.0 : 10 * std::log10(255.0 * 255.0 / (se / static_cast<double>(a.size())));
}

TEST_P(SceneGeometry, ScanConversionMatchesTheEmbreeRayCaster) {
  // The default renderer (scan conversion) against Embree ray casting of the same scene, 640×480.
  auto o = small_synthetic(GetParam(), 0, /*noise=*/false, 640, 480);
  auto ref = o;
  ref.renderer = Renderer::kEmbree;
  SyntheticSource fast(o), slow(ref);
  for (std::uint64_t index : {0ull, 333ull, 777ull}) {
    Frame a, b;
    fast.render(index, a);
    slow.render(index, b);
    const std::vector<float> nfast = fast.last_aux().normal_world, nslow = slow.last_aux().normal_world;
    std::size_t same_surface = 0, close = 0;
    double max_err = 0;
    for (std::size_t i = 0; i < a.pixels(); ++i) {
      ASSERT_GT(a.depth_m[i], 0.f) << "the room is closed";
      const Eigen::Vector3f na(&nfast[3 * i]), nb(&nslow[3 * i]);
      if (na.dot(nb) < 0.999f || std::abs(a.depth_m[i] - b.depth_m[i]) > 1e-3f * b.depth_m[i]) continue;
      ++same_surface;  // the same surface (edges may go either way)
      const double e = std::abs(a.depth_m[i] - b.depth_m[i]);
      max_err = std::max(max_err, e);
      close += e <= 2e-6 * b.depth_m[i] + 1e-6;
    }
    std::cout << GetParam() << " frame " << index << ": " << a.pixels() - same_surface
              << " pixels see another surface, max depth difference elsewhere " << max_err * 1e6
              << " um, colour PSNR " << psnr(b.rgb, a.rgb) << " dB\n";
    EXPECT_GT(same_surface, a.pixels() * 998 / 1000) << "only silhouette pixels may differ";
    EXPECT_GT(close, same_surface * 999 / 1000) << "float rounding only";
    EXPECT_LT(max_err, 1e-4);
    EXPECT_GT(psnr(b.rgb, a.rgb), 35.0);
  }
  // With the noise model on, the same frame draws the same noise: depth differs only where the
  // exact depths' rounding differs (a disparity step) or at silhouettes.
  o.noise.enabled = ref.noise.enabled = true;
  SyntheticSource fast_n(o), slow_n(ref);
  Frame a, b;
  fast_n.render(333, a);
  slow_n.render(333, b);
  std::size_t same = 0;
  for (std::size_t i = 0; i < a.pixels(); ++i) same += a.depth_m[i] == b.depth_m[i];
  EXPECT_GT(same, a.pixels() * 99 / 100);
}

TEST(NoiseModel, ResidualStatisticsAndDropoutsFollowTheModel) {
  const NoiseModel nm;
  // Bins of exact depth: residual RMS against the model's sqrt(σ² + step²/12).
  const double edges[] = {0.5, 2.0, 3.0, 4.0, 6.0};
  double sum_sq[4] = {}, model_sq[4] = {};
  std::size_t count[4] = {};
  std::size_t grazing_total = 0, grazing_dropped = 0, edge_total = 0, edge_dropped = 0, plain_dropped = 0,
              plain_total = 0;
  double grazing_expected = 0;
  for (int k = 0; k < 6; ++k) {
    SyntheticSource src(small_synthetic(kSceneNames[k % 3], 0, true, 640, 480));
    Frame f;
    src.render(k * 150, f);
    const RenderAux& aux = src.last_aux();
    const int W = f.width(), H = f.height();
    for (int v = 0; v < H; ++v) {
      for (int u = 0; u < W; ++u) {
        const std::size_t i = static_cast<std::size_t>(v) * W + u;
        const double z0 = aux.exact_depth_m[i], th = aux.incidence_rad[i];
        if (z0 < nm.min_depth_m || z0 > nm.max_depth_m) {
          EXPECT_EQ(f.depth_m[i], 0.f);
          continue;
        }
        const double jump = nm.edge_jump_m + nm.edge_jump_rel * z0;
        bool edge = false;
        if (u > 0 && std::abs(aux.exact_depth_m[i - 1] - z0) > jump) edge = true;
        if (u + 1 < W && std::abs(aux.exact_depth_m[i + 1] - z0) > jump) edge = true;
        if (v > 0 && std::abs(aux.exact_depth_m[i - W] - z0) > jump) edge = true;
        if (v + 1 < H && std::abs(aux.exact_depth_m[i + W] - z0) > jump) edge = true;
        const double th_deg = th * 180 / M_PI;
        const bool dropped = f.depth_m[i] == 0.f;
        if (th_deg > nm.grazing_start_deg) {
          ++grazing_total;
          grazing_dropped += dropped;
          grazing_expected +=
              std::min(1.0, (th_deg - nm.grazing_start_deg) / (nm.grazing_full_deg - nm.grazing_start_deg));
          continue;
        }
        if (edge) {
          ++edge_total;
          edge_dropped += dropped;
          continue;
        }
        ++plain_total;
        plain_dropped += dropped;
        if (dropped || th_deg > 45) continue;
        for (int b = 0; b < 4; ++b) {
          if (z0 >= edges[b] && z0 < edges[b + 1]) {
            const double r = f.depth_m[i] - z0, s = nm.sigma_m(z0, th), q = nm.quantization_step_m(z0);
            sum_sq[b] += r * r;
            model_sq[b] += s * s + q * q / 12;
            ++count[b];
          }
        }
      }
    }
  }
  EXPECT_EQ(plain_dropped, 0u) << "no dropouts away from edges and grazing angles";
  ASSERT_GT(edge_total, 1000u);
  EXPECT_NEAR(static_cast<double>(edge_dropped) / edge_total, nm.edge_dropout, 0.05);
  ASSERT_GT(grazing_total, 200u);
  EXPECT_NEAR(static_cast<double>(grazing_dropped) / grazing_total, grazing_expected / grazing_total, 0.08);
  int bins_used = 0;
  for (int b = 0; b < 4; ++b) {
    if (count[b] < 2000) continue;
    ++bins_used;
    const double ratio = std::sqrt(sum_sq[b] / model_sq[b]);
    EXPECT_GT(ratio, 0.85) << "bin " << edges[b] << "-" << edges[b + 1] << " m";
    EXPECT_LT(ratio, 1.15) << "bin " << edges[b] << "-" << edges[b + 1] << " m";
  }
  EXPECT_GE(bins_used, 2);
  // Noise grows with depth (Kinect: quadratically).
  for (int b = 0; b < 4; ++b)
    std::cout << "bin " << edges[b] << "-" << edges[b + 1] << " m: " << count[b] << " pixels, rms "
              << std::sqrt(sum_sq[b] / std::max<std::size_t>(1, count[b])) << " m, model "
              << std::sqrt(model_sq[b] / std::max<std::size_t>(1, count[b])) << " m\n";
  ASSERT_GT(count[0], 2000u);
  ASSERT_GT(count[3], 2000u);
  EXPECT_GT(sum_sq[3] / count[3], 4 * sum_sq[0] / count[0]);
}

TEST(NoiseModel, SwitchedOffGivesExactDepthAndColourWithoutNoise) {
  auto on = small_synthetic("office", 0, true);
  auto off = small_synthetic("office", 0, false);
  SyntheticSource a(on), b(off);
  Frame fa, fb;
  a.render(10, fa);
  b.render(10, fb);
  EXPECT_NE(fa.depth_m, fb.depth_m);
  for (std::size_t i = 0; i < fb.pixels(); ++i) ASSERT_EQ(fb.depth_m[i], b.last_aux().exact_depth_m[i]);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < fa.rgb.size(); ++i) differ += fa.rgb[i] != fb.rgb[i];
  EXPECT_GT(differ, fa.rgb.size() / 4) << "colour noise is on in one and off in the other";
}

TEST(SyntheticSource, DeterministicForASeedWhateverTheThreadCount) {
  auto o1 = small_synthetic("balloon", 0, true);
  auto o2 = o1;
  o2.threads = 2;
  auto o3 = o1;
  o3.seed = 99;
  SyntheticSource s1(o1), s2(o2), s3(o3);
  Frame a, b, c;
  s1.render(77, a);
  s2.render(77, b);
  s3.render(77, c);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_EQ(a.depth_m, b.depth_m);
  EXPECT_EQ(a.timestamp_ns, b.timestamp_ns);
  EXPECT_NE(a.depth_m, c.depth_m) << "another seed gives other noise";
  EXPECT_TRUE(a.T_world_camera->isApprox(*c.T_world_camera)) << "the camera path does not depend on the seed";
}

TEST(SyntheticSource, SequenceRewindAndTimestamps) {
  SyntheticSource src(small_synthetic("living_room", 4, true));
  const SourceInfo info = src.info();
  EXPECT_EQ(info.type, "synthetic");
  ASSERT_TRUE(info.frame_count);
  EXPECT_EQ(*info.frame_count, 4u);
  EXPECT_TRUE(info.has_ground_truth);
  std::vector<Frame> first;
  while (auto f = src.next()) first.push_back(std::move(*f));
  ASSERT_EQ(first.size(), 4u);
  for (std::size_t i = 0; i < first.size(); ++i) {
    EXPECT_EQ(first[i].index, i);
    EXPECT_EQ(first[i].timestamp_ns, static_cast<std::int64_t>((i * 1000000000ull / 30 + 500) / 1000 * 1000));
    EXPECT_EQ(first[i].width(), 160);
    EXPECT_EQ(first[i].rgb.size(), 160u * 120 * 3);
    ASSERT_TRUE(first[i].T_world_camera);
  }
  src.rewind();
  Frame again;
  ASSERT_TRUE(src.read(again));
  EXPECT_EQ(again.depth_m, first[0].depth_m);
  EXPECT_EQ(again.rgb, first[0].rgb);
}

TEST(SyntheticSource, ColourIsTexturedNotFlat) {
  for (const char* scene : kSceneNames) {
    SyntheticSource src(small_synthetic(scene, 0, /*noise=*/false, 320, 240));
    Frame f;
    src.render(90, f);
    std::set<std::uint32_t> colours;
    for (std::size_t i = 0; i < f.pixels(); ++i)
      colours.insert(f.rgb[3 * i] << 16 | f.rgb[3 * i + 1] << 8 | f.rgb[3 * i + 2]);
    EXPECT_GT(colours.size(), 1000u) << scene;
    // Nearly every 16×16 block varies (procedural textures and shading, no flat patches).
    int blocks = 0, varied = 0;
    for (int by = 0; by + 16 <= f.height(); by += 16)
      for (int bx = 0; bx + 16 <= f.width(); bx += 16) {
        ++blocks;
        const std::size_t i0 = (static_cast<std::size_t>(by) * f.width() + bx) * 3;
        bool diff = false;
        for (int y = 0; y < 16 && !diff; ++y)
          for (int x = 0; x < 16 && !diff; ++x) {
            const std::size_t i = (static_cast<std::size_t>(by + y) * f.width() + bx + x) * 3;
            diff = f.rgb[i] != f.rgb[i0] || f.rgb[i + 1] != f.rgb[i0 + 1] || f.rgb[i + 2] != f.rgb[i0 + 2];
          }
        varied += diff;
      }
    EXPECT_GT(varied, blocks * 95 / 100) << scene;
  }
}

TEST(Trajectory, SmoothClosedRigidAndInsideTheFreeSpace) {
  for (const char* name : kSceneNames) {
    const Scene s = make_scene(name, 1);
    const Trajectory& tr = s.trajectory;
    Eigen::Isometry3d prev = tr.T_world_camera(0);
    EXPECT_TRUE(prev.isApprox(tr.T_world_camera(tr.period_s), 1e-9)) << name << ": the path is closed";
    for (int k = 1; k <= 30 * 30; ++k) {
      const double t = k / 30.0;
      const Eigen::Isometry3d T = tr.T_world_camera(t);
      const Eigen::Matrix3d R = T.linear();
      ASSERT_LT((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 1e-12);
      ASSERT_NEAR(R.determinant(), 1.0, 1e-12);
      EXPECT_NEAR(R.col(0).y(), 0.0, 1e-12) << "no roll: camera x stays horizontal";
      EXPECT_LT(R.col(1).y(), -0.5) << name << ": camera y (image down) points down in the y-up world";
      const double step = (T.translation() - prev.translation()).norm();
      const double turn = Eigen::AngleAxisd(prev.linear().transpose() * R).angle();
      EXPECT_LT(step, 0.02) << name << " t=" << t;
      EXPECT_LT(turn, 1.5 * M_PI / 180) << name << " t=" << t;
      const Eigen::Vector3d eye = T.translation();
      EXPECT_TRUE(s.interior.exteriorDistance(eye) == 0 && (eye - s.interior.min()).minCoeff() > 0.3 &&
                  (s.interior.max() - eye).minCoeff() > 0.3)
          << name << ": eye outside the room at t=" << t;
      for (const Box& b : s.at(t).boxes) {
        const Eigen::Matrix3d Rb = Eigen::AngleAxisd(b.yaw_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
        const Eigen::Vector3d q = (Rb.transpose() * (eye - b.center_m)).cwiseAbs() - b.half_extent_m;
        ASSERT_GT(q.maxCoeff(), 0.2) << name << ": eye inside or too close to a box at t=" << t;
      }
      for (const Sphere& sp : s.at(t).spheres)
        ASSERT_GT((eye - sp.center_m).norm(), sp.radius_m + 0.2) << name << ": eye in a sphere at t=" << t;
      prev = T;
    }
  }
}

TEST(Scenes, BalloonMovesAndTheRendererFollowsIt) {
  const Scene s = make_scene("balloon", 1);
  ASSERT_TRUE(s.dynamic());
  const Scene a = s.at(0.0), b = s.at(2.0);
  double moved = 0;
  for (std::size_t i = 0; i < s.spheres.size(); ++i)
    if (s.spheres[i].motion >= 0) moved = std::max(moved, (a.spheres[i].center_m - b.spheres[i].center_m).norm());
  EXPECT_GT(moved, 0.1) << "a balloon moves by more than 10 cm in 2 s";
  EXPECT_FALSE(make_scene("living_room", 1).dynamic());
  // Rendering the same camera pose at two times: only the balloon's pixels change.
  auto o = small_synthetic("balloon", 0, false, 160, 120);
  o.trajectory_period_s = 1e9;  // a camera that (practically) stands still
  SyntheticSource src(o);
  Frame f0, f1;
  src.render(0, f0);
  src.render(60, f1);
  std::size_t changed = 0;
  for (std::size_t i = 0; i < f0.pixels(); ++i) changed += std::abs(f0.depth_m[i] - f1.depth_m[i]) > 0.01f;
  EXPECT_GT(changed, 20u);
  EXPECT_LT(changed, f0.pixels() / 4);
}

TEST(Scenes, UnknownSceneAndBadOptionsAreInputErrors) {
  EXPECT_NE(test::error_of([] { make_scene("garden", 1); }).find("unknown synthetic scene 'garden'"),
            std::string::npos);
  auto o = small_synthetic();
  o.threads = 0;
  EXPECT_NE(test::error_of([&] { SyntheticSource s(o); }).find("threads"), std::string::npos);
  o = small_synthetic();
  o.intrinsics.fx = -1;
  EXPECT_NE(test::error_of([&] { SyntheticSource s(o); }).find("focal"), std::string::npos);
}

TEST(SyntheticSource, LensDistortionBendsTheRaysAsTheIntrinsicsSay) {
  auto o = small_synthetic("office", 0, false, 320, 240);
  o.intrinsics.k1 = -0.2;
  o.intrinsics.k2 = 0.05;
  o.intrinsics.p1 = 0.001;
  SyntheticSource src(o);
  Frame f;
  src.render(33, f);
  const AnalyticImage a = analytic_image(src, f);  // uses Intrinsics::ray, which undistorts
  std::size_t ok = 0;
  for (std::size_t i = 0; i < f.pixels(); ++i) ok += std::abs(f.depth_m[i] - a.z[i]) <= 2e-4 + 1e-5 * a.z[i];
  EXPECT_GT(ok, f.pixels() * 99 / 100);
  // And it is not the undistorted image.
  auto plain = o;
  plain.intrinsics.k1 = plain.intrinsics.k2 = plain.intrinsics.p1 = 0;
  SyntheticSource src2(plain);
  Frame g;
  src2.render(33, g);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < f.pixels(); ++i) differ += std::abs(f.depth_m[i] - g.depth_m[i]) > 0.01f;
  EXPECT_GT(differ, f.pixels() / 20);
}

}  // namespace
}  // namespace fovea::server::capture::synth
