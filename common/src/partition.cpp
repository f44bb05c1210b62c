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

ConeClassifier::ConeClassifier(const GazeRay& ray, std::span<const double> outer_deg, double fovea_deg) {
  const double norm = ray.direction.norm();
  if (!(norm > 0) || !std::isfinite(norm)) throw std::invalid_argument("partition: gaze direction is zero or not finite");
  if (outer_deg.empty()) throw std::invalid_argument("partition: no regions");
  if (outer_deg.size() > 16) throw std::invalid_argument("partition: more than 16 regions");
  const Eigen::Vector3d L = ray.direction / norm;
  n_ = outer_deg.size();
  last_ = static_cast<std::uint8_t>(n_ - 1);
  for (std::size_t k = 0; k < 16; ++k) t2_[k] = k < n_ ? tan2_of_deg(outer_deg[k]) : 0.0;
  fovea_t2_ = tan2_of_deg(fovea_deg);
  hx_ = ray.eye.x(), hy_ = ray.eye.y(), hz_ = ray.eye.z();
  lx_ = L.x(), ly_ = L.y(), lz_ = L.z();
}

void partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
               PartitionResult& out, double fovea_deg) {
  const ConeClassifier cone(ray, outer_deg, fovea_deg);
  out.regions.resize(cone.regions());
  for (Cloud& c : out.regions) c.clear();  // keeps capacity
  double sx = 0, sy = 0, sz = 0;
  std::size_t n_fovea = 0;

  for (const Point& p : cloud) {
    bool in_fovea;
    const std::uint8_t k = cone.classify(p, in_fovea);
    if (in_fovea) {
      ++n_fovea;
      sx += p.x;
      sy += p.y;
      sz += p.z;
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
