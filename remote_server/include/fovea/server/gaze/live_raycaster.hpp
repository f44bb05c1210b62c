#pragma once
// Incrementally updated gaze ray caster for the live map: it follows a keyed disc set through
// DiscChanges commits and publishes, per commit, an immutable view (a GazeCaster) that any number
// of threads cast against while the next commit is built. Readers never block and never see a
// half-applied commit.
//
// Structure (Embree behind a pimpl): the discs are binned into cubic cells of `block_size_m`; each
// non-empty cell (block) holds a base: its discs and a uniform grid over them (`cells_per_block`
// cells along an edge, each disc listed in the cells its bounding box overlaps, built by a counting
// sort); a bit mask of the base discs that left the set or changed; and a delta layer, the discs
// added or changed since the base was built, in a grid of its own with 4× coarser cells. A commit
// that touches a block copies and rebuilds only its mask and its delta (a few dozen to a few
// hundred discs), and folds the delta into a new base once it holds more than delta_min +
// delta_fraction × the base's discs, so the cost of a commit follows its changes, not the discs of
// the blocks they fall in. A view is an Embree scene with one user
// geometry whose primitives are the blocks (a BVH over a few thousand boxes, built per commit);
// a ray walks the base grid (skipping masked discs) and the delta grid of each block Embree hands
// it (3D DDA, nearest disc first, the same oriented-disc test as Embree's). Blocks are immutable once built and shared by reference counting,
// so a view keeps the blocks it was built from alive, however many commits follow.
//
// Why not one Embree scene of oriented discs per block (measured, tests/bench/raycaster_bench.cpp):
// a frame's changes are spread over the camera's view, so nearly every block in view changes each
// frame and its BVH build dominates; the grid is built about 4× faster (1 M discs, 20 k changes
// spread over the view: 115 k discs in 105 blocks rebuilt, 113 ms as Embree scenes, 20–28 ms as grids).
//
// GazeHit of a view: `key` is the disc's DiscChanges key, `surfel_id` that key truncated to 32 bits.
#include <cstddef>
#include <cstdint>
#include <memory>

#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server {

struct LiveRaycasterConfig {
  float block_size_m = 0.5f;  ///< edge of a block's cubic cell (metres, > 0)
  /// Resolution of a block's uniform grid: cells along its edge (1..64).
  int cells_per_block = 16;
  /// Threads regridding the changed blocks of a commit (1 or 2; the second only from 20 k discs).
  int threads = 2;
  /// Delta layer: a block's changed and new discs go into a small grid of their own (its base's
  /// old copies masked out) until they number more than delta_min + delta_fraction × the base's
  /// discs; then the commit folds them into a new base grid.
  std::size_t delta_min = 64;
  float delta_fraction = 0.25f;
};

/// What the last commit did: counts and wall times (milliseconds).
struct LiveCommitStats {
  std::size_t removed = 0, upserted = 0;
  std::size_t blocks = 0;          ///< non-empty blocks in the view
  std::size_t blocks_rebuilt = 0;  ///< base grids built (deltas folded) in this commit
  std::size_t discs_rebuilt = 0;   ///< discs in them
  std::size_t deltas_rebuilt = 0;  ///< delta grids built in this commit
  std::size_t delta_discs_rebuilt = 0;  ///< discs in them
  std::size_t discs = 0;           ///< discs in the view
  std::size_t delta_discs = 0;     ///< of those, in delta layers
  double validate_ms = 0;  ///< looking every key up, checking the changes
  double apply_ms = 0;     ///< editing the blocks' discs
  double blocks_ms = 0;    ///< rebuilding the changed blocks' grids
  double top_ms = 0;       ///< the view's BVH over the blocks
  double total_ms = 0;
};

/// Not thread-safe itself: one thread commits. The views it returns are (see GazeCaster).
class LiveRaycaster {
 public:
  /// Throws std::invalid_argument for a block size that is not finite and > 0.
  explicit LiveRaycaster(LiveRaycasterConfig config = {});
  ~LiveRaycaster();
  LiveRaycaster(const LiveRaycaster&) = delete;
  LiveRaycaster& operator=(const LiveRaycaster&) = delete;

  /// Applies one commit's changes and returns the view of the disc set after them (also view()).
  /// Removals apply before upserts. An upserted disc that Embree cannot take (non-finite centre,
  /// zero or non-finite normal, radius not > 0) keeps its key in the set but is not in the scene
  /// (its later removal is valid). Throws std::invalid_argument, with the set unchanged, when a
  /// removed key is not in the set, a key appears twice in `changes`, or a key is one of the two
  /// reserved values 2^64 − 1 and 2^64 − 2; std::runtime_error when Embree fails (the caster is then
  /// unusable).
  std::shared_ptr<const GazeCaster> commit(const DiscChanges& changes);

  /// The last committed view (a view that never hits before the first commit).
  std::shared_ptr<const GazeCaster> view() const;
  /// Keys in the set (including those whose disc is not in the scene).
  std::size_t keys() const;
  const LiveCommitStats& last_commit() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fovea::server
