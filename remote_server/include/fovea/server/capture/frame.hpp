#pragma once
// RGB-D frames and the one interface every capture source implements (synthetic renderer, dataset
// readers, live OpenNI2 capture).
//
// Frames and units
//  - Camera frame C (every source, every pose): the optical frame of the depth camera, right-handed,
//    x right, y down, z forward along the optical axis, metres. It is the convention of 7-Scenes, TUM
//    RGB-D, ICL-NUIM and ElasticFusion, so their poses pass through unchanged.
//  - World frame W: the map frame of the remote site, right-handed, metres. The synthetic scenes are
//    built y-up (OpenGL-style, as the map frame in fovea/common/frames.hpp). A dataset's world is
//    whatever the dataset defines; SourceConfig::dataset_up_axis rotates it so that its up axis
//    becomes +y.
//  - T_world_camera maps points of C into W (camera-to-world, the pose of the camera in W).
//  - Depth is the z coordinate in C (not the ray length), metres, 0 = no measurement.
//  - Pixel (u, v) has its centre at integer coordinates; u grows to the right, v downwards. Colour
//    and depth share the pixel grid and the intrinsics (registered), except where a dataset says it is
//    not (7-Scenes' colour is slightly offset from its depth).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "fovea/common/error.hpp"
#include "fovea/common/point.hpp"

namespace fovea::server::capture {

/// Pinhole camera with Brown–Conrady distortion (OpenCV's k1 k2 p1 p2 subset), pixels.
/// A pixel's distorted normalized coordinates (xd, yd) = ((u − cx)/fx, (v − cy)/fy) relate to the
/// undistorted (x, y) = (X/Z, Y/Z) by xd = x·(1 + k1·r² + k2·r⁴) + 2·p1·x·y + p2·(r² + 2x²),
/// yd = y·(1 + k1·r² + k2·r⁴) + p1·(r² + 2y²) + 2·p2·x·y, r² = x² + y².
struct Intrinsics {
  int width = 640, height = 480;                  ///< image size, pixels
  double fx = 525.0, fy = 525.0;                  ///< focal lengths, pixels
  double cx = 319.5, cy = 239.5;                  ///< principal point, pixels
  double k1 = 0.0, k2 = 0.0, p1 = 0.0, p2 = 0.0;  ///< distortion (dimensionless)

  bool has_distortion() const { return k1 != 0.0 || k2 != 0.0 || p1 != 0.0 || p2 != 0.0; }
  /// Camera-frame ray (x, y, 1) through pixel (u, v): the point at depth z is z·ray. Undistorts
  /// iteratively when there is distortion.
  Eigen::Vector3d ray(double u, double v) const;
  /// Pixel of a camera-frame point with z > 0 (distortion applied).
  Eigen::Vector2d project(const Eigen::Vector3d& p_C) const;
};

/// Intrinsics given in the config: every field that is set replaces the source's own value.
struct IntrinsicsOverride {
  std::optional<double> fx, fy, cx, cy, k1, k2, p1, p2;
  bool empty() const { return !fx && !fy && !cx && !cy && !k1 && !k2 && !p1 && !p2; }
  void apply(Intrinsics& k) const;
};

/// Throws InputError naming `where` unless sizes are positive and fx, fy > 0, all finite.
void validate_intrinsics(const Intrinsics& k, const std::string& where);

/// One RGB-D frame. Buffers are row-major, width·height pixels, row 0 at the top.
struct Frame {
  std::uint64_t index = 0;        ///< 0-based position in the source's sequence (counts on across loops)
  std::int64_t timestamp_ns = 0;  ///< capture time, nanoseconds on the source's clock; non-decreasing
  Intrinsics intrinsics;          ///< of both images (width, height included)
  std::vector<std::uint8_t> rgb;  ///< 3 bytes per pixel, R G B, 8-bit sRGB
  std::vector<float> depth_m;     ///< metres along the optical axis (z in C), 0 = invalid
  /// Ground-truth camera-to-world pose (C → W) when the source has one (synthetic, 7-Scenes, TUM
  /// with groundtruth.txt); a proper rigid transform.
  std::optional<Eigen::Isometry3d> T_world_camera;
  std::string origin;  ///< where the frame came from (file names), for messages

