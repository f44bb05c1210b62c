#include "fovea/common/acuity_error.hpp"

#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_types.h>

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace fovea {

AcuityError acuity_error_share(std::span<const Point> reference, std::span<const Point> test, const GazeRay& ray,
                               const AcuityModel& acuity) {
  if (reference.empty() || test.empty()) throw std::invalid_argument("acuity_error_share: empty cloud");
  if (!(ray.direction.norm() > 0)) throw std::invalid_argument("acuity_error_share: zero gaze");
  const Eigen::Vector3d L = ray.direction.normalized();
  auto cloud = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  cloud->resize(test.size());
  for (std::size_t i = 0; i < test.size(); ++i) (*cloud)[i] = {test[i].x, test[i].y, test[i].z};
  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(cloud);
  std::vector<int> idx(1);
  std::vector<float> d2(1);
  constexpr double kRadToDeg = 180.0 / std::numbers::pi;
  AcuityError out;
  std::size_t bad = 0, bad_fovea = 0;
  for (const Point& p : reference) {
    const Eigen::Vector3d v = Eigen::Vector3d(p.x, p.y, p.z) - ray.eye;
    const double dist = v.norm();
    if (dist < 1e-9) continue;
    const double ecc_deg = std::acos(std::clamp(v.dot(L) / dist, -1.0, 1.0)) * kRadToDeg;
    tree.nearestKSearch(pcl::PointXYZ{p.x, p.y, p.z}, 1, idx, d2);
    const Point& q = test[idx[0]];
    const double e = (Eigen::Vector3d(q.x, q.y, q.z) - Eigen::Vector3d(p.x, p.y, p.z)).norm();
    const bool violates = std::atan2(e, dist) * kRadToDeg > acuity.mar_deg(ecc_deg);
    ++out.points;
    bad += violates;
    if (ecc_deg <= kRetinalRegions[0].outer_deg) {
      ++out.fovea_points;
      bad_fovea += violates;
    }
  }
  out.share = out.points ? static_cast<double>(bad) / static_cast<double>(out.points) : 0.0;
  out.fovea_share = out.fovea_points ? static_cast<double>(bad_fovea) / static_cast<double>(out.fovea_points) : 0.0;
  return out;
}

}  // namespace fovea
