// Embree 3 implementation of GazeRaycaster: one device per raycaster, one scene holding a single
// RTC_GEOMETRY_TYPE_ORIENTED_DISC_POINT geometry (vertex = float4 centre + radius, normal = float3).
//
// Invalid inputs are skipped rather than given to Embree: a disc with a non-finite centre, a
// non-finite or zero normal, or a non-finite or non-positive radius (build), and a non-finite point
// or one at the eye (build_facing). `ids_` maps Embree's primID back to the index in the caller's
// span, so surfel_id is always an input index; size() counts the discs actually in the scene.
#include "fovea/server/gaze/raycaster.hpp"

#include "embree_util.hpp"

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace fovea::server {
namespace {

using embree::check;
using embree::GeometryPtr;
using embree::ScenePtr;

/// Disc in Embree's buffer layout, with the index it had in the caller's input.
struct EmbreeDisc {
  float x, y, z, radius_m;  ///< centre (map frame, metres) and radius (metres)
  float nx, ny, nz;         ///< normal, any non-zero length
  std::uint32_t input_index;
};

}  // namespace

struct GazeRaycaster::Impl {
  embree::DevicePtr device;
  ScenePtr scene;
  std::vector<std::uint32_t> ids;  ///< primID → input index

  void commit(const std::vector<EmbreeDisc>& discs) {
    RTCDevice dev = device.get();
    ScenePtr next(rtcNewScene(dev));
    check(dev, "rtcNewScene");
    if (!discs.empty()) {
      GeometryPtr geom(rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_ORIENTED_DISC_POINT));
      check(dev, "rtcNewGeometry");
      auto* vertices = static_cast<float*>(rtcSetNewGeometryBuffer(
          geom.get(), RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4, 4 * sizeof(float), discs.size()));
      check(dev, "rtcSetNewGeometryBuffer(vertex)");
      auto* normals = static_cast<float*>(rtcSetNewGeometryBuffer(
          geom.get(), RTC_BUFFER_TYPE_NORMAL, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), discs.size()));
      check(dev, "rtcSetNewGeometryBuffer(normal)");
      for (std::size_t i = 0; i < discs.size(); ++i) {
        const EmbreeDisc& d = discs[i];
        float* v = vertices + 4 * i;
        v[0] = d.x, v[1] = d.y, v[2] = d.z, v[3] = d.radius_m;
        float* n = normals + 3 * i;
        n[0] = d.nx, n[1] = d.ny, n[2] = d.nz;
      }
      rtcCommitGeometry(geom.get());
      check(dev, "rtcCommitGeometry");
      rtcAttachGeometry(next.get(), geom.get());
      check(dev, "rtcAttachGeometry");
    }
    rtcCommitScene(next.get());
    check(dev, "rtcCommitScene");

    std::vector<std::uint32_t> next_ids(discs.size());
    for (std::size_t i = 0; i < discs.size(); ++i) next_ids[i] = discs[i].input_index;
    scene = std::move(next);
    ids = std::move(next_ids);
  }
};

GazeRaycaster::GazeRaycaster() : impl_(std::make_unique<Impl>()) {
  impl_->device = embree::new_device();
  build({});
}

GazeRaycaster::~GazeRaycaster() = default;

void GazeRaycaster::build(std::span<const Disc> discs) {
  std::vector<EmbreeDisc> valid;
  valid.reserve(discs.size());
  for (std::size_t i = 0; i < discs.size(); ++i) {
    const Disc& d = discs[i];
    if (!embree::valid_disc(d.center.data(), d.normal.data(), d.radius_m)) continue;
    valid.push_back({d.center.x(), d.center.y(), d.center.z(), d.radius_m, d.normal.x(),
                     d.normal.y(), d.normal.z(), static_cast<std::uint32_t>(i)});
  }
  impl_->commit(valid);
}

void GazeRaycaster::build_facing(std::span<const Point> cloud, const Eigen::Vector3d& eye,
                                 float radius_m) {
  if (!eye.allFinite()) throw std::invalid_argument("GazeRaycaster::build_facing: non-finite eye");
  if (!std::isfinite(radius_m) || radius_m <= 0.f) {
    throw std::invalid_argument("GazeRaycaster::build_facing: radius must be finite and > 0");
  }
  std::vector<EmbreeDisc> valid;
  valid.reserve(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3d p(cloud[i].x, cloud[i].y, cloud[i].z);
    const Eigen::Vector3d to_eye = eye - p;
    const double len = to_eye.norm();
    if (!p.allFinite() || len <= 0.0) continue;
    const Eigen::Vector3f n = (to_eye / len).cast<float>();
    valid.push_back({cloud[i].x, cloud[i].y, cloud[i].z, radius_m, n.x(), n.y(), n.z(),
                     static_cast<std::uint32_t>(i)});
  }
  impl_->commit(valid);
}

std::optional<GazeHit> GazeRaycaster::cast_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                                               double max_distance_m) const {
  Eigen::Vector3d unit;
  auto rh = embree::make_ray(eye, dir, max_distance_m, unit);
  if (!rh) return std::nullopt;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  rtcIntersect1(impl_->scene.get(), &context, &*rh);
  if (rh->hit.geomID == RTC_INVALID_GEOMETRY_ID) return std::nullopt;

  const double t = rh->ray.tfar;
  const std::uint32_t id = impl_->ids[rh->hit.primID];
  return GazeHit{eye + t * unit, t, id, id};
}

std::size_t GazeRaycaster::size() const { return impl_->ids.size(); }

}  // namespace fovea::server
