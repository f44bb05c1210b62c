#pragma once
// Fovea points to PCL points, for the few places that hand clouds to PCL (cloud files, the PCL
// octree codec). Internal to fovea_common; include only where PCL is included anyway.
#include <pcl/point_cloud.h>

#include <span>

#include "fovea/common/point.hpp"

namespace fovea::detail {

/// An unorganized PCL cloud (height 1, dense) of `cloud`'s positions and colours, alpha 255.
template <class PclPoint>
pcl::PointCloud<PclPoint> to_pcl(std::span<const Point> cloud) {
  pcl::PointCloud<PclPoint> pc;
  pc.resize(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    auto& q = pc[i];
    q.x = cloud[i].x;
    q.y = cloud[i].y;
    q.z = cloud[i].z;
    q.r = cloud[i].r;
    q.g = cloud[i].g;
    q.b = cloud[i].b;
    q.a = 255;
  }
  pc.width = static_cast<std::uint32_t>(cloud.size());
  pc.height = 1;
  pc.is_dense = true;
  return pc;
}

}  // namespace fovea::detail
