#pragma once
// Re-assembles frames from regions that arrive on parallel streams (§3.3): by frame id and capture
// timestamp, released when complete or at a deadline, a late region filled with its previous
// version. Pure logic with time injected; not thread-safe (one owner).
#include <cstdint>
#include <map>
#include <memory>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea::client {

struct DecodedRegion {
  std::uint64_t frame_id = 0;
  std::uint8_t index = 0, count = 0;
  std::int64_t capture_time_ns = 0;  ///< server clock
  std::uint64_t gaze_sequence = 0;
  float voxel_size_m = 0;
  std::size_t wire_bytes = 0;
  std::int64_t arrival_ns = 0;       ///< client clock, when the chunk was read
  double decode_ms = 0;
  Cloud points;                      ///< O frame, metres
};

/// A region record "unchanged since frame `since_frame_id`" (rate control, docs/RATE.md): the copy
/// of region `index` the operator decoded at that frame stands for frame `frame_id`.
struct UnchangedRegion {
  std::uint64_t frame_id = 0;
  std::uint8_t index = 0, count = 0;
  std::uint64_t since_frame_id = 0;
  std::int64_t capture_time_ns = 0;  ///< of frame_id, server clock
  std::uint64_t gaze_sequence = 0;   ///< of frame_id
};

struct AssembledFrame {
  std::uint64_t frame_id = 0;
  std::int64_t capture_time_ns = 0;
  std::uint64_t gaze_sequence = 0;
  std::vector<std::shared_ptr<const DecodedRegion>> regions;  ///< index = region; null if never seen
  unsigned filled_from_previous = 0;  ///< regions taken from an older frame
  unsigned missing = 0;               ///< regions with nothing to show
  unsigned reused = 0;                ///< regions the server marked unchanged, shown from the copy held
  bool complete = false;              ///< every region of this frame arrived in time
  std::int64_t first_arrival_ns = 0;
};

struct SyncConfig {
  double deadline_ms = 50;       ///< after the first region of a frame, wait at most this long
  std::size_t max_pending = 16;  ///< frames in assembly; the oldest is released beyond this
};

struct SyncCounters {
  std::uint64_t frames_released = 0, frames_complete = 0;
  std::uint64_t late_chunks = 0;          ///< arrived after their frame was released or superseded
  std::uint64_t out_of_order_chunks = 0;  ///< older frame id than one already seen on that region
  std::uint64_t dropped_frames = 0;       ///< frame ids never shown (gaps between released frames)
  std::uint64_t filled_regions = 0;
  std::uint64_t reused_regions = 0;   ///< "unchanged since" records resolved from the copy held
  std::uint64_t reuse_misses = 0;     ///< records for a copy not held (its frame was never received)
};

class SyncBuffer {
 public:
  explicit SyncBuffer(SyncConfig cfg = {}) : cfg_(cfg) {}

  /// Adds a region; returns the frames this releases (in frame order).
  std::vector<AssembledFrame> add(std::shared_ptr<const DecodedRegion> r, std::int64_t now_ns);
  /// Adds an "unchanged since" record: the region of frame u.since_frame_id held here stands for
  /// u.frame_id. If that copy is not held (never received, or another session), the region is
  /// shown from the newest copy (if any) and the frame does not count as complete.
  std::vector<AssembledFrame> add_unchanged(const UnchangedRegion& u, std::int64_t now_ns);
  /// Releases frames whose deadline passed.
  std::vector<AssembledFrame> poll(std::int64_t now_ns);
  /// Starts a new session (after a reconnect, frame ids restart at 1): drops the frames in
  /// assembly, the last released id and the previous regions; keeps the counters.
  void reset_session();

  const SyncCounters& counters() const { return c_; }

 private:
  struct Pending {
    std::vector<std::shared_ptr<const DecodedRegion>> regions;
    unsigned have = 0;
    unsigned reused = 0, unresolved = 0;  ///< records resolved from a held copy / not resolved
    std::int64_t first_arrival_ns = 0;
    std::int64_t capture_time_ns = 0;  ///< the frame's own stamps (a reused region carries its old ones)
    std::uint64_t gaze_sequence = 0;
    bool stamped = false;
  };
  /// The pending frame for `frame_id`, created with `count` regions; null when the frame was
  /// released already (counted as late) or `index` does not fit.
  Pending* slot(std::uint64_t frame_id, std::uint8_t index, std::uint8_t count, std::int64_t now_ns);
  void complete_or_bound(std::uint64_t frame_id, Pending& p, std::vector<AssembledFrame>& out);
  AssembledFrame release(std::uint64_t id, Pending& p, bool complete);
  void release_through(std::uint64_t id, bool complete_last, std::vector<AssembledFrame>& out);

  SyncConfig cfg_;
  SyncCounters c_;
  std::map<std::uint64_t, Pending> pending_;
  std::uint64_t last_released_ = 0;
  std::map<std::uint8_t, std::uint64_t> newest_on_region_;
  /// The newest version of each region (by region count and index) for filling late regions.
  std::map<std::pair<std::uint8_t, std::uint8_t>, std::shared_ptr<const DecodedRegion>> previous_;
};

}  // namespace fovea::client
