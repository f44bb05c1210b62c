#pragma once
// The region reuse planning as it was before the one-pass forms (5812fb1), kept as the reference
// the tests compare reuse_keep_inner / frame_d0_m with, and bench_reuse measures against: the map
// copied, then partitioned once per reused region; d0 from partition() with one region.
#include <span>

#include "fovea/common/foveation.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/server/rate/reuse.hpp"

namespace fovea::rate::reference {

inline void reuse_keep_inner(std::span<const Point> map, const Profile& profile, std::span<const RegionAnchor> anchors,
                             std::size_t first_reused, Cloud& keep) {
  keep.assign(map.begin(), map.end());
  PartitionResult part;
  if (first_reused == 0) {
    keep.clear();
    return;
  }
  for (std::size_t j = first_reused; j < profile.regions.size() && j < anchors.size(); ++j) {
    const double bounds[2] = {profile.regions[j - 1].outer_deg, 180.0};
    partition(keep, anchors[j].ray, bounds, part);
    keep.swap(part.regions[0]);
  }
}

inline double frame_d0_m(std::span<const Point> map, const GazeRay& ray, const Eigen::Vector3d* gaze_hit) {
  const double bounds[1] = {180.0};
  PartitionResult part;
  partition(map, ray, bounds, part, kRetinalRegions[0].outer_deg);
  return fovea_distance(part, map, ray, gaze_hit).d0_m;
}

}  // namespace fovea::rate::reference
