#pragma once
// The live map's multi-resolution map (pipeline.sampling: lod with a capture source): a LodMap that
// follows the stable surfels through the change feed (SurfelMap::take_stable_changes, one
// DiscChanges a fused frame: disc centres as points, Disc::rgb as colours, keyed by the surfel's
// key) and is published with each snapshot, immutable, while the next frame's changes go on.
//
// Structure: a few LodMaps (`maps`, 3 by default) and a log of the changes of the frames since the
// oldest of them. A commit appends the frame's changes to the log, takes the freshest map that
// nobody else holds (no snapshot, no reader), applies to it the frames it has not had (LodMap::apply:
// O(changes·depth), whatever the map's size; the nodes it does not touch keep their runs of
// points), lays it out again as a build does once the changes since it last did reach 1/8 of the
// map (LodMap::compact, O(map): amortized O(8) a change) and returns it; a map handed out is never changed
// while anyone else holds it. In steady state two maps take turns (the one published last is
// held by the newest snapshot), so a frame's changes are applied about twice. When every map is
// held, the freshest is copied (O(map), counted in LiveLodCommit::copied), and a map held longer
// than kMaxLag frames is let go to its holders, so the log stays bounded.
//
// Memory: `maps` × LodMap::memory() (54 B a point measured on office1) plus the log.
// Not thread-safe: one thread (fusion's) commits; the maps it returns may be read by any number.
#include <cstdint>
#include <deque>
#include <memory>
#include <vector>

#include "fovea/common/lod_map.hpp"
#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server::fusion {

/// What the last commit did.
struct LiveLodCommit {
  std::size_t removed = 0, upserted = 0;  ///< this frame's changes
  std::size_t frames_applied = 0;  ///< frames' changes applied to the map returned (1 when it was the previous one)
  bool copied = false;             ///< every map was held: the freshest was copied
  double ms = 0;                   ///< wall time of the commit
  bool compacted = false;          ///< the map returned was laid out again (LodMap::compact)
  double compact_ms = 0;           ///< of which LodMap::compact()
};

class LiveLod {
 public:
  /// Throws std::invalid_argument for fewer than 2 maps (and as LodMap for a bad config).
  explicit LiveLod(LodMapConfig config = {}, std::size_t maps = 3);

  /// The map of the stable set after `changes` (this frame's feed; the first commit: all of it).
  /// Throws std::invalid_argument as LodMap::apply (a point farther than 131 km from the anchor).
  std::shared_ptr<const LodMap> commit(const DiscChanges& changes);
  const LiveLodCommit& last_commit() const { return last_; }
  /// Every map's memory, summed (what the live pyramid holds).
  std::size_t memory_bytes() const;

  static constexpr std::uint64_t kMaxLag = 64;
  /// A map is compacted once the changes applied since its last compaction reach 1/8 of its points.
  static constexpr std::size_t kCompactShare = 8;

 private:
  struct Frame {
    std::uint64_t version;
    std::vector<std::uint64_t> removed;
    std::vector<KeyedPoint> upserted;
  };
  struct Slot {
    std::shared_ptr<LodMap> map;  ///< null: let go (recreated as a copy when needed)
    std::uint64_t version = 0;    ///< frames applied to it
  };
  void catch_up(Slot& s);

  LodMapConfig config_;
  std::vector<Slot> slots_;
  std::deque<Frame> log_;  ///< frames (oldest first) newer than the oldest held map
  std::uint64_t version_ = 0;
  LiveLodCommit last_;
};

}  // namespace fovea::server::fusion
