#pragma once
// The `source:` section of config/server.yaml and the factory that turns it into a FrameSource.
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "fovea/server/capture/frame.hpp"

namespace YAML {
class Node;
}

namespace fovea {
template <typename Config>
class ConfigTable;
}

namespace fovea::server::capture {

struct SourceConfig {
  /// "synthetic" | "frames" (7-Scenes layout) | "tum" | "klg" | "openni2".
  std::string type = "synthetic";
  /// Directory (frames, tum), .klg file, or OpenNI2 device URI / .oni file ("" = first device).
  /// Not used by synthetic.
  std::string path;
  /// Frame rate, Hz: of the synthetic camera and of timestamps for `frames` (which has none); the
  /// requested mode of openni2. tum and klg carry their own timestamps.
  double rate_hz = 30.0;
  /// Hand out frames at their timestamps' pace (sleeping in read()). Off: as fast as they come
  /// (export, benchmarks, tests). Live sources are paced by the device either way.
  bool realtime = true;
  /// At the end, start again; timestamps and frame indices keep increasing.
  bool loop = false;
  /// Raw depth units per metre of the dataset's 16-bit depth; 0 = the format's own (frames 1000,
  /// tum 5000, klg 1000). Not used by synthetic and openni2 (which report millimetres).
  double depth_scale = 0.0;
  /// The axis of the dataset's world that points up: "y" (as is), "-y" (7-Scenes/KinectFusion style
  /// worlds whose first camera had y down) or "z" (motion-capture worlds); poses are rotated so that
  /// it becomes +y of the map frame.
  std::string dataset_up_axis = "y";
  /// Image size, pixels: of the synthetic renderer, of the openni2 mode, and of klg logs (which do
  /// not store it).
  int width = 640, height = 480;
  IntrinsicsOverride intrinsics;
  /// Bad frames (unreadable image, size mismatch, bad pose, time going backwards): false = stop with
  /// the error, true = report it through the warning sink and go on with the next frame.
  bool skip_bad_frames = false;
  /// tum: colour and depth are paired by nearest timestamp within this tolerance, seconds.
  double tum_max_time_difference_s = 0.02;
  /// frames, tum: image decoding threads, reading ahead (1 = decode on the caller's thread).
  int decode_threads = 2;

  struct Synthetic {
    std::string scene = "living_room";  ///< living_room, office or balloon (synth::kSceneNames)
    std::uint64_t seed = 1;             ///< same seed → identical frames
    bool noise = true;                  ///< Kinect-like depth noise, quantization and dropouts
    std::uint64_t frames = 0;           ///< length of the sequence, 0 = unbounded
    int threads = 2;                    ///< render threads (≥ 1)
    double trajectory_period_s = 30.0;  ///< the camera path is closed and repeats with this period
  } synthetic;
};

/// The `source.*` keys (type, range, help): the server's key table includes them, so the loader,
/// `--set source.*` and `--help-config` all come from here.
const ConfigTable<SourceConfig>& source_table();

/// Parses the `source:` mapping. Every key is optional (defaults above); unknown keys, wrong types and
/// out-of-range values throw InputError "<where>: key 'source.<key>' ..." (`where` is the file).
SourceConfig parse_source_config(const YAML::Node& source, const std::string& where);

/// Reads `path` (server.yaml) and parses its `source:` section (defaults when it has none). Other
/// top-level sections are not this function's business and are left alone.
SourceConfig load_source_config(const std::string& path);

/// Command-line overrides of server.yaml (--source, --path, --scene).
struct SourceOverrides {
  std::optional<std::string> type, path, scene;
};
/// Applies the overrides that are set; throws InputError naming the option for an unknown source
/// type or scene.
void apply_overrides(SourceConfig& config, const SourceOverrides& overrides);

/// Receives a message for each frame that was skipped (skip_bad_frames) and other warnings.
using WarningSink = std::function<void(std::string_view)>;

/// Builds the configured source, wrapped for realtime pacing, looping and skipping as configured.
/// Throws InputError for a source that cannot be opened (missing directory, no device, openni2 not
/// built, ...), naming the path.
std::unique_ptr<FrameSource> make_source(const SourceConfig& config, WarningSink warn = {});

/// One line per effective setting, for the daemon's start-up log.
std::string describe(const SourceConfig& config);

}  // namespace fovea::server::capture
