#pragma once
// The viewer's virtual camera: a pinhole in the map frame O (OpenGL convention: the camera looks
// along its −z with y up), the pixel → gaze mapping that makes the mouse an eye tracker, and the
// mouse gaze source. Pure math except ViewerGaze; no OpenGL here.
#include <Eigen/Geometry>
#include <mutex>
#include <optional>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/client/viewer/viewer_config.hpp"

namespace fovea::client::viewer {

/// Pixels: x to the right, y down from the top-left corner of the image, pixel (i, j) covers
/// [i, i+1) × [j, j+1). Not thread-safe (a value type).
struct ViewCamera {
  Eigen::Vector3d eye_m = Eigen::Vector3d::Zero();      ///< O
  Eigen::Vector3d target_m = Eigen::Vector3d::UnitZ();  ///< O
  Eigen::Vector3d up = -Eigen::Vector3d::UnitY();       ///< O
  double fov_y_deg = 60;
  int width_px = 1280, height_px = 720;
  double near_m = 0.05, far_m = 500;

  Eigen::Vector3d forward() const;  ///< unit, O
  Eigen::Vector3d right() const;    ///< unit, O
  Eigen::Vector3d true_up() const;  ///< unit, O, orthogonal to forward and right
  double focal_px() const;          ///< (height / 2) / tan(fov_y / 2)
  /// O → eye space (OpenGL look-at) and eye → clip (OpenGL perspective).
  Eigen::Matrix4f view() const;
  Eigen::Matrix4f projection() const;
  /// Unit direction (O) of the ray from the eye through image point (x, y).
  Eigen::Vector3d ray_O(double x_px, double y_px) const;
  /// Image point of an O point; nullopt when it is not in front of the camera.
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& p_O) const;
  /// What an eye tracker would report for a look through (x, y): the head at the eye (U, cm,
  /// Eq. 3), oriented like the camera (x forward, y right, z up in U), gazing along the ray (U).
  Gaze gaze_through(double x_px, double y_px) const;

  /// Turns the eye about the target: yaw about `up`, pitch about the camera's right axis
  /// (kept short of the poles). `dolly` scales the eye–target distance.
  void orbit(double yaw_rad, double pitch_rad);
  void dolly(double factor);
};

ViewCamera camera_from_config(const ViewerConfig& cfg);

/// The gaze source the viewer feeds (mouse as gaze). set() from the window thread, at() from the
/// client's network thread: thread-safe.
class ViewerGaze final : public GazeSource {
 public:
  explicit ViewerGaze(std::optional<Gaze> initial = std::nullopt) : g_(std::move(initial)) {}
  void set(const Gaze& g);
  std::optional<Gaze> at(double t_s) override;
  double rate_hz() const override { return 120.0; }
  std::string describe() const override { return "viewer (mouse as gaze)"; }

 private:
  mutable std::mutex m_;
  std::optional<Gaze> g_;
};

}  // namespace fovea::client::viewer
