#pragma once
// Live surfel map M (paper §3.2.2): ElasticFusion-style fusion of RGB-D frames with known camera
// poses, on the CPU.
//
// Frames and units: surfel positions and normals are in the world/map frame W (metres, unit
// normals); the camera frame C and the pose T_world_camera (C → W) follow capture/frame.hpp;
// timestamps are the frame's timestamp_ns (nanoseconds, source clock).
//
// Fusion of one frame (SurfelMap::measure, then SurfelMap::fuse):
//  1. Measurement maps at 1/`scale` of the frame's resolution (a measurement pixel is a scale×scale
//     block of frame pixels: depth averaged over those within the depth-jump limit of the block's
//     first pixel, colour averaged): per pixel the camera-frame vertex, normal (central differences
//     over ±max(1, normal_radius_px/scale) measurement pixels, none across depth jumps), radius
//     r = √2·z/f / max(|n_z|, 0.26) (f of the measurement maps: the disc covering the pixel footprint,
//     larger at grazing angles) and the ElasticFusion measurement confidence α = exp(−γ²/(2·0.6²)),
//     γ = distance of the pixel from the image centre, normalized. The tracker uses the same maps.
//  2. Index map (ElasticFusion's supersampled one): every surfel nearer than a far plane (max_depth_m
//     + the association reach + 0.25 m) is projected into the current view onto a grid of
//     `index_supersample`² cells per measurement pixel; per cell the nearest one whose normal faces
//     the camera is kept (a lock-free 64-bit depth|index minimum on all threads). So a surfel lies in
//     exactly one measurement pixel's block, and surfels hidden at pixel resolution behind a neighbour
//     still associate instead of being duplicated. Unstable surfels (c < confidence_threshold) not
//     updated for `unstable_window_s` are removed in the same pass. Only the surfels of the 0.25 m
//     voxels that meet the view's frustum are visited, and out of view only those of voxels whose
//     bound on their unstable surfels' update time says one may be due (voxel_index.hpp).
//  3. Projective data association: a measurement is associated with a surfel of its own block that
//     lies within `association_distance_m`·(1 + z²) of the measured point along the normal and within
//     2 radii across it, with normals within `association_normal_deg`, preferring the one closest to
//     the measurement's ray (then the most confident). A measurement without one takes the nearest surfel
//     of the neighbouring blocks (same gates) that no other measurement claimed (a claim on its block
//     entry: a surfel is in at most one);
//     when all are claimed and one lies within a pixel footprint (r/√2) across, it is redundant and
//     dropped.
//  4. Update: p ← (c·p + α·v)/(c + α), likewise normal (renormalized), colour and radius, c ← c + α,
//     last-update time ← t. A surfel is claimed by one measurement, so it is updated at most once
//     per frame, and the measurements update in parallel without locks.
//  5. Unmatched measurements become new surfels (c = α, init = last-update time = t).
//  6. Cleaning: surfels of the same or of adjacent blocks closer than `merge_distance_factor`·radius
//     with normals within `merge_normal_deg` are merged (confidence-weighted) into one; surfels of the
//     view that the measurement sees through (free-space violation: more than
//     `free_space_margin_m`·(1+z) in front of the measured surface) go at once when unstable, and
//     lose `free_space_penalty` of confidence when stable (going when it is used up), so moving
//     objects leave no trails. Finally the model as seen from this pose (per measurement pixel the
//     updated, new or nearest surfel: vertex and normal) is kept as view() for tracking the next
//     frame (the model is predicted once per frame, never per ICP iteration).
//  7. Memory cap (eviction policy): when the map exceeds max_surfels after a frame, surfels are
//     evicted least recently updated first (ties: unstable before stable, then lowest confidence),
//     so what the camera is looking at now survives and the longest-unseen parts of the map go first.
//
// Change feed (take_stable_changes): every surfel has a 64-bit key, unique for the map's lifetime.
// The map keeps, per surfel, the disc it last put into the feed; after each frame it looks only at
// the surfels that frame touched (updated, added, merged into, penalized, removed, evicted), so the
// feed costs O(touched) per frame, never O(map). A touched stable surfel goes into `upserted` when
// it became stable or its disc moved more than kFeedMoveFraction·radius, turned more than
// kFeedNormalDeg or changed radius by more than kFeedRadiusFraction since it was last reported; a
// reported surfel that was removed, merged away, evicted or became unstable goes into `removed`.
// Changes between two calls are coalesced (a key appears once, in one list; a surfel that appeared
// and went between two calls does not appear at all).
// A reported disc carries the surfel's colour at that moment (Disc::rgb, for the live
// multi-resolution map); a change of colour alone is not reported.
//
// Storage order: removal is O(removed) (the last surfel moves into the hole) and new surfels are
// appended, so the surfel array drifts out of spatial order. Once kCompactFraction of the map has
// been put out of order since the last time (added, moved into a hole, or changed voxel), the
// surfels are re-sorted by voxel (0.25 m cubes in Morton order, a voxel's surfels in their previous
// order; voxel_index.hpp): the projection, the index map's gate copies, the update and the merging
// then read and write surfels of one voxel from contiguous memory instead of scattered records, so
// the cache misses follow the view more than the map. surfels() order therefore changes between frames
// (deterministically: a given input gives the same order every run); keys do not.
//
// The per-pixel stages (merging on bands of rows, each leaving out its last row, which is merged
// afterwards) and the projection run on `threads` threads.
// Thread-safety: a SurfelMap is not thread-safe; one thread fuses while nobody else reads it (take a
// copy of surfels() for other threads).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "fovea/common/point.hpp"
#include "fovea/server/capture/frame.hpp"
#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server::fusion {

