// Embree 3 implementation of GazeRaycaster: one device per raycaster, one scene holding a single
// RTC_GEOMETRY_TYPE_ORIENTED_DISC_POINT geometry (vertex = float4 centre + radius, normal = float3).
//
// Invalid inputs are skipped rather than given to Embree: a disc with a non-finite centre, a
// non-finite or zero normal, or a non-finite or non-positive radius (build), and a non-finite point
// or one at the eye (build_facing). `ids_` maps Embree's primID back to the index in the caller's
// span, so surfel_id is always an input index; size() counts the discs actually in the scene.
#include "fovea/server/gaze/raycaster.hpp"

#include <embree3/rtcore.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace fovea::server {
namespace {

struct DeviceDeleter {
  void operator()(RTCDeviceTy* d) const { rtcReleaseDevice(d); }
};
struct SceneDeleter {
  void operator()(RTCSceneTy* s) const { rtcReleaseScene(s); }
};
struct GeometryDeleter {
  void operator()(RTCGeometryTy* g) const { rtcReleaseGeometry(g); }
};
using DevicePtr = std::unique_ptr<RTCDeviceTy, DeviceDeleter>;
using ScenePtr = std::unique_ptr<RTCSceneTy, SceneDeleter>;
using GeometryPtr = std::unique_ptr<RTCGeometryTy, GeometryDeleter>;

// Embree reports errors per thread, synchronously, on the thread that made the failing call.
thread_local std::string embree_error_message;

void on_embree_error(void* /*user*/, RTCError /*code*/, const char* str) {
  embree_error_message = str ? str : "unknown error";
}

/// Throws std::runtime_error carrying Embree's message if the last call on this thread failed.
void check(RTCDevice device, const char* what) {
  if (const RTCError code = rtcGetDeviceError(device); code != RTC_ERROR_NONE) {
    throw std::runtime_error(std::string("Embree ") + what + " failed (code " +
                             std::to_string(static_cast<int>(code)) +
                             "): " + embree_error_message);
  }
}

/// Disc in Embree's buffer layout, with the index it had in the caller's input.
struct EmbreeDisc {
  float x, y, z, radius_m;  ///< centre (map frame, metres) and radius (metres)
  float nx, ny, nz;         ///< normal, any non-zero length
  std::uint32_t input_index;
};

}  // namespace

struct GazeRaycaster::Impl {
  DevicePtr device;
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
  impl_->device.reset(rtcNewDevice(nullptr));
  if (!impl_->device) {
    throw std::runtime_error("Embree rtcNewDevice failed (code " +
                             std::to_string(static_cast<int>(rtcGetDeviceError(nullptr))) + ")");
  }
  rtcSetDeviceErrorFunction(impl_->device.get(), on_embree_error, nullptr);
  build({});
}

GazeRaycaster::~GazeRaycaster() = default;

void GazeRaycaster::build(std::span<const Disc> discs) {
  std::vector<EmbreeDisc> valid;
  valid.reserve(discs.size());
  for (std::size_t i = 0; i < discs.size(); ++i) {
    const Disc& d = discs[i];
    const float n2 = d.normal.squaredNorm();
    if (!d.center.allFinite() || !std::isfinite(n2) || n2 <= 0.f || !std::isfinite(d.radius_m) ||
        d.radius_m <= 0.f) {
      continue;
    }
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

std::optional<GazeHit> GazeRaycaster::cast(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                                           double max_distance_m) const {
  const double dir_len = dir.norm();
  if (!eye.allFinite() || !std::isfinite(dir_len) || dir_len <= 0.0 || !(max_distance_m > 0.0)) {
    return std::nullopt;
  }
  const Eigen::Vector3d unit = dir / dir_len;  // t is then in metres

  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh{};
  rh.ray.org_x = static_cast<float>(eye.x());
  rh.ray.org_y = static_cast<float>(eye.y());
  rh.ray.org_z = static_cast<float>(eye.z());
  rh.ray.dir_x = static_cast<float>(unit.x());
  rh.ray.dir_y = static_cast<float>(unit.y());
  rh.ray.dir_z = static_cast<float>(unit.z());
  rh.ray.tnear = 1e-6f;  // metres: excludes t = 0 (a disc through the eye)
  rh.ray.tfar = static_cast<float>(max_distance_m);
  rh.ray.mask = 0xFFFFFFFFu;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene.get(), &context, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return std::nullopt;

  const double t = rh.ray.tfar;
  return GazeHit{eye + t * unit, t, impl_->ids[rh.hit.primID]};
}

std::size_t GazeRaycaster::size() const { return impl_->ids.size(); }

}  // namespace fovea::server
