#include "fovea/client/viewer/camera.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "fovea/common/frames.hpp"

namespace fovea::client::viewer {

namespace {
constexpr double kDeg = std::numbers::pi / 180.0;
}

Eigen::Vector3d ViewCamera::forward() const { return (target_m - eye_m).normalized(); }
Eigen::Vector3d ViewCamera::right() const { return forward().cross(up).normalized(); }
Eigen::Vector3d ViewCamera::true_up() const { return right().cross(forward()); }
double ViewCamera::focal_px() const { return 0.5 * height_px / std::tan(0.5 * fov_y_deg * kDeg); }

Eigen::Matrix4f ViewCamera::view() const {
  const Eigen::Vector3d f = forward(), r = right(), u = true_up();
  Eigen::Matrix4d v = Eigen::Matrix4d::Identity();
  v.block<1, 3>(0, 0) = r.transpose();
  v.block<1, 3>(1, 0) = u.transpose();
  v.block<1, 3>(2, 0) = -f.transpose();
  v(0, 3) = -r.dot(eye_m);
  v(1, 3) = -u.dot(eye_m);
  v(2, 3) = f.dot(eye_m);
  return v.cast<float>();
}

Eigen::Matrix4f ViewCamera::projection() const {
  const double t = 1.0 / std::tan(0.5 * fov_y_deg * kDeg), a = double(width_px) / height_px;
  Eigen::Matrix4d p = Eigen::Matrix4d::Zero();
  p(0, 0) = t / a;
  p(1, 1) = t;
  p(2, 2) = -(far_m + near_m) / (far_m - near_m);
  p(2, 3) = -2 * far_m * near_m / (far_m - near_m);
  p(3, 2) = -1;
  return p.cast<float>();
}

Eigen::Vector3d ViewCamera::ray_O(double x_px, double y_px) const {
  const double f = focal_px();
  const double cx = 0.5 * width_px, cy = 0.5 * height_px;
  return (forward() * f + right() * (x_px - cx) - true_up() * (y_px - cy)).normalized();
}

std::optional<Eigen::Vector2d> ViewCamera::project(const Eigen::Vector3d& p_O) const {
  const Eigen::Vector3d d = p_O - eye_m;
  const double z = d.dot(forward());
  if (!(z > 1e-9)) return std::nullopt;
  const double f = focal_px();
  return Eigen::Vector2d(0.5 * width_px + f * d.dot(right()) / z, 0.5 * height_px - f * d.dot(true_up()) / z);
}

Gaze ViewCamera::gaze_through(double x_px, double y_px) const {
  Gaze g;
  g.head_position_cm = frames::point_U_from_O(eye_m);
  // Unreal's camera axes: x forward, y right, z up. The change of basis flips handedness, and so
  // does the (forward, right, up) triple of O, so the matrix below is a proper rotation in U.
  Eigen::Matrix3d R;
  R.col(0) = frames::dir_U_from_O(forward());
  R.col(1) = frames::dir_U_from_O(right());
  R.col(2) = frames::dir_U_from_O(true_up());
  g.head_orientation = Eigen::Quaterniond(R).normalized();
  g.direction = frames::dir_U_from_O(ray_O(x_px, y_px)).normalized();
  return g;
}

void ViewCamera::orbit(double yaw_rad, double pitch_rad) {
  const Eigen::Vector3d axis_up = up.normalized();
  Eigen::Vector3d offset = eye_m - target_m;
  offset = Eigen::AngleAxisd(yaw_rad, axis_up) * offset;
  // Pitch, stopping 5° short of looking straight along `up`.
  const double current = std::acos(std::clamp(offset.normalized().dot(axis_up), -1.0, 1.0));
  const double limited = std::clamp(current - pitch_rad, 5 * kDeg, 175 * kDeg);
  const Eigen::Vector3d side = axis_up.cross(offset);
  if (side.norm() > 1e-12) offset = Eigen::AngleAxisd(limited - current, side.normalized()) * offset;
  eye_m = target_m + offset;
}

void ViewCamera::dolly(double factor) {
  const Eigen::Vector3d offset = eye_m - target_m;
  const double d = std::clamp(offset.norm() * factor, 0.05, 1000.0);
  eye_m = target_m + offset.normalized() * d;
}

ViewCamera camera_from_config(const ViewerConfig& cfg) {
  ViewCamera c;
  c.eye_m = {cfg.eye_m[0], cfg.eye_m[1], cfg.eye_m[2]};
  c.target_m = {cfg.target_m[0], cfg.target_m[1], cfg.target_m[2]};
  c.up = {cfg.up[0], cfg.up[1], cfg.up[2]};
  c.fov_y_deg = cfg.fov_y_deg;
  c.width_px = static_cast<int>(cfg.width_px);
  c.height_px = static_cast<int>(cfg.height_px);
  return c;
}

void ViewerGaze::set(const Gaze& g) {
  std::lock_guard lk(m_);
  g_ = g;
}

std::optional<Gaze> ViewerGaze::at(double) {
  std::lock_guard lk(m_);
  return g_;
}

}  // namespace fovea::client::viewer
