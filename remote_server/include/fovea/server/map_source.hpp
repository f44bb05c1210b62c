#pragma once
// Where the foveation pipeline gets the map M from. A snapshot is immutable once published, so a
// pipeline thread reads it without locks while the producer (fusion) builds the next one.
#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <optional>

#include "fovea/common/lod_map.hpp"
#include "fovea/common/point.hpp"
#include "fovea/server/rate/cell_versions.hpp"

namespace fovea::server {

class GazeCaster;

struct MapSnapshot {
  Cloud points;                          ///< map frame O, metres
  std::int64_t capture_time_ns = 0;      ///< system clock of the newest data in it (0 = static map)
  Eigen::Isometry3d camera = Eigen::Isometry3d::Identity();  ///< ᴼP of the newest frame
  std::uint64_t version = 0;
  /// The version each coarse cell of `points` last changed in (the live map; null for a static
  /// one): region reuse keeps a region while no cell of its cone changed (docs/RATE.md).
  std::shared_ptr<const rate::CellVersions> cells;
  /// The gaze ray caster of `points` (may be null): a one-time build for a static map, the live
  /// caster's view of the same frame for the fused map.
  std::shared_ptr<const GazeCaster> raycaster;
  /// The multi-resolution map of `points` (pipeline.sampling: lod), null otherwise.
  std::shared_ptr<const LodMap> lod;
  Eigen::Vector3f bounds_min = Eigen::Vector3f::Zero(), bounds_max = Eigen::Vector3f::Zero();  ///< of `points`
  /// cloud_position_sum(points), when the source computed it (the static map, once at load): the
  /// exact path's d0 fallback (no fovea point, no gaze hit) then takes no pass over the map per
  /// frame. nullopt: each such frame sums the map itself (the same value).
  std::optional<Eigen::Vector3d> points_sum;
  float read_ms = 0;    ///< reading the newest frame from its source (0 = static map)
  float fusion_ms = 0;  ///< tracking + fusing it + taking this snapshot (0 = static map)
  /// The live map's counters since it started (all zero for a static map): frames the source gave,
  /// fused, skipped (a newer frame replaced them while fusion was busy), lost (tracking, not fused),
  /// and means over the frames fused, milliseconds, of reading (without pacing waits), each fusion
  /// stage, taking the snapshot, and read → snapshot in all; surfels in the map now. lod_ms: of
  /// snapshot_ms, updating the live multi-resolution map (pipeline.sampling: lod; else 0).
  struct LiveStats {
    std::uint64_t frames_read = 0, frames_fused = 0, frames_skipped = 0, frames_lost = 0;
    double read_ms = 0, track_ms = 0, measure_ms = 0, index_ms = 0, associate_ms = 0, update_ms = 0;
    double clean_ms = 0, snapshot_ms = 0, fusion_ms = 0;
    double lod_ms = 0;
    std::uint64_t surfels = 0, stable_surfels = 0;
  } live;
};

/// Thread-safe: latest() may be called from any thread.
class MapSource {
 public:
  virtual ~MapSource() = default;
  virtual std::shared_ptr<const MapSnapshot> latest() const = 0;
};

/// A map loaded once from a file (one-shot and static-map streaming).
class StaticMapSource final : public MapSource {
 public:
  /// Loads the cloud and builds its gaze ray caster (points as discs of `hit_radius_m` facing the
  /// map origin; Embree's discs are two-sided), and with `build_lod` its multi-resolution map.
  /// Throws InputError for a bad file.
  StaticMapSource(const std::string& path, float hit_radius_m, bool build_lod = false);
  std::shared_ptr<const MapSnapshot> latest() const override { return snapshot_; }

 private:
  std::shared_ptr<const MapSnapshot> snapshot_;
};

}  // namespace fovea::server
