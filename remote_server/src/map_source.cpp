#include "fovea/server/map_source.hpp"

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server {

StaticMapSource::StaticMapSource(const std::string& path, float hit_radius_m, bool build_lod) {
  auto snap = std::make_shared<MapSnapshot>();
  snap->points = load_cloud(path);
  if (snap->points.empty()) throw_input_error(path, "map has no valid points");
  auto caster = std::make_shared<GazeRaycaster>();
  caster->build_facing(snap->points, Eigen::Vector3d::Zero(), hit_radius_m);
  snap->raycaster = std::move(caster);
  if (build_lod) {
    auto lod = std::make_shared<LodMap>();
    try {
      lod->build(snap->points);
    } catch (const std::invalid_argument& e) {
      throw_input_error(path, e.what());
    }
    snap->lod = std::move(lod);
  }
  snap->version = 1;
  snap->points_sum = cloud_position_sum(snap->points);
  snap->bounds_min = snap->bounds_max = {snap->points[0].x, snap->points[0].y, snap->points[0].z};
  for (const Point& p : snap->points) {
    snap->bounds_min = snap->bounds_min.cwiseMin(Eigen::Vector3f(p.x, p.y, p.z));
    snap->bounds_max = snap->bounds_max.cwiseMax(Eigen::Vector3f(p.x, p.y, p.z));
  }
  snapshot_ = std::move(snap);
}

}  // namespace fovea::server