  int width() const { return intrinsics.width; }
  int height() const { return intrinsics.height; }
  std::size_t pixels() const {
    return static_cast<std::size_t>(intrinsics.width) * static_cast<std::size_t>(intrinsics.height);
  }
  /// Sizes the buffers for the intrinsics (keeps their capacity).
  void resize_buffers();
};

/// A problem with one frame (unreadable image, size mismatch, bad pose, time going backwards). The
/// source has moved past it, so a caller may log it and go on (SourceConfig::skip_bad_frames);
/// every other InputError from a source is fatal.
class FrameError : public InputError {
 public:
  using InputError::InputError;
};

/// "<file>: frame <index>: <what>".
[[noreturn]] void throw_frame_error(const std::string& file, std::uint64_t frame, const std::string& what);

/// What a source is, for logs and for callers that size buffers.
struct SourceInfo {
  std::string type;                          ///< "synthetic", "frames", "tum", "klg", "openni2"
  std::string description;                   ///< scene name or path
  Intrinsics intrinsics;                     ///< nominal intrinsics of its frames
  double rate_hz = 30.0;                     ///< nominal frame rate
  bool has_ground_truth = false;             ///< frames carry T_world_camera
  std::optional<std::uint64_t> frame_count;  ///< frames until the end, when known (not when looping)
  bool live = false;                         ///< frames come at the device's pace (no pacing needed)
};

/// A stream of frames. Not thread-safe: one thread calls next()/read()/rewind().
class FrameSource {
 public:
  virtual ~FrameSource() = default;

  /// Fills `out` with the next frame (reusing its buffers) and returns true, or returns false at the
  /// end of the stream. Throws FrameError for a bad frame (the source has moved past it) and
  /// InputError for anything that ends the stream (a truncated file, a lost device).
  virtual bool read(Frame& out) = 0;
  /// Back to the first frame; the frames that follow are identical to the first pass (live sources
  /// cannot rewind and throw InputError).
  virtual void rewind() = 0;
  virtual SourceInfo info() const = 0;
  /// Milliseconds the last read() slept until the frame was due (realtime pacing); 0 when unpaced.
  virtual double last_wait_ms() const { return 0; }
  /// Passes over the next `n` frames without producing them; returns how many it passed over
  /// (fewer at the end of the stream). The default reads them into a scratch frame (an unreadable
  /// one, FrameError, counts as passed over); sources that can jump override it (synthetic: the
  /// frame index; frames: the read-ahead, so dropped frames are never decoded).
  virtual std::uint64_t skip(std::uint64_t n);
  /// Asks a paced source to hand out the newest frame due and drop the ones that came due while the
  /// caller was busy (latest wins) instead of every frame late; returns whether it does (false:
  /// unpaced, every frame comes). A caller that only wants the newest frame then reads when it is
  /// ready for one instead of reading frames it would discard.
  virtual bool drop_late_frames(bool /*on*/) { return false; }
  /// Frames the last read() dropped before the frame it returned (see drop_late_frames).
  virtual std::uint64_t last_dropped() const { return 0; }

  /// read() into a fresh frame; nullopt at the end.
  std::optional<Frame> next();
};

/// Back-projects every `stride`-th pixel (in u and v) with valid depth into W using the frame's
/// intrinsics (undistorting) and the given camera-to-world pose; colour from the same pixel.
/// Throws std::invalid_argument for stride < 1 or buffers that do not match the intrinsics.
Cloud depth_to_cloud(const Frame& frame, const Eigen::Isometry3d& T_world_camera, int stride = 1);

/// A 4×4 camera-to-world matrix as a rigid transform: the last row must be 0 0 0 1, the rotation
/// orthonormal within `tolerance` (max |RᵀR − I|) with det > 0; it is re-orthonormalized (nearest
/// rotation). Throws FrameError "<where>: frame <index>: ..." otherwise.
Eigen::Isometry3d rigid_from_matrix(const Eigen::Matrix4d& m, const std::string& where, std::uint64_t frame,
                                    double tolerance = 1e-3);

}  // namespace fovea::server::capture
