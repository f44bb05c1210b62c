#pragma once
// OpenGL 3.3 core renderer of the operator's view: the frame's points as square splats sized by
// their region's voxel (perspective-correct: voxel edge × focal / depth, clamped), optionally
// coloured by region; the robot as a stick figure through its joint frames; a gaze marker (the 5°
// fovea circle) and lines of text. The same code draws into the GLFW window and into the offscreen
// (EGL) framebuffer of a snapshot. Every call needs a current GL 3.3 context on the calling thread;
// not thread-safe. GL headers stay in renderer.cpp.
#include <Eigen/Core>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fovea/client/viewer/camera.hpp"
#include "fovea/client/viewer/frame_store.hpp"

namespace fovea::client::viewer {

struct RenderOptions {
  bool color_regions = false;
  bool show_robot = true;
  std::optional<Eigen::Vector2d> gaze_px;  ///< draws the fovea circle around this pixel
  double splat_scale = 1.4;                ///< splat edge = scale × max(voxel, min_splat_m)
  double min_splat_px = 2, max_splat_px = 64;
  double min_splat_m = 0.005;                        ///< splat edge of unsampled regions (fovea, FREF)
  std::vector<std::string> top_lines, bottom_lines;  ///< overlay text (upper-cased)
};

/// RGB colour (0..1) of region k in region-colouring mode.
Eigen::Vector3f region_color(std::size_t k);

/// Robot stick-figure vertices in O: the base origin, then joint frames 1–7, flange and tool
/// (panda_frames), the base placed by teleop's default_base_in_map().
std::vector<Eigen::Vector3f> robot_polyline_O(const robot::RobotState& st);

class Renderer {
 public:
  /// Compiles the shaders; throws std::runtime_error with the GL log when that fails.
  Renderer();
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  /// Uploads the frame's points and robot pose (replaces the previous frame).
  void upload(const ViewFrame& f);
  /// Draws into the bound framebuffer of fb_width × fb_height pixels; `cam` should have the same
  /// size (its pixels are the framebuffer's).
  void draw(const ViewCamera& cam, const RenderOptions& opt);
  /// glReadPixels of the bound framebuffer: RGBA8, top row first.
  std::vector<std::uint8_t> read_rgba(int width, int height) const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// Writes an 8-bit RGBA image (top row first) as PNG (libpng). Throws std::runtime_error naming
/// the path on failure.
void write_png(const std::string& path, int width, int height, const std::vector<std::uint8_t>& rgba);

/// Renders `f` from `cam` offscreen — an EGL pbuffer-less (surfaceless) context on Mesa's
/// software rasterizer when there is no GPU, so no display is needed — and writes it as PNG.
/// Throws std::runtime_error when no EGL/OpenGL 3.3 context can be made or the file not written.
void write_snapshot_png(const std::string& path, const ViewFrame& f, const ViewCamera& cam, const RenderOptions& opt);

}  // namespace fovea::client::viewer
