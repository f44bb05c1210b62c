#include "fovea/common/metrics.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <unordered_map>

namespace fovea {

namespace {

pcl::PointCloud<pcl::PointXYZ>::Ptr to_xyz(std::span<const Point> c) {
  auto pc = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  pc->resize(c.size());
  for (std::size_t i = 0; i < c.size(); ++i) (*pc)[i] = {c[i].x, c[i].y, c[i].z};
  return pc;
}

/// Index of the nearest point of `target` for every point of `query`, with the squared distance.
void nearest(std::span<const Point> query, std::span<const Point> target, std::vector<int>& idx,
             std::vector<double>& d2) {
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(to_xyz(target));
  idx.resize(query.size());
  d2.resize(query.size());
  std::vector<int> k_idx(1);
  std::vector<float> k_d2(1);
  for (std::size_t i = 0; i < query.size(); ++i) {
    const pcl::PointXYZ q{query[i].x, query[i].y, query[i].z};
    tree.nearestKSearch(q, 1, k_idx, k_d2);
    idx[i] = k_idx[0];
    const double dx = double(query[i].x) - target[k_idx[0]].x, dy = double(query[i].y) - target[k_idx[0]].y,
                 dz = double(query[i].z) - target[k_idx[0]].z;
    d2[i] = dx * dx + dy * dy + dz * dz;  // recomputed in double: FLANN's float distance loses digits
  }
}

struct CellKey {
  std::int64_t x, y, z;
  bool operator==(const CellKey&) const = default;
};
struct CellHash {
  std::size_t operator()(const CellKey& k) const {
    return static_cast<std::size_t>(k.x * 73856093ll ^ k.y * 19349663ll ^ k.z * 83492791ll);
  }
};

}  // namespace

std::vector<double> volumetric_density(std::span<const Point> cloud, double radius_m) {
  if (!(radius_m > 0)) throw std::invalid_argument("volumetric_density: radius must be > 0");
  // Uniform grid with cell = R: every neighbour within R lies in the 27 cells around p.
  const double inv = 1.0 / radius_m;
  auto key_of = [inv](const Point& p) {
    return CellKey{static_cast<std::int64_t>(std::floor(p.x * inv)), static_cast<std::int64_t>(std::floor(p.y * inv)),
                   static_cast<std::int64_t>(std::floor(p.z * inv))};
  };
  std::unordered_map<CellKey, std::vector<std::uint32_t>, CellHash> grid;
  grid.reserve(cloud.size() / 8 + 1);
  for (std::size_t i = 0; i < cloud.size(); ++i) grid[key_of(cloud[i])].push_back(static_cast<std::uint32_t>(i));

  const double r2 = radius_m * radius_m;
  const double volume = 4.0 / 3.0 * std::numbers::pi * radius_m * radius_m * radius_m;
  std::vector<double> density(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Point& p = cloud[i];
    const CellKey c = key_of(p);
    std::size_t n = 0;
    for (std::int64_t dx = -1; dx <= 1; ++dx)
      for (std::int64_t dy = -1; dy <= 1; ++dy)
        for (std::int64_t dz = -1; dz <= 1; ++dz) {
          const auto it = grid.find({c.x + dx, c.y + dy, c.z + dz});
          if (it == grid.end()) continue;
          for (std::uint32_t j : it->second) {
            const double ex = double(cloud[j].x) - p.x, ey = double(cloud[j].y) - p.y, ez = double(cloud[j].z) - p.z;
            n += (ex * ex + ey * ey + ez * ez <= r2);
          }
        }
    density[i] = static_cast<double>(n - 1) / volume;  // p itself was counted once
  }
  return density;
}

PsnrVd psnr_volumetric_density(std::span<const Point> ref, std::span<const Point> test, double radius_m, int k) {
  if (ref.empty() || test.empty()) throw std::invalid_argument("psnr_volumetric_density: empty cloud");
  if (k < 1) throw std::invalid_argument("psnr_volumetric_density: k must be >= 1");
  const std::vector<double> vd_ref = volumetric_density(ref, radius_m);
  const std::vector<double> vd_test = volumetric_density(test, radius_m);

  PsnrVd out;
  // Peak (Eq. 15): mean density of each reference point's k nearest reference neighbours.
  {
    pcl::KdTreeFLANN<pcl::PointXYZ> tree;
    tree.setInputCloud(to_xyz(ref));
    const int kk = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(k) + 1, ref.size()));
    std::vector<int> idx(kk);
    std::vector<float> d2(kk);
    for (std::size_t i = 0; i < ref.size(); ++i) {
      const int found = tree.nearestKSearch(pcl::PointXYZ{ref[i].x, ref[i].y, ref[i].z}, kk, idx, d2);
      double sum = 0;
      int n = 0;
      for (int j = 0; j < found && n < k; ++j) {
        if (static_cast<std::size_t>(idx[j]) == i) continue;
        sum += vd_ref[idx[j]];
        ++n;
      }
      if (n > 0) out.peak = std::max(out.peak, sum / n);
    }
  }
  std::vector<int> nn;
  std::vector<double> d2;
  auto rms = [&](std::span<const Point> a, const std::vector<double>& vd_a, std::span<const Point> b,
                 const std::vector<double>& vd_b) {
    nearest(a, b, nn, d2);
    double s = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      const double e = vd_a[i] - vd_b[nn[i]];
      s += e * e;
    }
    return std::sqrt(s / static_cast<double>(a.size()));
  };
  out.rms_ref_to_test = rms(ref, vd_ref, test, vd_test);
  out.rms_test_to_ref = rms(test, vd_test, ref, vd_ref);
  const double err = std::max(out.rms_ref_to_test, out.rms_test_to_ref);
  out.psnr_db = err > 0 ? 10.0 * std::log10(out.peak * out.peak / (err * err)) : std::numeric_limits<double>::infinity();
  return out;
}

