#pragma once
// One-shot offline mode: static map + profile + eye/gaze → encoded region files and stats.json.
// The contract other tools rely on (see README "One-shot mode"). remote_server --once fills the
// options from the server's config path (config file, --set, options), as the daemon does.
#include <Eigen/Core>
#include <optional>
#include <string>

#include "fovea/common/foveation.hpp"

namespace fovea::server {

struct OnceOptions {
  std::string map_path;                  ///< .pcd or .ply, map frame, metres
  std::string profile_path;              ///< config/profiles/*.yaml
  Eigen::Vector3d eye_m = Eigen::Vector3d::Zero();   ///< H, map frame
  Eigen::Vector3d gaze = Eigen::Vector3d::UnitZ();   ///< L, map frame, any length > 0
  std::string dump_dir;                  ///< created if missing
  bool dump_pcd = false;                 ///< also region_<k>.pcd (decoded) and all.pcd
  std::optional<CodecSpec> codec_override;  ///< replaces the profile's codec for every region
  std::string codec_origin = "--codec";      ///< where codec_override came from, for its errors (or pipeline.codec)
  float gaze_hit_radius_m = 0.005f;      ///< disc radius of map points for the gaze ray cast
  /// "exact" (the reference) or "lod" (pipeline.sampling).
  std::string sampling = "exact";
  /// Threads of the encoder pool (pipeline.encode_threads; the caller works too); 0: the shared pool.
  unsigned encode_threads = 0;
  /// pipeline.part_cache_mb: with lod, the fovea's map nodes go out as parts (codec::encode_parts)
  /// as the daemon sends them, from a cache of this frame's own; 0: every region encoded whole.
  unsigned part_cache_mb = 0;
  unsigned part_min_points = 1024;  ///< pipeline.part_min_points
};

struct OnceSummary {
  std::size_t points_in = 0, points_out = 0, bytes = 0;
  double d0_m = 0;
};

/// Runs the one-shot mode. Throws InputError for bad input (nothing is left in dump_dir that could
/// pass for a result: stats.json is written last, after every region file).
OnceSummary run_once(const OnceOptions& options);

}  // namespace fovea::server