namespace detail {
class VoxelIndex;
}

/// One surfel: every field of §3.2.2.
struct Surfel {
  Eigen::Vector3f position = Eigen::Vector3f::Zero();  ///< W, metres
  Eigen::Vector3f normal = Eigen::Vector3f::UnitZ();   ///< W, unit
  Eigen::Vector3f colour = Eigen::Vector3f::Zero();    ///< sRGB, 0..255 (float, averaged)
  float confidence = 0.f;                              ///< weight c, sum of measurement confidences
  float radius_m = 0.f;                                ///< disc radius, metres
  std::int64_t init_time_ns = 0;                       ///< timestamp of the frame that created it
  std::int64_t update_time_ns = 0;                     ///< timestamp of the last frame that updated it
  std::uint64_t key = 0;                               ///< unique for the map's lifetime, never reused (≥ 1)
};

/// The `fusion:` section of config/server.yaml (read, with its ranges, by the server's key table in
/// config.cpp: `--set fusion.*`, `--help-config`). Units in the names.
struct FusionConfig {
  std::size_t max_surfels = 2'000'000;   ///< memory cap (eviction policy above)
  int threads = 2;                       ///< per-pixel worker threads (≥ 1)
  double min_depth_m = 0.3, max_depth_m = 3.5;  ///< measurements outside are ignored
  double association_distance_m = 0.01;  ///< along the normal, scaled by (1 + (z/1 m)²)
  double association_normal_deg = 30.0;
  double max_radius_m = 0.05;            ///< radius cap (grazing measurements)
  double confidence_threshold = 10.0;    ///< c ≥ this: stable (exported, streamed, ray cast)
  double unstable_window_s = 1.0;        ///< unstable and not updated for this long: removed
  double merge_distance_factor = 0.5;    ///< merge when closer than this × the smaller radius
  double merge_normal_deg = 15.0;
  double free_space_margin_m = 0.05;     ///< in front of the measurement by more: violation
  double free_space_penalty = 2.0;       ///< confidence lost per violation
  double depth_edge_jump_m = 0.05;       ///< no normal across a depth step larger than this·(1 + z)
  int normal_radius_px = 2;              ///< normals from the neighbours this many frame pixels away
  int scale = 2;                         ///< measurement maps at 1/scale of the frame resolution (1..4)
  int index_supersample = 4;             ///< index-map cells per measurement pixel along each axis (1..8)

  // Live map (FusionMapSource).
  std::string track = "gt";              ///< camera pose: "gt" (the source's ground truth) | "icp"
  std::string on_loss = "relocalize";    ///< icp lost: "relocalize" (skip, retry from the last good pose) | "reset"
};

/// What one fuse() did (counts and per-stage wall times, milliseconds).
struct FuseStats {
  std::size_t measurements = 0, associated = 0, added = 0, redundant = 0;
  std::size_t merged = 0, removed_unstable = 0, removed_free_space = 0, evicted = 0;
  std::size_t evicted_current = 0;  ///< of the evicted: updated or added by this frame (what the camera sees)
  std::size_t projected = 0;  ///< surfels the index map's projection visited (those of the voxels in view or due to expire)
  std::size_t compacted = 0;  ///< surfels re-sorted into voxel order after this frame (0: no compaction; its time is in clean_ms)
  double measure_ms = 0, index_ms = 0, associate_ms = 0, update_ms = 0, clean_ms = 0;
  double total_ms() const { return measure_ms + index_ms + associate_ms + update_ms + clean_ms; }
};

