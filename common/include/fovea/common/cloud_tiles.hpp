#pragma once
// Large test maps from a real cloud (issue 20): copies of one cloud laid side by side, so the
// benchmarks and scripts/bench_stream.sh --tiles can measure how costs grow with the map.
#include <span>

#include "fovea/common/point.hpp"

namespace fovea {

/// nx × nz copies of `cloud` on a grid in the map's x–z plane (y is up in the map frame): copy
/// (i, j) is offset by (i·wx, 0, j·wz), wx and wz being the cloud's bounding-box extents, so copy
/// (0, 0) is the cloud itself and the others extend the room sideways and away from its camera.
/// Throws std::invalid_argument for nx or nz outside 1..64.
Cloud tile_cloud(std::span<const Point> cloud, int nx, int nz);

}  // namespace fovea
