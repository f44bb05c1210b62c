#include "embree_util.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace fovea::server::embree {
namespace {

// Embree reports errors per thread, synchronously, on the thread that made the failing call.
thread_local std::string embree_error_message;

void on_embree_error(void* /*user*/, RTCError /*code*/, const char* str) {
  embree_error_message = str ? str : "unknown error";
}

}  // namespace

DevicePtr new_device(const char* config) {
  DevicePtr device(rtcNewDevice(config));
  if (!device) {
    throw std::runtime_error("Embree rtcNewDevice failed (code " +
                             std::to_string(static_cast<int>(rtcGetDeviceError(nullptr))) + ")");
  }
  rtcSetDeviceErrorFunction(device.get(), on_embree_error, nullptr);
  return device;
}

void check(RTCDevice device, const char* what) {
  if (const RTCError code = rtcGetDeviceError(device); code != RTC_ERROR_NONE) {
    throw std::runtime_error(std::string("Embree ") + what + " failed (code " +
                             std::to_string(static_cast<int>(code)) + "): " + embree_error_message);
  }
}

bool valid_disc(const float* c, const float* n, float radius_m) {
  const float n2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
  return std::isfinite(c[0]) && std::isfinite(c[1]) && std::isfinite(c[2]) && std::isfinite(n2) && n2 > 0.f &&
         std::isfinite(radius_m) && radius_m > 0.f;
}

std::optional<RTCRayHit> make_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir, double max_distance_m,
                                  Eigen::Vector3d& unit) {
  const double dir_len = dir.norm();
  if (!eye.allFinite() || !std::isfinite(dir_len) || dir_len <= 0.0 || !(max_distance_m > 0.0)) {
    return std::nullopt;
  }
  unit = dir / dir_len;  // t is then in metres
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
  return rh;
}

}  // namespace fovea::server::embree