/// Step 1's output: per measurement pixel (1/scale of the frame's resolution, row-major), camera
/// frame C. A pixel with alpha > 0 has a vertex and normal; depth alone (> 0) is still used for the
/// free-space test.
struct MeasurementMaps {
  capture::Intrinsics k;            ///< of the maps (the frame's, scaled)
  std::int64_t timestamp_ns = 0;
  std::vector<float> depth;         ///< metres, 0 = none
  std::vector<Eigen::Vector3f> vertex, normal;  ///< C; normal faces the camera
  std::vector<float> radius, alpha; ///< alpha 0 = no vertex/normal
  std::vector<std::array<std::uint8_t, 3>> rgb;
  double measure_ms = 0;
  std::size_t pixels() const { return depth.size(); }
};

/// The model as seen from a pose, per pixel of a view: vertex and normal in W (normal zero = none).
struct ModelView {
  capture::Intrinsics k;
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();
  std::vector<Eigen::Vector3f> vertex, normal;
  bool empty() const { return vertex.empty(); }
};

/// Model prediction: per pixel of a view, the nearest surfel (−1 = none).
struct Prediction {
  int width = 0, height = 0;
  std::vector<std::int32_t> index;  ///< surfel index per pixel, −1 = none
};

class SurfelMap {
 public:
  /// Throws std::invalid_argument for threads < 1 or non-positive limits.
  explicit SurfelMap(FusionConfig config = {});
  ~SurfelMap();
  SurfelMap(SurfelMap&&) noexcept;
  SurfelMap& operator=(SurfelMap&&) noexcept;

  /// Fuses a frame (depth in metres, colour, intrinsics) seen from T_world_camera (C → W) at
  /// frame.timestamp_ns. Distortion is ignored (pinhole). Throws std::invalid_argument for buffers
  /// that do not match the intrinsics.
  FuseStats fuse(const capture::Frame& frame, const Eigen::Isometry3d& T_world_camera);
  /// Step 1 alone (shared by tracking and fusion). Throws std::invalid_argument for buffers that do
  /// not match the intrinsics or intrinsics that do not fit (non-positive size or focal length).
  MeasurementMaps measure(const capture::Frame& frame) const;
  /// Steps 2–7 for measurements of measure().
  FuseStats fuse(const MeasurementMaps& m, const Eigen::Isometry3d& T_world_camera);

  /// The model seen from the pose of the last fuse() (empty before the first and after clear()).
  const ModelView& view() const { return view_; }
  /// The model (all surfels) seen from T_world_camera at the resolution of intrinsics k.
  ModelView render(const capture::Intrinsics& k, const Eigen::Isometry3d& T_world_camera) const;
  /// Index map of the stable surfels (or all) seen from T_world_camera with intrinsics k.
  Prediction predict(const capture::Intrinsics& k, const Eigen::Isometry3d& T_world_camera,
                     bool stable_only = true) const;

  const std::vector<Surfel>& surfels() const { return surfels_; }
  std::size_t size() const { return surfels_.size(); }
  std::size_t stable_count() const;
  bool stable(const Surfel& s) const { return s.confidence >= config_.confidence_threshold; }
  const FusionConfig& config() const { return config_; }
  /// Removes every surfel (reported ones go into the feed's `removed`); keys are not reused.
  void clear();
  /// Re-sorts the surfels into voxel order now (see the comment at the top; fuse() does it by
  /// itself once kCompactFraction of the map is out of order). Changes surfels() order only: the
  /// surfels, their keys and the change feed stay as they are.
  void compact();
  static constexpr double kCompactFraction = 0.125;

  /// The changes of the stable-surfel set since the previous call (the first call: all of it), as
  /// keyed discs for an incrementally updated gaze ray caster (see the comment at the top).
  DiscChanges take_stable_changes();
  static constexpr float kFeedMoveFraction = 0.25f;   ///< of the radius
  static constexpr float kFeedNormalDeg = 10.0f;
  static constexpr float kFeedRadiusFraction = 0.25f;

  /// Stable surfels (or all) as a coloured cloud, in surfels() order.
  Cloud to_cloud(bool stable_only = true) const;
  /// The same into `out` (replacing what it held, its capacity reused: no allocation once it is
  /// large enough), in one pass that also gives the points' bounds (lo = hi = 0 for none).
  void to_cloud(bool stable_only, Cloud& out, Eigen::Vector3f& lo, Eigen::Vector3f& hi) const;
  /// Stable surfels (or all) as oriented discs for the gaze ray caster.
  std::vector<Disc> to_discs(bool stable_only = true) const;
  /// Writes the stable surfels to .ply or .pcd (by extension). Throws InputError for another
  /// extension, std::runtime_error when the file cannot be written.
  void save(const std::string& path, bool stable_only = true) const;

