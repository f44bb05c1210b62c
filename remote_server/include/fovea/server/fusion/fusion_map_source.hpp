#pragma once
// The live map M: a capture source fused into a SurfelMap on its own thread, published as immutable
// MapSnapshots for the foveation pipeline.
//
// Threads: a reader thread reads the source (at its own pace: realtime sources sleep between
// frames) into a one-frame slot; the fusion thread takes the frame in the slot, estimates the pose
// (ground truth or ICP), fuses, and after every frame builds a new snapshot (stable surfels as
// points, bounds, camera pose, version, gaze ray caster) that replaces the previous one with a
// shared_ptr swap under a mutex (latest wins). A reader of latest() therefore never waits for fusion
// and never sees a half-updated map. The stable points are written in one pass (SurfelMap::to_cloud into a buffer) into
// the buffer of an earlier snapshot that nobody holds any more (the fusion thread keeps the last four
// it published; one still held by a reader is never touched), so a frame allocates no new cloud. The gaze ray caster follows the map frame by frame: the frame's
// changes to the stable set (SurfelMap::take_stable_changes) are committed into a LiveRaycaster on
// the fusion thread, and the snapshot carries that commit's view, so its hits are those of the same
// stable surfels as its points (GazeHit::key = the surfel's key).
//
// Never queued: with `skip_when_behind` (realtime and live sources) fusion always takes the newest
// frame and never works through a backlog. A paced source (realtime) drops the frames that come due
// while fusion is busy (FrameSource::drop_late_frames: never rendered or decoded), so the reader
// asks for the next frame as soon as fusion has taken the last one: it is read (rendered) while
// that one is fused and is the newest due when it is ready; the dropped frames count as read and
// skipped, so frames_read follows the source's clock. A live device's frames come at its own pace:
// each replaces one that fusion has not taken yet (counted as skipped). Without `skip_when_behind`
// (offline runs) the reader waits for the slot to be free, so every frame is fused (reading still
// overlaps fusion). Every snapshot carries the counters and per-stage means (MapSnapshot::live).
#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "fovea/server/capture/frame.hpp"
#include "fovea/server/fusion/surfel_map.hpp"
#include "fovea/server/map_source.hpp"

namespace fovea::server::fusion {



/// One pose of a trajectory: frame timestamp (source clock, ns) and T_world_camera (C → W).
struct StampedPose {
  std::int64_t timestamp_ns = 0;
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();
};

/// Offline run: reads `source` to its end (or `max_frames`, 0 = all), estimates each pose as
/// configured (config.track) and fuses it into `map`. Returns one pose per frame read, in order.
/// Throws InputError for a source without ground truth under track gt.
std::vector<StampedPose> fuse_source(capture::FrameSource& source, SurfelMap& map, const FusionConfig& config,
                                     std::uint64_t max_frames = 0);

/// Writes a TUM RGB-D trajectory: "timestamp tx ty tz qx qy qz qw" per line (seconds, metres, unit
/// quaternion of the rotation C → W). Throws std::runtime_error when the file cannot be written.
void write_tum_trajectory(const std::string& path, const std::vector<StampedPose>& poses);

/// What a live map publishes besides its points, and how it reads its source.
struct LiveMapOptions {
  /// A paced or live source: fusion takes the newest frame and counts the ones it passed over.
  bool skip_when_behind = false;
  /// pipeline.sampling: lod: every snapshot also carries the live multi-resolution map of its
  /// stable surfels (MapSnapshot::lod, followed through the change feed: live_lod.hpp).
  bool lod = false;
  /// stream.rate_control: auto: every snapshot carries the version each coarse cell last changed in
  /// (MapSnapshot::cells, for per-region reuse). It reads every point of the snapshot (3.5 ms at
  /// 254 k), so it is made only when something uses it.
  bool cell_versions = false;
};

class FusionMapSource final : public MapSource {
 public:
  /// Starts the reader and fusion threads. Throws std::invalid_argument for a null source.
  FusionMapSource(std::unique_ptr<capture::FrameSource> source, FusionConfig config, LiveMapOptions options = {});
  /// Stops and joins the fusion thread.
  ~FusionMapSource() override;
  FusionMapSource(const FusionMapSource&) = delete;
  FusionMapSource& operator=(const FusionMapSource&) = delete;

  /// Thread-safe. Null until the first frame has been fused.
  std::shared_ptr<const MapSnapshot> latest() const override;

  /// Asks the fusion thread to stop after the frame in hand and joins it. Idempotent.
  void stop();
  /// The source has ended (or failed); the last snapshot stays.
  bool finished() const { return finished_.load(); }
  /// The error that ended fusion ("" = none or not ended).
  std::string error() const;
  std::uint64_t frames_fused() const { return frames_.load(); }
  std::uint64_t frames_skipped() const { return skipped_.load(); }

 private:
  void run();

  std::unique_ptr<capture::FrameSource> source_;
  FusionConfig config_;
  LiveMapOptions options_;
  mutable std::mutex mutex_;
  std::shared_ptr<const MapSnapshot> snapshot_;
  std::string error_;
  std::atomic<bool> stop_{false}, finished_{false};
  std::atomic<std::uint64_t> frames_{0}, skipped_{0};
  std::thread thread_;
};

}  // namespace fovea::server::fusion
