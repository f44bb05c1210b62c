// The `fovea` codec's decoder (format: fovea_format.hpp): header and chunk table, then each chunk's
// octree, cell counts and colours, chunks decoded in parallel.
//
// Owns: decode_fovea. Hardened: every size and count is checked against the remaining input and the
// envelope's point count before anything is allocated or written (tests/fuzz/ runs it under ASan and
// UBSan); a bad buffer is an error message, never a throw or a read past the input.
// Units: grid cells of the payload's step inside, metres out. The chunks are tasks of the caller's
// executor (DecodeLimits::parallel; the shared pool when it is not set), at most
// DecodeLimits::threads at a time. Thread-safety: reentrant; scratch memory is kept per calling
// thread between calls and per chunk within a call.
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "codec_internal.hpp"
#include "entropy.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea_format.hpp"
#include "fovea_settings.hpp"
#include "morton.hpp"
#include "octree_kernels.hpp"
#include "scratch_buffer.hpp"

namespace fovea::codec::detail {

namespace {

using namespace fovea_format;

struct Header {
  bool merged = false;
  int color_bits = 8;
  int depth = 0;
  double step = 0;
  std::int32_t qmin[3] = {0, 0, 0};
};

struct ChunkRef {
  std::uint64_t cells = 0, points = 0;
  std::size_t size = 0;
  std::span<const std::uint8_t> bytes;
  std::size_t offset = 0;  ///< first output point
};

struct DecodeScratch {
  ScratchBuffer<std::uint64_t> nodes, next;
  ScratchBuffer<std::uint8_t> occ, cnt, zg, zr, zb, base;
  ScratchBuffer<std::uint32_t> counts;
};

std::string decode_chunk(const Header& h, const ChunkRef& ch, Point* out, DecodeScratch& sc) {
  const Maps& mp = maps();
  ByteReader r(ch.bytes);
  const int D = h.depth;
  std::uint8_t P;
  std::uint64_t prefix;
  if (!r.u8(P) || !r.varint(prefix)) return "truncated chunk header";
  if (P > D) return "prefix depth " + std::to_string(P) + " exceeds the octree depth " + std::to_string(D);
  if (prefix >> (3 * P) != 0) return "prefix code out of range";
  const ChildTable& ct = child_table();
  std::uint64_t* nodes = sc.nodes.resize(1);
  nodes[0] = std::uint64_t{morton_compact(prefix)} | std::uint64_t{morton_compact(prefix >> 1)} << 21 |
             std::uint64_t{morton_compact(prefix >> 2)} << 42;
  std::size_t n_nodes = 1;
  for (int d = P; d < D; ++d) {
    std::uint8_t* occ = sc.occ.resize(n_nodes);
    if (std::string e = get_block(r, sc.occ.span(), {}, mp.occ, kOccContexts); !e.empty())
      return "octree depth " + std::to_string(d) + ": " + e;
    bool empty = false;
    const std::uint64_t total = count_children(occ, n_nodes, empty);
    if (empty) return "octree depth " + std::to_string(d) + ": empty node";
    if (total > ch.cells)
      return "octree depth " + std::to_string(d) + " has " + std::to_string(total) + " nodes, more than the " +
             std::to_string(ch.cells) + " cells declared";
    // All eight slots are written (8 slots of slack) and the pointer moves by the children
    // present: no branch on the child count, which mispredicts (a node has 1 to 8).
    std::uint64_t* next = sc.next.resize(static_cast<std::size_t>(total) + 8);
    expand(nodes, occ, n_nodes, next, ct);
    sc.nodes.truncate(0);
    std::swap(sc.nodes, sc.next);
    nodes = sc.nodes.data();
    n_nodes = static_cast<std::size_t>(total);
  }
  const std::size_t cells = n_nodes;
  if (cells != ch.cells) return "octree has " + std::to_string(cells) + " cells, the chunk declares " + std::to_string(ch.cells);

  if (!h.merged) {
    sc.cnt.resize(cells);
    if (std::string e = get_block(r, sc.cnt.span(), {}, mp.count, kCountContexts); !e.empty()) return "cell counts: " + e;
    std::uint64_t n_over;
    if (!r.varint(n_over)) return "truncated count overflow list";
    std::size_t expected_over = 0;
    for (std::uint8_t c : sc.cnt) expected_over += c == 255;
    if (n_over != expected_over) return "count overflow list has the wrong length";
    std::uint32_t* const counts = sc.counts.resize(cells);
    const std::uint8_t* const cnt = sc.cnt.data();
    std::uint64_t sum = 0;
    for (std::size_t i = 0; i < cells; ++i) {
      std::uint64_t c = cnt[i];
      if (c == 255) {
        std::uint64_t extra;
        if (!r.varint(extra)) return "truncated count overflow list";
        if (extra > ch.points) return "cell count out of range";
        c += extra;
      }
      sum += c + 1;
      if (sum > ch.points) return "cell counts exceed the chunk's point count";
      counts[i] = static_cast<std::uint32_t>(c + 1);
    }
    if (sum != ch.points) return "cell counts do not add up to the chunk's point count";
  }

  // The blocks' bytes through local pointers: every byte stored (into base, into a Point) may
  // alias the scratch buffers' own pointers, which the loops would otherwise reload at each store.
  const std::size_t n = static_cast<std::size_t>(ch.points);
  std::uint8_t* const zg = sc.zg.resize(n);
  std::uint8_t* const zr = sc.zr.resize(n);
  std::uint8_t* const zb = sc.zb.resize(n);
  std::uint8_t* const base = sc.base.resize(n);
  if (std::string e = get_block(r, sc.zg.span(), {}, mp.mag, kGContexts); !e.empty()) return "colour G: " + e;
  for (std::size_t i = 0; i < n; ++i) base[i] = mp.mag4[zg[i]];
  if (std::string e = get_block(r, sc.zr.span(), sc.base.span(), mp.mag, kRContexts); !e.empty()) return "colour R-G: " + e;
  for (std::size_t i = 0; i < n; ++i) base[i] = static_cast<std::uint8_t>(base[i] + mp.mag[zr[i]]);
  if (std::string e = get_block(r, sc.zb.span(), sc.base.span(), nullptr, kBContexts); !e.empty()) return "colour B-G: " + e;
  if (r.remaining() != 0) return std::to_string(r.remaining()) + " unused bytes at the end of the chunk";
  const std::uint32_t m = 1u << h.color_bits, mask = m - 1;
  std::uint8_t any = 0;
  for (std::size_t i = 0; i < n; ++i) any |= zg[i] | zr[i] | zb[i];
  if (any >= m) return "colour residual out of range for " + std::to_string(h.color_bits) + " bits";

  // Points: cell centres, colours integrated along the curve and put at their bin centres.
  std::int32_t unz[256];
  for (std::uint32_t z = 0; z < m; ++z) unz[z] = static_cast<std::int32_t>(unzigzag(z, m));
  const int shift = 8 - h.color_bits;
  const std::uint32_t half = shift ? 1u << (shift - 1) : 0;
  std::uint32_t pg = 0, pr = 0, pb = 0;
  const double s = h.step, ox = h.qmin[0], oy = h.qmin[1], oz = h.qmin[2];
  auto put = [&](std::size_t i, float x, float y, float z) {
    pg = (pg + unz[zg[i]]) & mask;
    pr = (pr + unz[zr[i]]) & mask;
    pb = (pb + unz[zb[i]]) & mask;
    Point& p = out[i];
    p.x = x, p.y = y, p.z = z;
    p.g = static_cast<std::uint8_t>((pg << shift) | half);
    p.r = static_cast<std::uint8_t>((((pr + pg) & mask) << shift) | half);
    p.b = static_cast<std::uint8_t>((((pb + pg) & mask) << shift) | half);
    p.a = 255;
  };
  const std::uint64_t* const cell = nodes;
  if (h.merged || n == cells) {  // one point a cell (the counts, all 1, add up to the points)
    for (std::size_t c = 0; c < cells; ++c) {
      const std::uint64_t q = cell[c];
      put(c, static_cast<float>((ox + double(q & kFieldMask)) * s),
          static_cast<float>((oy + double((q >> 21) & kFieldMask)) * s), static_cast<float>((oz + double(q >> 42)) * s));
    }
    return "";
  }
  const std::uint32_t* const counts = sc.counts.data();
  std::size_t i = 0;
  for (std::size_t c = 0; c < cells; ++c) {
    const std::uint64_t q = cell[c];
    const float x = static_cast<float>((ox + double(q & kFieldMask)) * s);
    const float y = static_cast<float>((oy + double((q >> 21) & kFieldMask)) * s);
    const float z = static_cast<float>((oz + double(q >> 42)) * s);
    for (std::uint32_t j = 0, k = counts[c]; j < k; ++j, ++i) put(i, x, y, z);
  }
  return "";
}

}  // namespace

std::string decode_fovea(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         const DecodeLimits& limits, Cloud& out) {
  if (version != kVersion) return "unsupported version " + std::to_string(version);
  ByteReader r(payload);
  Header h;
  std::uint8_t flags, bits, depth, reserved;
  if (!r.u8(flags) || !r.u8(bits) || !r.u8(depth) || !r.u8(reserved) || !r.f64(h.step) || !r.i32(h.qmin[0]) ||
      !r.i32(h.qmin[1]) || !r.i32(h.qmin[2]))
    return "truncated header";
  if (flags & ~kFlagMerged) return "unknown flags " + std::to_string(flags);
  if (reserved != 0) return "reserved header byte is not 0";
  if (bits < 1 || bits > 8) return "colour bits " + std::to_string(bits) + " out of 1..8";
  if (depth > kMaxDepth) return "octree depth " + std::to_string(depth) + " exceeds " + std::to_string(kMaxDepth);
  if (!(h.step >= kMinStep && h.step <= kMaxStep)) return "geometry step out of range";
  for (std::int32_t q : h.qmin)
    if (std::abs(double(q)) > kMaxGrid) return "grid origin out of range";
  h.merged = flags & kFlagMerged;
  h.color_bits = bits;
  h.depth = depth;

  std::uint64_t n_chunks;
  if (!r.varint(n_chunks)) return "truncated chunk count";
  if (n_chunks == 0 || n_chunks > count)
    return "chunk count " + std::to_string(n_chunks) + " is not in 1.." + std::to_string(count);
  if (n_chunks > r.remaining() / 3) return "chunk table is truncated";
  std::vector<ChunkRef> chunks(static_cast<std::size_t>(n_chunks));
  std::uint64_t points = 0, bytes = 0;
  const std::uint64_t max_cells = std::uint64_t{1} << (3 * depth);  // depth <= 21
  for (auto& c : chunks) {
    std::uint64_t size;
    if (!r.varint(c.cells) || !r.varint(c.points) || !r.varint(size)) return "truncated chunk table";
    if (c.cells == 0 || c.cells > c.points || c.cells > max_cells) return "chunk with an invalid cell count";
    if (h.merged && c.cells != c.points) return "merged chunk with more points than cells";
    c.offset = static_cast<std::size_t>(points);
    points += c.points;
    bytes += size;
    if (points > count) return "chunks hold more points than the " + std::to_string(count) + " encoded";
    if (bytes > r.remaining()) return "chunk sizes exceed the payload";
    c.size = static_cast<std::size_t>(size);
  }
  if (!h.merged && points != count)
    return "chunks hold " + std::to_string(points) + " points, expected " + std::to_string(count);
  if (bytes != r.remaining()) return "chunk sizes do not match the payload";
  for (auto& c : chunks) r.bytes(c.size, c.bytes);

  out.resize(static_cast<std::size_t>(points));
  thread_local std::vector<DecodeScratch> caller_scratch;  // referenced, not named, by the workers
  std::vector<DecodeScratch>& scratch = caller_scratch;
  if (scratch.size() < chunks.size()) scratch.resize(chunks.size());
  std::vector<std::string> errors(chunks.size());
  const unsigned threads = static_cast<unsigned>(std::min<std::size_t>(resolve_threads(limits.threads), chunks.size()));
  std::atomic<std::size_t> next{0};
  or_shared_pool(limits.parallel)(threads, [&](std::size_t) {
    for (std::size_t k; (k = next.fetch_add(1)) < chunks.size();)
      errors[k] = decode_chunk(h, chunks[k], out.data() + chunks[k].offset, scratch[k]);
  });
  for (std::size_t k = 0; k < chunks.size(); ++k)
    if (!errors[k].empty()) {
      out.clear();
      return "chunk " + std::to_string(k) + ": " + errors[k];
    }
  return "";
}

}  // namespace fovea::codec::detail