 public:
  /// The fields the association and merge gates read, copied from the surfels of a measurement
  /// pixel's block once a frame, as a structure of arrays (one lane per block entry, 128 bytes per
  /// pixel): the hot loops stream through them instead of visiting the surfels, and the gates test
  /// the four entries at once (updates and merges write the copies back).
  struct alignas(64) HotBlock {
    float px[4], py[4], pz[4], radius_m[4];
    float nx[4], ny[4], nz[4], confidence[4];
  };

 private:
  /// Projects the surfels onto `cells` (S² cells per pixel of k, block-major: the S×S cells of a pixel
  /// are contiguous), each cell the nearest (camera z float bits << 32 | index), ~0 = none. Only the
  /// surfels of the voxels that meet the view's frustum (nearer than `far_m`) are visited. With
  /// `expired` (from fuse() only), unstable surfels not updated within the window at `now_ns` are
  /// listed there instead, from every voxel whose bound says one may be due (in view or not), and
  /// the bounds of the voxels visited are made exact. With `cells_clear`, `cells` is all ~0 already
  /// when it has the size needed (fuse() clears it as it reads it) and is not filled again. Returns
  /// how many surfels it visited.
  std::size_t project(const capture::Intrinsics& k, int S, const Eigen::Isometry3d& T_world_camera, bool stable_only,
               std::vector<std::uint64_t>& cells, std::vector<std::uint32_t>* expired, std::int64_t now_ns,
               double far_m = std::numeric_limits<double>::infinity(), bool cells_clear = false) const;
  /// Removes the surfels listed (each once) in O(listed); the feed hears of the reported ones.
  void remove_listed(std::vector<std::uint32_t>& list);
  void evict_to_cap(FuseStats& stats, std::int64_t now_ns);
  /// Feed bookkeeping (see take_stable_changes).
  struct Reported {
    Disc disc{Eigen::Vector3f::Zero(), Eigen::Vector3f::UnitZ(), 0.f};  ///< as last put into the feed
    std::int32_t slot = -1;  ///< its entry in pending_, −1 = none
    bool in_set = false;     ///< in the stable set as the feed has told it (after the pending entries)
    bool known = false;      ///< in the set the consumer holds (as of the last take)
  };
  struct PendingEntry {
    enum Kind : std::uint8_t { kNone, kUpsert, kRemove } kind = kNone;
    std::uint64_t key = 0;
    std::int64_t index = -1;  ///< the surfel's index, −1 once it is gone
  };
  bool feed_due(std::size_t i) const;  ///< whether feed_check(i) has anything to do (read-only)
  void feed_check(std::size_t i);  ///< after surfel i changed (alive)
  void feed_leave(std::size_t i);  ///< surfel i leaves the stable set (unstable, or about to die)
  void feed_moved(std::size_t from, std::size_t to);  ///< surfel data moved from index `from` to `to`

  FusionConfig config_;
  std::vector<Surfel> surfels_;
  std::vector<Reported> reported_;  ///< parallel to surfels_
  std::size_t disorder_ = 0;        ///< surfels put out of voxel order since the last compaction (added, moved, voxel changed)
  std::vector<Surfel> surfels_tmp_;      ///< compaction's scratch
  std::vector<Reported> reported_tmp_;
  std::vector<PendingEntry> pending_;
  std::uint64_t next_key_ = 1;
  float feed_cos_normal_ = 0.f;
  ModelView view_;
  // Per-frame scratch, kept to avoid reallocation.
  std::vector<std::uint8_t> dead_;          ///< parallel to surfels_, all zero between frames
  std::vector<std::uint8_t> claimed_;       ///< per block entry: claimed by a measurement this frame
  std::vector<std::uint64_t> cells_;        ///< the index map (project()), all ~0 between frames
  std::vector<std::uint64_t> block_cells_;  ///< per measurement pixel its nearest surfels (cells), nearest first
  std::vector<HotBlock> block_hot_;         ///< per measurement pixel: its block's surfels' gate fields (lanes of block_cells_)
  std::vector<std::uint8_t> block_n_;       ///< per measurement pixel: how many entries its block has (0..4)
  std::vector<std::int32_t> match_;
  std::vector<std::int32_t> entry_;         ///< per measurement pixel the block entry it updates, −1 = none
  std::unique_ptr<detail::VoxelIndex> voxels_;  ///< the surfels per voxel (voxel_index.hpp)
};

}  // namespace fovea::server::fusion
