#pragma once
// `fovea`: Fovea's own point-cloud codec (payload format version 1).
//
// Geometry. Positions are quantized to a grid of step s anchored at the map origin,
// q = round(p / s), so every decoded point lies within s/2 of its source on each axis. The step:
//   unsampled region (EncodeContext::voxel_size_m == 0):  s = step_m                (default 1 mm)
//   sampled region with voxel size v:                     s = max(step_m, v / voxel_divisor)
// (default voxel_divisor 8: a voxel's centroid then moves by at most v/16 an axis, far less than
// the sampling itself moved the points). The occupied cells are ordered along the Morton curve (a
// stable LSD radix sort of the codes) and coded as an octree: one occupancy byte per internal node,
// breadth first, each depth its own block whose context is the previous node's occupancy (its child
// index if it has one child, else "several"). Points in the same cell are all kept (a per-cell
// count), unless merge=true keeps one per cell with their mean colour (PCL's voxel-grid mode), at
// the cell's centre or, with merge_refine_bits=k, at the centroid of the cell's points rounded to
// a grid of step/2^k (coded as a cloud on that finer grid; the decoder does not tell them apart).
//
// Colour. Each channel is cut to color_bits (8 = lossless) and reconstructed at its bin centre;
// sampled regions use sampled_color_bits instead when it is set (colour acuity falls off outside the
// fovea as spatial acuity does; the payload records the bits it was coded with).
// Channels are decorrelated as G, R−G, B−G (mod 2^bits), predicted from the previous point along
// the curve and the residuals zigzag-mapped. Contexts: G by the previous G residual; R−G by the
// point's G residual and the previous R−G residual; B−G by the point's G and R−G residuals.
//
// Chunks. The sorted points are cut every chunk_points points (moved forward to the next cell
// boundary), a function of the data only, so the output does not depend on the thread count. Each
// chunk is an independent octree below the prefix its cells share, with its own colour predictor;
// chunks are coded and decoded in parallel, and the sort runs on the same tasks, all on the
// caller's executor (EncodeContext::parallel, DecodeLimits::parallel; by default the shared pool).
//
// Payload layout (little-endian):
//   u8 flags (bit 0: merged), u8 color_bits (1..8), u8 octree depth D (0..21), u8 0
//   f64 step s (metres), i32 qmin[3] (grid cell of the bounding box's minimum corner)
//   varint chunk count, then per chunk: varint cells, varint points, varint bytes
//   per chunk: u8 prefix depth P (<= D), varint prefix code (< 8^P),
//              blocks: occupancy of depths P..D-1, cell counts - 1 (unless merged; 255 = escape to
//              a varint list that follows), G, R−G, B−G
// Blocks are described in entropy.hpp. Every size is checked before use; node counts never exceed
// the chunk's declared cell count, which never exceeds the envelope's point count.
//
// This header owns the format: its constants, the context maps and the colour residual mapping,
// shared by fovea_encoder.cpp and fovea_decoder.cpp (settings: fovea_settings.hpp). Units: metres
// for steps, grid cells for q. Thread-safety: constants and immutable tables (built on first use).
#include <algorithm>
#include <bit>
#include <cstdint>

namespace fovea::codec::detail::fovea_format {

inline constexpr std::uint8_t kVersion = 1;
inline constexpr int kMaxDepth = 21;
inline constexpr std::uint8_t kFlagMerged = 1;
inline constexpr double kMinStep = 1e-6, kMaxStep = 1e3;
inline constexpr double kMaxGrid = 2147483000.0;  // |q| bound, inside int32

struct Maps {
  std::uint8_t occ[256];       ///< previous occupancy -> 0 (several/none) or 1 + its only child
  std::uint8_t count[256];     ///< previous count-1 -> 0, 1, 2
  std::uint8_t mag[256];       ///< zigzagged residual -> 4 magnitude classes
  std::uint8_t mag4[256];      ///< 4 * mag
  std::uint8_t popcount[256];
  Maps() {
    for (int b = 0; b < 256; ++b) {
      popcount[b] = static_cast<std::uint8_t>(std::popcount(static_cast<unsigned>(b)));
      occ[b] = popcount[b] == 1 ? static_cast<std::uint8_t>(1 + std::countr_zero(static_cast<unsigned>(b))) : 0;
      count[b] = static_cast<std::uint8_t>(std::min(b, 2));
      mag[b] = b < 2 ? 0 : b < 6 ? 1 : b < 16 ? 2 : 3;
      mag4[b] = static_cast<std::uint8_t>(4 * mag[b]);
    }
  }
};
inline const Maps& maps() {
  static const Maps m;
  return m;
}
inline constexpr int kOccContexts = 9, kCountContexts = 3, kGContexts = 4, kRContexts = 16, kBContexts = 16;

inline std::uint8_t zigzag(std::uint32_t r, std::uint32_t m) {  // r in [0, m), m = 2^bits
  return static_cast<std::uint8_t>(r < m / 2 ? 2 * r : 2 * (m - r) - 1);
}
inline std::uint32_t unzigzag(std::uint32_t z, std::uint32_t m) { return (z & 1) ? (m - (z + 1) / 2) & (m - 1) : z / 2; }

}  // namespace fovea::codec::detail::fovea_format