PsnrD1 psnr_d1(std::span<const Point> ref, std::span<const Point> test) {
  if (ref.empty() || test.empty()) throw std::invalid_argument("psnr_d1: empty cloud");
  double lo[3] = {ref[0].x, ref[0].y, ref[0].z}, hi[3] = {lo[0], lo[1], lo[2]};
  for (const Point& p : ref) {
    const double c[3] = {p.x, p.y, p.z};
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], c[a]);
      hi[a] = std::max(hi[a], c[a]);
    }
  }
  PsnrD1 out;
  out.peak_m = std::sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                         (hi[2] - lo[2]) * (hi[2] - lo[2]));
  std::vector<int> nn;
  std::vector<double> d2;
  auto mse = [&](std::span<const Point> a, std::span<const Point> b) {
    nearest(a, b, nn, d2);
    double s = 0;
    for (double v : d2) s += v;
    return s / static_cast<double>(a.size());
  };
  out.mse_ref_to_test = mse(ref, test);
  out.mse_test_to_ref = mse(test, ref);
  const double m = std::max(out.mse_ref_to_test, out.mse_test_to_ref);
  out.psnr_db = m > 0 ? 10.0 * std::log10(out.peak_m * out.peak_m / m) : std::numeric_limits<double>::infinity();
  return out;
}

double luma_bt709(const Point& p) { return 0.2126 * p.r + 0.7152 * p.g + 0.0722 * p.b; }

PsnrY psnr_y(std::span<const Point> ref, std::span<const Point> test) {
  if (ref.empty() || test.empty()) throw std::invalid_argument("psnr_y: empty cloud");
  std::vector<int> nn;
  std::vector<double> d2;
  auto mse = [&](std::span<const Point> a, std::span<const Point> b) {
    nearest(a, b, nn, d2);
    double s = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      const double e = luma_bt709(a[i]) - luma_bt709(b[nn[i]]);
      s += e * e;
    }
    return s / static_cast<double>(a.size());
  };
  PsnrY out;
  out.mse_ref_to_test = mse(ref, test);
  out.mse_test_to_ref = mse(test, ref);
  const double m = std::max(out.mse_ref_to_test, out.mse_test_to_ref);
  out.psnr_db = m > 0 ? 10.0 * std::log10(255.0 * 255.0 / m) : std::numeric_limits<double>::infinity();
  return out;
}

}  // namespace fovea
