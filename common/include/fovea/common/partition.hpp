#pragma once
// 3D point partitioning (Algorithm 1, Eq. 7): concentric cones around the gaze ray.
#include <Eigen/Core>
#include <span>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea {

/// Gaze ray in the map frame: eye position H (metres) and direction L (need not be unit).
struct GazeRay {
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
};

struct PartitionResult {
  std::vector<Cloud> regions;           ///< one cloud per region, in input order
  std::size_t fovea_cone_points = 0;    ///< points inside the 5° fovea cone (whatever the profile)
  Eigen::Vector3d fovea_cone_sum = Eigen::Vector3d::Zero();  ///< sum of their positions
};

/// Assigns each point to the first region k with |PB| <= tan(outer_k)·|HB| (boundary included),
/// where B is the projection of P on the gaze ray. Points with HB·L <= 0 (at or behind the eye)
/// go to the outermost region. `outer_deg` are the regions' outer half-angles, strictly increasing;
/// a bound >= 90° holds every point in front of the eye. Also accumulates the points inside the
/// `fovea_deg` cone for d0 (Eq. 9–10). Throws std::invalid_argument on a zero direction or more
/// than 16 regions. Pure; this overload reuses the capacity of `out`'s clouds (no allocation in a
/// steady frame loop).
void partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
               PartitionResult& out, double fovea_deg = 5.0);

PartitionResult partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
                          double fovea_deg = 5.0);

/// Where d0 came from.
enum class D0Source { fovea_centroid, gaze_hit, cloud_centroid, none };
const char* to_string(D0Source s);

struct D0 {
  double d0_m = 0;
  D0Source source = D0Source::none;
};

/// d0 = |H − centroid of the fovea cone|; if that cone is empty, |H − gaze hit| when a hit is
/// given, else |H − centroid of the whole cloud|.
D0 fovea_distance(const PartitionResult& part, std::span<const Point> cloud, const GazeRay& ray,
                  const Eigen::Vector3d* gaze_hit);

}  // namespace fovea
