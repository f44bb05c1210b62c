#pragma once
// Foveated sampling (Eq. 13): each occupied voxel of a grid anchored at the map origin is replaced
// by the centroid of its points (position and mean colour).
#include <cstdint>
#include <span>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea {

/// Voxel-centroid downsampling with voxel index floor(p / voxel_m) per axis, so the grid has its
/// origin at (0,0,0) and results are reproducible. Output order = order of each voxel's first point.
///
/// The sampler keeps its hash table and accumulators between calls: a frame loop that reuses one
/// sampler allocates nothing in steady state (fresh pages cost more than the sampling itself on a
/// VM). Not thread-safe: one sampler per thread.
class VoxelSampler {
 public:
  /// Replaces `out` with the sampled cloud. voxel_m <= 0 copies the input unchanged.
  void sample(std::span<const Point> cloud, double voxel_m, Cloud& out);

  /// sample() in pieces, for a caller that routes the points of one cloud to several grids in one
  /// pass (Foveator::run): open() starts an empty grid of edge voxel_m (> 0), put() adds points
  /// (any number of calls), close() replaces `out` with the result sample() gives for all the
  /// points put, in the order they were put (same voxels, same sums in the same order, same output).
  void open(double voxel_m);
  void put(std::span<const Point> points);
  void close(Cloud& out);

  /// Runs the portable form of put() and close() even where the AVX2 form would run (tests compare
  /// the two; both give the same output).
  void set_portable(bool on) { portable_ = on; }

  /// A voxel's sums, one cache line: the position sums and the count in doubles (the count is exact
  /// below 2^53), the colour sums in integers (alpha summed too, unused); two 32-byte vectors.
  struct alignas(64) Sums {
    double sx, sy, sz, n;
    std::uint64_t sr, sg, sb, sa;
  };

 private:
  friend struct SamplerKernels;  // the vector forms of put() and emit() (sampling.cpp)
  void emit(const Sums* sums, std::size_t n, Cloud& out);
  void reset_blocks();

  std::vector<Sums> sums_;
  float invf_ = 0;        ///< 1 / voxel_m of open(), in float as pcl::VoxelGrid computes the index
  std::size_t used_ = 0;  ///< open()'s voxels: sums_[0, used_); sums_ keeps its size between frames
  // The index: blocks of 4×4×4 voxels, each holding its voxels' indices in sums_, found through
  // their own small hash. Points come in spatial order (a depth image's rows), so one block serves
  // many consecutive points and stays in cache where a voxel hash would miss on nearly every point.
  struct Block {
    std::int32_t bx, by, bz;
    std::uint32_t slot;  ///< its entry in block_slots_
    std::uint32_t idx[64];
  };
  std::uint32_t find_block(std::int32_t bx, std::int32_t by, std::int32_t bz);
  std::vector<Block> blocks_;
  struct alignas(16) BlockSlot {
    std::int32_t bx, by, bz;
    std::uint32_t block;  ///< its index in blocks_, UINT32_MAX: empty
  };
  std::vector<BlockSlot> block_slots_;  ///< hash of blocks_ with their keys (one cache line per probe), load <= 1/2
  std::vector<BlockSlot> block_cache_;  ///< recently used blocks, direct-mapped (512, 8 KB), checked before the hash
  std::uint32_t last_block_ = UINT32_MAX;
  bool portable_ = false;
  std::int32_t last_b_[3] = {0, 0, 0};
};

/// Convenience: one-off sampling with a temporary sampler.
Cloud voxel_centroids(std::span<const Point> cloud, double voxel_m);

}  // namespace fovea
