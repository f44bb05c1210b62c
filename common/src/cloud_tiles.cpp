#include "fovea/common/cloud_tiles.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace fovea {

Cloud tile_cloud(std::span<const Point> cloud, int nx, int nz) {
  if (nx < 1 || nx > 64 || nz < 1 || nz > 64)
    throw std::invalid_argument("tile_cloud: tile counts must be in 1..64, got " + std::to_string(nx) + " x " +
                                std::to_string(nz));
  Cloud out;
  if (cloud.empty()) return out;
  float lo[2] = {cloud[0].x, cloud[0].z}, hi[2] = {lo[0], lo[1]};
  for (const Point& p : cloud) {
    lo[0] = std::min(lo[0], p.x), hi[0] = std::max(hi[0], p.x);
    lo[1] = std::min(lo[1], p.z), hi[1] = std::max(hi[1], p.z);
  }
  const double wx = hi[0] - lo[0], wz = hi[1] - lo[1];
  out.reserve(cloud.size() * static_cast<std::size_t>(nx * nz));
  for (int j = 0; j < nz; ++j)
    for (int i = 0; i < nx; ++i)
      for (Point p : cloud) {
        p.x = static_cast<float>(p.x + i * wx);
        p.z = static_cast<float>(p.z + j * wz);
        out.push_back(p);
      }
  return out;
}

}  // namespace fovea
