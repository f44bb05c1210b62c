#pragma once
// Embree 3 helpers shared by the gaze ray casters (private to remote_server/src/gaze: Embree's
// headers never reach a public header).
#include <embree3/rtcore.h>

#include <Eigen/Core>
#include <memory>
#include <optional>

namespace fovea::server::embree {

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

/// A new device (Embree configuration string `config`, "" = defaults) whose errors are recorded
/// per thread for check(). Throws std::runtime_error.
DevicePtr new_device(const char* config = "");

/// Throws std::runtime_error carrying Embree's message if the last call on this thread failed.
void check(RTCDevice device, const char* what);

/// True for a disc Embree can take: finite centre, finite non-zero normal, finite radius > 0.
bool valid_disc(const float* center, const float* normal, float radius_m);

/// The gaze ray in Embree's form: unit direction (t in metres), t in (1e-6, max_distance_m].
/// nullopt for a non-finite eye, a zero or non-finite direction or a non-positive distance.
std::optional<RTCRayHit> make_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir, double max_distance_m,
                                  Eigen::Vector3d& unit);

}  // namespace fovea::server::embree
