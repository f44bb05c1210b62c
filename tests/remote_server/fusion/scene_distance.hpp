#pragma once
// Distance from a point to the true surfaces of a synthetic scene model (fusion tests).
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::fusion::test {

/// Distance from p to the nearest surface of the scene model (boxes and spheres), metres.
inline double distance_to_scene(const capture::synth::Scene& scene, const Eigen::Vector3d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& b : scene.boxes) {
    const Eigen::Matrix3d R = Eigen::AngleAxisd(b.yaw_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const Eigen::Vector3d q = (R.transpose() * (p - b.center_m)).cwiseAbs() - b.half_extent_m;
    const double outside = q.cwiseMax(0.0).norm();
    const double inside = std::min(q.maxCoeff(), 0.0);
    best = std::min(best, std::abs(outside + inside));
  }
  for (const auto& s : scene.spheres) best = std::min(best, std::abs((p - s.center_m).norm() - s.radius_m));
  return best;
}

}  // namespace fovea::server::fusion::test
