#include "fovea/common/partition.hpp"

#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

namespace fovea {

namespace {

// Squared tangent of a half-angle, +inf from 90° on (such a cone holds every point in front of H).
double tan2_of_deg(double deg) {
  if (deg >= 90.0) return std::numeric_limits<double>::infinity();
  const double t = std::tan(deg * std::numbers::pi / 180.0);
  // Boundary points belong to the inner region; the tolerance (2e-6 relative on d², i.e. ~1e-6
  // relative on the radius) absorbs the rounding of tan() and of float coordinates.
  return t * t * (1.0 + 2e-6);
}

}  // namespace

void partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
               PartitionResult& out, double fovea_deg) {
  const double norm = ray.direction.norm();
  if (!(norm > 0) || !std::isfinite(norm)) throw std::invalid_argument("partition: gaze direction is zero or not finite");
  if (outer_deg.empty()) throw std::invalid_argument("partition: no regions");
  if (outer_deg.size() > 16) throw std::invalid_argument("partition: more than 16 regions");
  const Eigen::Vector3d L = ray.direction / norm;
  const std::size_t n_regions = outer_deg.size();
  const auto last = static_cast<std::uint8_t>(n_regions - 1);

  double t2[16];
  for (std::size_t k = 0; k < n_regions; ++k) t2[k] = tan2_of_deg(outer_deg[k]);
  const double fovea_t2 = tan2_of_deg(fovea_deg);

  out.regions.resize(n_regions);
  for (Cloud& c : out.regions) c.clear();  // keeps capacity
  const double hx = ray.eye.x(), hy = ray.eye.y(), hz = ray.eye.z();
  const double lx = L.x(), ly = L.y(), lz = L.z();
  double sx = 0, sy = 0, sz = 0;
  std::size_t n_fovea = 0;

  for (const Point& p : cloud) {
    const double vx = p.x - hx, vy = p.y - hy, vz = p.z - hz;
    const double h = vx * lx + vy * ly + vz * lz;  // |HB| signed (HB·L)
    std::uint8_t k = last;
    if (h > 0) {
      // |PB|² = |HP × L|² (Eq. 7 with a unit L).
      const double cx = vy * lz - vz * ly, cy = vz * lx - vx * lz, cz = vx * ly - vy * lx;
      const double d2 = cx * cx + cy * cy + cz * cz;
      const double h2 = h * h;
      for (std::uint8_t j = 0; j < last; ++j) {
        if (d2 <= t2[j] * h2) {
          k = j;
          break;
        }
      }
      if (d2 <= fovea_t2 * h2) {
        ++n_fovea;
        sx += p.x;
        sy += p.y;
        sz += p.z;
      }
    }
    out.regions[k].push_back(p);
  }
  out.fovea_cone_points = n_fovea;
  out.fovea_cone_sum = {sx, sy, sz};
}

PartitionResult partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
                          double fovea_deg) {
  PartitionResult out;
  partition(cloud, ray, outer_deg, out, fovea_deg);
  return out;
}

const char* to_string(D0Source s) {
  switch (s) {
    case D0Source::fovea_centroid: return "fovea_centroid";
    case D0Source::gaze_hit: return "gaze_hit";
    case D0Source::cloud_centroid: return "cloud_centroid";
    case D0Source::none: break;
  }
  return "none";
}

D0 fovea_distance(const PartitionResult& part, std::span<const Point> cloud, const GazeRay& ray,
                  const Eigen::Vector3d* gaze_hit) {
  if (part.fovea_cone_points > 0) {
    const Eigen::Vector3d c = part.fovea_cone_sum / static_cast<double>(part.fovea_cone_points);
    return {(c - ray.eye).norm(), D0Source::fovea_centroid};
  }
  if (gaze_hit) return {(*gaze_hit - ray.eye).norm(), D0Source::gaze_hit};
  if (cloud.empty()) return {0.0, D0Source::none};
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  for (const Point& p : cloud) s += Eigen::Vector3d(p.x, p.y, p.z);
  return {(s / static_cast<double>(cloud.size()) - ray.eye).norm(), D0Source::cloud_centroid};
}

}  // namespace fovea
