#pragma once
// Recorded RGB-D datasets: readers for the 7-Scenes `frames` layout, the TUM RGB-D layout and
// ElasticFusion's .klg logs, a .klg writer, and the TUM exporter that turns any source into a
// dataset with ground truth. Poses in files are camera-to-world with the optical camera frame of
// frame.hpp (x right, y down, z forward), which is what all three formats use.
//
// Errors: a reader checks what it can when it opens (the frame list, the timestamps, the intrinsics)
// and throws InputError naming the file; a bad frame found while reading throws FrameError naming the
// file and the frame. None of them crashes on any input.
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "fovea/server/capture/frame.hpp"

namespace fovea::server::capture {

/// Common options of the dataset readers (a subset of SourceConfig).
struct DatasetOptions {
  double depth_scale = 0.0;             ///< raw units per metre; 0 = the format's default
  double rate_hz = 30.0;                ///< `frames` only: timestamps are index / rate_hz
  std::string up_axis = "y";            ///< "y", "-y" or "z": dataset world axis that becomes +y
  IntrinsicsOverride intrinsics;        ///< replaces the dataset's own values field by field
  int width = 640, height = 480;        ///< klg only (the format does not store the image size)
  double max_time_difference_s = 0.02;  ///< tum: colour/depth association tolerance
  /// frames, tum: images are decoded this many frames ahead on as many worker threads (1 = on the
  /// caller's thread, nothing ahead). Frames still come out in order, errors with their frame.
  int decode_threads = 2;
};

/// Rotation applied to dataset poses: T_map_camera = R_up · T_dataset_camera. Throws InputError
/// naming `where` for an unknown axis name.
Eigen::Isometry3d up_axis_rotation(const std::string& axis, const std::string& where);

/// 7-Scenes layout: DIR/frame-NNNNNN.color.{png,jpg}, .depth.png (16-bit, depth_scale default 1000,
/// 65535 = invalid too), optional .pose.txt (4×4 row-major camera-to-world; all frames or none),
/// optional camera-intrinsics.txt (3×3 K; default fx = fy = 585, cx = 320, cy = 240). Frame numbers
/// must be contiguous from the first one.
class FramesSource final : public FrameSource {
 public:
  FramesSource(const std::string& dir, const DatasetOptions& options);
  ~FramesSource() override;
  bool read(Frame& out) override;
  std::uint64_t skip(std::uint64_t n) override;  ///< the frames passed over are not decoded
  void rewind() override;
  SourceInfo info() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Writes up to `n_frames` frames of `source` (0 = until it ends) into `dir` in the 7-Scenes layout
/// that FramesSource reads: frame-NNNNNN.color.png, .depth.png (16-bit millimetres; beyond 65.5 m
/// as 0), .pose.txt (when the frame has a pose) and camera-intrinsics.txt (of the first frame; the
/// layout has no distortion, so frames with distortion are refused). Returns the frames written.
/// Throws InputError for I/O problems, naming the file.
std::uint64_t export_frames_dataset(FrameSource& source, const std::string& dir, std::uint64_t n_frames);

/// TUM RGB-D layout: DIR/rgb.txt and DIR/depth.txt ("timestamp path" lines, '#' comments,
/// non-decreasing timestamps), depth PNGs 16-bit (depth_scale default 5000), optional
/// groundtruth.txt ("timestamp tx ty tz qx qy qz qw", camera-to-world), optional intrinsics.txt
/// (written by export_tum_dataset: "width height fx fy cx cy k1 k2 p1 p2"; default TUM's 525, 525,
/// 319.5, 239.5). Colour and depth are paired as TUM's associate.py does (closest pairs first, each
/// image used once, |Δt| < max_time_difference_s); a frame has the depth image's timestamp and the
/// ground truth interpolated there (linear / slerp), none outside the ground truth's time span.
class TumSource final : public FrameSource {
 public:
  TumSource(const std::string& dir, const DatasetOptions& options);
  ~TumSource() override;
  bool read(Frame& out) override;
  void rewind() override;
  SourceInfo info() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Writes up to `n_frames` frames of `source` (0 = until it ends) into `dir` in the TUM layout:
/// rgb/<t>.png, depth/<t>.png (16-bit, 5000 per metre; depths beyond 13.1 m written as 0),
/// rgb.txt, depth.txt, groundtruth.txt (when the frames have poses), intrinsics.txt. Timestamps are
/// written in seconds with 6 decimals (microseconds). Creates `dir`; refuses a directory that
/// already holds rgb.txt. Returns the number of frames written. Throws InputError for I/O problems
/// (naming the file) and whatever the source throws.
std::uint64_t export_tum_dataset(FrameSource& source, const std::string& dir, std::uint64_t n_frames);

/// TUM depth PNG value of a depth in metres (what export writes, 0 for invalid or out of range).
std::uint16_t tum_depth_raw(float depth_m);

/// ElasticFusion / Kintinuous .klg log: int32 frame count, then per frame int64 timestamp (µs),
/// int32 depth bytes, int32 colour bytes, depth (zlib-compressed uint16 millimetres, or raw when the
/// size is exactly width·height·2), colour (JPEG, or raw RGB when exactly width·height·3; 0 bytes =
/// no colour). The format stores no image size or intrinsics: they come from `options.intrinsics`
/// (ElasticFusion's defaults 528, 528, 320, 240) and `options.width/height`. As in Logger2 the JPEG holds the RGB
/// bytes in the order OpenCV treats as BGR, so ElasticFusion reads its own logs' colours unchanged.
class KlgSource final : public FrameSource {
 public:
  KlgSource(const std::string& path, const DatasetOptions& options);
  ~KlgSource() override;
  bool read(Frame& out) override;
  void rewind() override;
  SourceInfo info() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Writes up to `n_frames` frames of `source` (0 = until it ends) into a .klg log at `path` (zlib
/// depth, JPEG colour, as Logger2), sized from the source's intrinsics. Returns the frames written.
/// Throws InputError for I/O problems (naming the file) and whatever the source throws.
std::uint64_t export_klg(FrameSource& source, const std::string& path, std::uint64_t n_frames);

/// ElasticFusion's default intrinsics for .klg logs.
Intrinsics klg_default_intrinsics();

/// Writes a .klg log. Depth is stored in millimetres (rounded; > 65.535 m as 0). Not thread-safe.
class KlgWriter {
 public:
  struct Options {
    bool compress_depth = true;  ///< zlib (as Logger2); false = raw uint16
    bool jpeg_colour = true;     ///< JPEG (as Logger2); false = raw RGB
    int jpeg_quality = 90;       ///< 1..100
  };
  /// Creates/truncates `path`; throws InputError naming it when that fails.
  KlgWriter(const std::string& path, int width, int height, const Options& options);
  KlgWriter(const std::string& path, int width, int height);
  ~KlgWriter();  ///< closes (finishing the header) if close() was not called; never throws
  KlgWriter(const KlgWriter&) = delete;
  KlgWriter& operator=(const KlgWriter&) = delete;

  /// Appends a frame of the writer's size; throws std::invalid_argument for another size and
  /// InputError for a write error.
  void write(const Frame& frame);
  /// Writes the frame count into the header and closes the file. Throws InputError on failure.
  void close();
  std::uint64_t frames_written() const { return count_; }

 private:
  std::string path_;
  int width_, height_;
  Options options_;
  std::FILE* file_ = nullptr;
  std::uint64_t count_ = 0;
  std::vector<unsigned char> scratch_;
};

}  // namespace fovea::server::capture
