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
// chunks are coded and decoded in parallel, and the sort runs on the same threads.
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
// The encoder keeps its scratch memory per calling thread between calls (a frame loop reuses it).
#include <algorithm>
#include <array>
#include <atomic>
#include <barrier>
#include <bit>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "byte_io.hpp"
#include "codec_internal.hpp"
#include "entropy.hpp"
#include "fovea/common/error.hpp"
#include "morton.hpp"

namespace fovea::codec::detail {

namespace {

constexpr std::uint8_t kVersion = 1;
constexpr int kMaxDepth = 21;
constexpr std::uint8_t kFlagMerged = 1;
constexpr double kMinStep = 1e-6, kMaxStep = 1e3;
constexpr double kMaxGrid = 2147483000.0;  // |q| bound, inside int32

struct Settings {
  double step_m = 0.001;
  double voxel_divisor = 8;
  int color_bits = 8;
  int sampled_color_bits = 0;  ///< colour bits of sampled regions (voxel_size_m > 0); 0: color_bits
  bool merge = false;
  int merge_refine_bits = 0;  ///< merged points at their centroid on a grid of step / 2^bits
  EntropyOptions entropy;
  unsigned threads = 0;  ///< 0: one per hardware thread
  std::uint32_t chunk_points = 1u << 17;
};

unsigned resolve_threads(unsigned requested) {
  return requested ? requested : std::max(1u, std::thread::hardware_concurrency());
}

// ---- context maps -------------------------------------------------------------------------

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
const Maps& maps() {
  static const Maps m;
  return m;
}
constexpr int kOccContexts = 9, kCountContexts = 3, kGContexts = 4, kRContexts = 16, kBContexts = 16;

inline std::uint8_t zigzag(std::uint32_t r, std::uint32_t m) {  // r in [0, m), m = 2^bits
  return static_cast<std::uint8_t>(r < m / 2 ? 2 * r : 2 * (m - r) - 1);
}
inline std::uint32_t unzigzag(std::uint32_t z, std::uint32_t m) { return (z & 1) ? (m - (z + 1) / 2) & (m - 1) : z / 2; }

// ---- encoder ------------------------------------------------------------------------------

struct Item {  // a point's Morton code and index, when they do not fit one 64-bit key
  std::uint64_t code;
  std::uint32_t index;
};

struct ChunkScratch {
  ScratchBuffer<std::uint64_t> codes, cells, level_a, level_b;
  ScratchBuffer<std::uint32_t> counts;
  ScratchBuffer<std::uint8_t> r8, g8, b8;  ///< the chunk's points' colours in curve order
  std::vector<ScratchBuffer<std::uint8_t>> occ;
  ScratchBuffer<std::uint8_t> cnt, g, r, b, zg, zr, zb, base;
  std::vector<std::uint8_t> out;
  std::vector<std::uint32_t> overflow;
  EntropyScratch entropy;
};

struct EncodeWork {
  std::vector<std::uint64_t> keys, keys_tmp;
  std::vector<Item> items, items_tmp;
  std::vector<std::uint32_t> hist;  // [thread][pass][bucket]
  std::vector<std::size_t> chunk_begin;
  std::vector<ChunkScratch> chunks;
};

constexpr int kDigitBits = 11, kBuckets = 1 << kDigitBits, kMaxPasses = 6;

/// Codes one chunk: its points' sorted Morton codes, with their colours in sc.r8/g8/b8.
void encode_chunk(const Settings& s, int D, std::span<const std::uint64_t> codes, ChunkScratch& sc) {
  const Maps& mp = maps();
  const std::size_t n = codes.size();
  // Cells and counts. A refined merge groups the fine-grid codes by their coarse cell (the code
  // without its last 3·bits bits) and puts the cell's point at their centroid on the fine grid,
  // which stays inside the coarse cell, so the cells stay in curve order.
  std::uint64_t* cell = sc.cells.resize(n);
  std::uint32_t* count = sc.counts.resize(n);
  std::size_t cells = 0;
  std::uint32_t most = 1;
  const int group = s.merge ? 3 * s.merge_refine_bits : 0;
  for (std::size_t i = 0; i < n;) {
    std::size_t j = i + 1;
    while (j < n && codes[j] >> group == codes[i] >> group) ++j;
    if (group == 0) {
      cell[cells] = codes[i];
    } else {
      std::uint64_t sx = 0, sy = 0, sz = 0;
      for (std::size_t k = i; k < j; ++k)
        sx += morton_compact(codes[k]), sy += morton_compact(codes[k] >> 1), sz += morton_compact(codes[k] >> 2);
      const std::uint64_t m = j - i;
      cell[cells] = morton_encode(static_cast<std::uint32_t>((sx + m / 2) / m), static_cast<std::uint32_t>((sy + m / 2) / m),
                                  static_cast<std::uint32_t>((sz + m / 2) / m));
    }
    count[cells++] = static_cast<std::uint32_t>(j - i);
    most = std::max(most, static_cast<std::uint32_t>(j - i));
    i = j;
  }
  sc.cells.truncate(cells);
  sc.counts.truncate(cells);
  // Colours in curve order (cut to color_bits; merged cells take the rounded mean).
  const int shift = 8 - s.color_bits;
  const std::size_t n_out = s.merge ? cells : n;
  std::uint8_t* R = sc.r.resize(n_out);
  std::uint8_t* G = sc.g.resize(n_out);
  std::uint8_t* B = sc.b.resize(n_out);
  if (s.merge) {
    std::size_t i = 0;
    for (std::size_t c = 0; c < cells; ++c) {
      const std::uint32_t k = count[c];
      std::uint32_t sr = 0, sg = 0, sb = 0;
      for (std::uint32_t j = 0; j < k; ++j, ++i) sr += sc.r8[i], sg += sc.g8[i], sb += sc.b8[i];
      R[c] = static_cast<std::uint8_t>(((sr + k / 2) / k) >> shift);
      G[c] = static_cast<std::uint8_t>(((sg + k / 2) / k) >> shift);
      B[c] = static_cast<std::uint8_t>(((sb + k / 2) / k) >> shift);
    }
  } else {
    for (std::size_t i = 0; i < n; ++i) {
      R[i] = static_cast<std::uint8_t>(sc.r8[i] >> shift);
      G[i] = static_cast<std::uint8_t>(sc.g8[i] >> shift);
      B[i] = static_cast<std::uint8_t>(sc.b8[i] >> shift);
    }
  }

  sc.out.clear();
  ByteWriter w(sc.out);
  // Shared prefix: the depth down to which every cell of the chunk has the same ancestor.
  const std::uint64_t diff = cell[0] ^ cell[cells - 1];
  const int P = D - (diff ? (64 - std::countl_zero(diff) + 2) / 3 : 0);
  w.u8(static_cast<std::uint8_t>(P));
  w.varint(cell[0] >> (3 * (D - P)));

  // Octree, bottom up: the occupancy bytes of depth d are those of the parents of the nodes of
  // depth d+1, found in one branch-free pass (a slot is written before it is known to be a new
  // parent and kept only if it is).
  const std::size_t levels = static_cast<std::size_t>(D - P);
  if (sc.occ.size() < levels) sc.occ.resize(levels);
  const std::uint64_t* src = cell;
  std::size_t count_src = cells;
  bool in_a = false;
  for (int d = D - 1; d >= P; --d) {
    std::uint64_t* parent = (in_a ? sc.level_b : sc.level_a).resize(count_src);
    std::uint8_t* o = sc.occ[static_cast<std::size_t>(d - P)].resize(count_src);
    std::size_t k = 0;
    std::uint64_t last = src[0] >> 3;
    std::uint32_t bits = 0;
    for (std::size_t i = 0; i < count_src; ++i) {
      const std::uint64_t c = src[i], p = c >> 3;
      const std::size_t fresh = p != last;
      o[k] = static_cast<std::uint8_t>(bits);
      parent[k] = last;
      k += fresh;
      bits = (fresh ? 0u : bits) | 1u << (c & 7);
      last = p;
    }
    o[k] = static_cast<std::uint8_t>(bits);
    parent[k] = last;
    ++k;
    sc.occ[static_cast<std::size_t>(d - P)].truncate(k);
    src = parent;
    count_src = k;
    in_a = !in_a;
  }
  for (std::size_t l = 0; l < levels; ++l) put_block(w, sc.occ[l].span(), s.entropy, {}, mp.occ, kOccContexts, sc.entropy);

  if (!s.merge && most == 1) {  // no two points share a cell: a constant block of zeros
    w.u8(1);
    w.u8(0);
    w.varint(0);
  } else if (!s.merge) {
    std::uint8_t* cnt = sc.cnt.resize(cells);
    sc.overflow.clear();
    for (std::size_t c = 0; c < cells; ++c) {
      const std::uint32_t v = count[c] - 1;
      cnt[c] = static_cast<std::uint8_t>(std::min<std::uint32_t>(v, 255));
      if (v >= 255) sc.overflow.push_back(v - 255);
    }
    put_block(w, sc.cnt.span(), s.entropy, {}, mp.count, kCountContexts, sc.entropy);
    w.varint(sc.overflow.size());
    for (std::uint32_t v : sc.overflow) w.varint(v);
  }

  const std::uint32_t m = 1u << s.color_bits, mask = m - 1;
  std::uint8_t zz[256];
  for (std::uint32_t v = 0; v < m; ++v) zz[v] = zigzag(v, m);
  std::uint8_t* zg = sc.zg.resize(n_out);
  std::uint8_t* zr = sc.zr.resize(n_out);
  std::uint8_t* zb = sc.zb.resize(n_out);
  std::uint8_t* base = sc.base.resize(n_out);
  std::uint32_t pg = 0, pr = 0, pb = 0;
  for (std::size_t i = 0; i < n_out; ++i) {
    const std::uint32_t g = G[i], r = (R[i] - g) & mask, b = (B[i] - g) & mask;
    zg[i] = zz[(g - pg) & mask];
    zr[i] = zz[(r - pr) & mask];
    zb[i] = zz[(b - pb) & mask];
    base[i] = mp.mag4[zg[i]];
    pg = g, pr = r, pb = b;
  }
  put_block(w, sc.zg.span(), s.entropy, {}, mp.mag, kGContexts, sc.entropy);
  put_block(w, sc.zr.span(), s.entropy, sc.base.span(), mp.mag, kRContexts, sc.entropy);
  for (std::size_t i = 0; i < n_out; ++i) base[i] = static_cast<std::uint8_t>(base[i] + mp.mag[zr[i]]);
  put_block(w, sc.zb.span(), s.entropy, sc.base.span(), nullptr, kBContexts, sc.entropy);
}

/// Stable parallel LSD radix sort of items by key bits [lo, hi), on `threads` team members, each
/// scattering its share [n·t/threads, n·(t+1)/threads) of the current order. The caller has filled
/// hist[t][p][digit] for its share of the input order (every pass when alone, the first otherwise:
/// later passes count again, as the shares hold other items by then).
template <class T, class Key, class Sync>
void team_radix_sort(unsigned t, unsigned threads, std::vector<T>& items, std::vector<T>& tmp,
                     std::vector<std::uint32_t>& hist, int lo, int hi, Key key, Sync sync) {
  const std::size_t n = items.size();
  const int passes = (hi - lo + kDigitBits - 1) / kDigitBits;
  auto H = [&](unsigned th, int p) { return hist.data() + (std::size_t(th) * kMaxPasses + p) * kBuckets; };
  const std::size_t i0 = n * t / threads, i1 = n * (t + 1) / threads;
  bool swapped = false;
  for (int p = 0; p < passes; ++p) {
    const int shift = lo + p * kDigitBits;
    const std::uint64_t mask = (std::uint64_t{1} << std::min(kDigitBits, hi - shift)) - 1;
    const std::vector<T>& src = swapped ? tmp : items;
    if (threads > 1 && p > 0) {
      std::uint32_t* h = H(t, p);
      std::fill(h, h + kBuckets, 0u);
      for (std::size_t i = i0; i < i1; ++i) ++h[(key(src[i]) >> shift) & mask];
      sync();
    }
    // Offsets of this member's share: all smaller digits, then the same digit of earlier members.
    bool trivial = false;
    std::uint32_t offs[kBuckets];
    {
      std::uint32_t sum = 0;
      for (int d = 0; d < kBuckets; ++d) {
        std::uint32_t total = 0, before = 0;
        for (unsigned th = 0; th < threads; ++th) {
          if (th == t) before = total;
          total += H(th, p)[d];
        }
        if (total == n) trivial = true;
        offs[d] = sum + before;
        sum += total;
      }
    }
    if (trivial) continue;  // every key has the same digit: the order stays
    std::vector<T>& dst = swapped ? items : tmp;
    for (std::size_t i = i0; i < i1; ++i) {
      const T& it = src[i];
      dst[offs[(key(it) >> shift) & mask]++] = it;
    }
    sync();
    swapped = !swapped;
  }
  sync();
  if (swapped && t == 0) items.swap(tmp);
  sync();
}

enum class KeyMode { colour, index, pair };

/// What the key builder needs: the cloud, 1 / step and the grid cell of the bounding box corner.
struct KeyJob {
  const Point* cloud;
  double inv;
  double off[3];
};

/// Sort keys of points [i0, i1): q = round(p / step) (via 1.5·2^52: one add and one subtract, no
/// libm call) minus the box corner, interleaved by `morton`, packed as `mode` says.
template <class Morton>
[[gnu::always_inline]] inline void fill_keys_impl(const KeyJob& j, KeyMode mode, int ib, std::size_t i0,
                                                  std::size_t i1, std::uint64_t* keys, Item* items, Morton morton) {
  constexpr double kRound = 6755399441055744.0;
  for (std::size_t i = i0; i < i1; ++i) {
    const Point& p = j.cloud[i];
    const auto x = static_cast<std::uint32_t>(static_cast<std::int64_t>(((p.x * j.inv) + kRound) - kRound - j.off[0]));
    const auto y = static_cast<std::uint32_t>(static_cast<std::int64_t>(((p.y * j.inv) + kRound) - kRound - j.off[1]));
    const auto z = static_cast<std::uint32_t>(static_cast<std::int64_t>(((p.z * j.inv) + kRound) - kRound - j.off[2]));
    const std::uint64_t code = morton(x, y, z);
    if (mode == KeyMode::colour)
      keys[i] = code << 24 | std::uint64_t{p.r} | std::uint64_t{p.g} << 8 | std::uint64_t{p.b} << 16;
    else if (mode == KeyMode::index)
      keys[i] = code << ib | i;
    else
      items[i] = {code, static_cast<std::uint32_t>(i)};
  }
}

#if defined(__x86_64__)
[[gnu::target("bmi2")]] void fill_keys_bmi2(const KeyJob& j, KeyMode mode, int ib, std::size_t i0, std::size_t i1,
                                            std::uint64_t* keys, Item* items) {
  fill_keys_impl(j, mode, ib, i0, i1, keys, items, PdepMorton{});
}
#endif

void fill_keys(const KeyJob& j, KeyMode mode, int ib, std::size_t i0, std::size_t i1, std::uint64_t* keys, Item* items) {
#if defined(__x86_64__)
  static const bool pdep = pdep_is_fast();
  if (pdep) return fill_keys_bmi2(j, mode, ib, i0, i1, keys, items);
#endif
  static const MortonTable table;
  fill_keys_impl(j, mode, ib, i0, i1, keys, items,
                 [](std::uint32_t x, std::uint32_t y, std::uint32_t z) { return table.encode(x, y, z); });
}

class FoveaCodec final : public Codec {
 public:
  explicit FoveaCodec(Settings s) : s_(s) {}
  CodecId id() const override { return CodecId::fovea; }
  std::uint8_t payload_version() const override { return kVersion; }
  bool preserves_count() const override { return !s_.merge; }
  std::string settings() const override {
    std::ostringstream o;
    o << "step_m=" << s_.step_m << ",voxel_divisor=" << s_.voxel_divisor << ",color_bits=" << s_.color_bits;
    if (s_.sampled_color_bits) o << ",sampled_color_bits=" << s_.sampled_color_bits;
    o << ",merge=" << (s_.merge ? "true" : "false");
    if (s_.merge && s_.merge_refine_bits) o << ",merge_refine_bits=" << s_.merge_refine_bits;
    o << ",entropy="
      << (s_.entropy.mode == EntropyMode::rans ? "rans" : s_.entropy.mode == EntropyMode::zstd ? "zstd" : "stored");
    if (s_.entropy.mode == EntropyMode::zstd) o << ",zstd_level=" << s_.entropy.zstd_level;
    o << ",threads=" << s_.threads << ",chunk_points=" << s_.chunk_points;
    return o.str();
  }
  std::vector<std::uint8_t> encode_payload(std::span<const Point> cloud, const EncodeContext& ctx) const override {
    std::vector<std::uint8_t> out;
    append_payload(cloud, ctx, out);
    return out;
  }
  void append_payload(std::span<const Point> cloud, const EncodeContext& ctx, std::vector<std::uint8_t>& out) const override;

 private:
  Settings s_;
};

void FoveaCodec::append_payload(std::span<const Point> cloud, const EncodeContext& ctx, std::vector<std::uint8_t>& out) const {
  const std::size_t n = cloud.size();
  const double cell_step = ctx.voxel_size_m > 0 ? std::max(s_.step_m, ctx.voxel_size_m / s_.voxel_divisor) : s_.step_m;
  Settings s = s_;  // this region's colour bits
  if (ctx.voxel_size_m > 0 && s_.sampled_color_bits) s.color_bits = s_.sampled_color_bits;
  // A refined merge quantizes on a grid 2^bits finer and merges blocks of (2^bits)^3 fine cells.
  const int refine = s_.merge ? s_.merge_refine_bits : 0;
  const double step = cell_step / (1 << refine);
  if (!(step >= kMinStep && step <= kMaxStep))
    throw std::invalid_argument("fovea codec: geometry step " + std::to_string(step) + " m is out of range");
  const double inv = 1.0 / step;

  // Bounding box; rounding is monotonic, so the grid cells of its corners bound every point's.
  // x * 0 is 0 for a finite x and NaN otherwise: one sum flags any non-finite coordinate, and the
  // loop stays free of branches.
  float lo_f[3] = {cloud[0].x, cloud[0].y, cloud[0].z}, hi_f[3] = {lo_f[0], lo_f[1], lo_f[2]};
  float nonfinite = 0;
  for (const Point& p : cloud) {
    nonfinite += p.x * 0.0f + p.y * 0.0f + p.z * 0.0f;
    lo_f[0] = std::min(lo_f[0], p.x), hi_f[0] = std::max(hi_f[0], p.x);
    lo_f[1] = std::min(lo_f[1], p.y), hi_f[1] = std::max(hi_f[1], p.y);
    lo_f[2] = std::min(lo_f[2], p.z), hi_f[2] = std::max(hi_f[2], p.z);
  }
  if (nonfinite != 0 || !std::isfinite(lo_f[0] + lo_f[1] + lo_f[2]))
    throw std::invalid_argument("fovea codec: the cloud has a non-finite coordinate");
  constexpr double kRound = 6755399441055744.0;  // 1.5·2^52: (v + kRound) - kRound rounds to nearest
  auto grid = [&](float v) { return ((v * inv) + kRound) - kRound; };
  std::int32_t qmin[3];
  std::uint32_t extent = 0;
  for (int a = 0; a < 3; ++a) {
    const double g0 = grid(lo_f[a]), g1 = grid(hi_f[a]);
    if (!(std::abs(g0) < kMaxGrid && std::abs(g1) < kMaxGrid))
      throw std::invalid_argument("fovea codec: the cloud lies too far from the origin for a step of " +
                                  std::to_string(step) + " m");
    // A multiple of 2^refine, so that merged cells are aligned with the origin's grid.
    qmin[a] = static_cast<std::int32_t>(std::floor(g0 / (1 << refine)) * (1 << refine));
    extent = std::max(extent, static_cast<std::uint32_t>(static_cast<std::int64_t>(g1) - qmin[a]));
  }
  if (extent >= (1u << kMaxDepth))
    throw std::invalid_argument("fovea codec: the cloud spans " + std::to_string(extent) + " steps of " +
                                std::to_string(step) + " m, more than 2^21; use a larger step_m");
  const int D = extent ? 32 - std::countl_zero(extent) : 0;
  const KeyJob job{cloud.data(), inv, {double(qmin[0]), double(qmin[1]), double(qmin[2])}};

  // A thread_local is not captured by lambdas (each thread would see its own): take a reference.
  thread_local EncodeWork caller_work;
  EncodeWork& wk = caller_work;
  const unsigned threads = static_cast<unsigned>(
      std::clamp<std::size_t>(resolve_threads(s_.threads), 1, std::max<std::size_t>(1, n / 16384)));
  // The sort key: the Morton code over the point's colour (no gather after the sort), or over
  // its index, or beside its index when neither fits 64 bits.
  const int ib = n > 1 ? 64 - std::countl_zero(std::uint64_t{n - 1}) : 0;  // index bits
  const KeyMode mode = 3 * D + 24 <= 64 ? KeyMode::colour : 3 * D + ib <= 64 ? KeyMode::index : KeyMode::pair;
  const bool packed = mode != KeyMode::pair;
  const int lo_bit = mode == KeyMode::colour ? 24 : mode == KeyMode::index ? ib : 0, hi_bit = lo_bit + 3 * D;
  const int passes = (hi_bit - lo_bit + kDigitBits - 1) / kDigitBits;
  wk.hist.assign(std::size_t(threads) * kMaxPasses * kBuckets * 2, 0);  // two copies a member
  if (packed) {
    wk.keys.resize(n);
    wk.keys_tmp.resize(n);
  } else {
    wk.items.resize(n);
    wk.items_tmp.resize(n);
  }
  std::size_t n_chunks = 0;
  std::atomic<std::size_t> next_chunk{0};

  auto member = [&](unsigned t, auto sync) {
    // 1. Keys of this member's share, and its digit histograms.
    const std::size_t i0 = n * t / threads, i1 = n * (t + 1) / threads;
    std::uint32_t* h = wk.hist.data() + std::size_t(t) * kMaxPasses * kBuckets;
    std::uint32_t* h2 = wk.hist.data() + (std::size_t(threads) + t) * kMaxPasses * kBuckets;
    auto count = [&](auto digits_of) {
      // Neighbouring points often share digits: two histograms, alternating, halve the chains of
      // increments of one counter.
      for (int p = 0; p < passes; ++p) {
        std::uint32_t* a = h + p * kBuckets;
        std::uint32_t* b = h2 + p * kBuckets;
        const int sh = p * kDigitBits;
        std::size_t i = i0;
        for (; i + 2 <= i1; i += 2) {
          ++a[(digits_of(i) >> sh) & (kBuckets - 1)];
          ++b[(digits_of(i + 1) >> sh) & (kBuckets - 1)];
        }
        if (i < i1) ++a[(digits_of(i) >> sh) & (kBuckets - 1)];
        for (int d = 0; d < kBuckets; ++d) a[d] += b[d];
      }
    };
    fill_keys(job, mode, ib, i0, i1, wk.keys.data(), wk.items.data());
    if (packed) {
      const std::uint64_t* keys = wk.keys.data();
      count([&](std::size_t i) { return keys[i] >> lo_bit; });
    } else {
      const Item* items = wk.items.data();
      count([&](std::size_t i) { return items[i].code; });
    }
    sync();
    // 2. Sort.
    if (packed)
      team_radix_sort(t, threads, wk.keys, wk.keys_tmp, wk.hist, lo_bit, hi_bit, [](std::uint64_t k) { return k; }, sync);
    else
      team_radix_sort(t, threads, wk.items, wk.items_tmp, wk.hist, lo_bit, hi_bit, [](const Item& it) { return it.code; },
                      sync);
    // 3. Chunk boundaries (every chunk_points points, moved to the next cell boundary).
    if (t == 0) {
      // Cells (merged blocks of cells, with refine) must not straddle two chunks.
      auto code_at = [&](std::size_t i) {
        return packed ? wk.keys[i] >> (lo_bit + 3 * refine) : wk.items[i].code >> (3 * refine);
      };
      wk.chunk_begin.clear();
      for (std::size_t b = 0; b < n;) {
        wk.chunk_begin.push_back(b);
        std::size_t e = std::min(n, b + s_.chunk_points);
        while (e < n && code_at(e) == code_at(e - 1)) ++e;
        b = e;
      }
      wk.chunk_begin.push_back(n);
      n_chunks = wk.chunk_begin.size() - 1;
      if (wk.chunks.size() < n_chunks) wk.chunks.resize(n_chunks);
    }
    sync();
    // 4. Chunks, split into codes and indices, coded.
    for (std::size_t k; (k = next_chunk.fetch_add(1)) < n_chunks;) {
      ChunkScratch& sc = wk.chunks[k];
      const std::size_t b = wk.chunk_begin[k], e = wk.chunk_begin[k + 1];
      std::uint64_t* codes = sc.codes.resize(e - b);
      std::uint8_t* r8 = sc.r8.resize(e - b);
      std::uint8_t* g8 = sc.g8.resize(e - b);
      std::uint8_t* b8 = sc.b8.resize(e - b);
      if (mode == KeyMode::colour) {
        for (std::size_t i = b; i < e; ++i) {
          const std::uint64_t k = wk.keys[i];
          codes[i - b] = k >> 24;
          r8[i - b] = static_cast<std::uint8_t>(k);
          g8[i - b] = static_cast<std::uint8_t>(k >> 8);
          b8[i - b] = static_cast<std::uint8_t>(k >> 16);
        }
      } else {
        const std::uint64_t imask = ib ? (std::uint64_t{1} << ib) - 1 : 0;
        for (std::size_t i = b; i < e; ++i) {
          const std::uint64_t k = packed ? wk.keys[i] : 0;
          codes[i - b] = packed ? k >> ib : wk.items[i].code;
          const Point& p = cloud[packed ? k & imask : wk.items[i].index];
          r8[i - b] = p.r, g8[i - b] = p.g, b8[i - b] = p.b;
        }
      }
      encode_chunk(s, D, sc.codes.span(), sc);
    }
  };
  if (threads == 1) {
    member(0, [] {});
  } else {
    std::barrier bar(static_cast<std::ptrdiff_t>(threads));
    auto sync = [&bar] { bar.arrive_and_wait(); };
    std::vector<std::thread> team;
    for (unsigned t = 1; t < threads; ++t) team.emplace_back([&, t] { member(t, sync); });
    member(0, sync);
    for (auto& th : team) th.join();
  }

  std::size_t total = out.size() + 64 + 16 * n_chunks;
  for (std::size_t k = 0; k < n_chunks; ++k) total += wk.chunks[k].out.size();
  out.reserve(total);
  ByteWriter w(out);
  w.u8(s_.merge ? kFlagMerged : 0);
  w.u8(static_cast<std::uint8_t>(s.color_bits));
  w.u8(static_cast<std::uint8_t>(D));
  w.u8(0);
  w.f64(step);
  for (int a = 0; a < 3; ++a) w.i32(qmin[a]);
  w.varint(n_chunks);
  for (std::size_t k = 0; k < n_chunks; ++k) {
    const ChunkScratch& sc = wk.chunks[k];
    w.varint(sc.cells.size());
    w.varint(s_.merge ? sc.cells.size() : wk.chunk_begin[k + 1] - wk.chunk_begin[k]);
    w.varint(sc.out.size());
  }
  for (std::size_t k = 0; k < n_chunks; ++k) w.bytes(wk.chunks[k].out);
}

// ---- decoder ------------------------------------------------------------------------------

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

/// A node's grid coordinates at its depth, packed x | y << 21 | z << 42: a child's are the
/// parent's shifted left by one (every field at once) plus its child-index bits.
constexpr std::uint64_t kFieldMask = (1u << 21) - 1;
struct ChildTable {
  std::uint64_t bits[256][8];  ///< the occupied children's offsets, in child-index order
  std::uint8_t count[256];
  ChildTable() {
    for (unsigned o = 0; o < 256; ++o) {
      count[o] = 0;
      for (unsigned c = 0; c < 8; ++c) bits[o][c] = 0;
      for (unsigned c = 0; c < 8; ++c)
        if (o >> c & 1)
          bits[o][count[o]++] = std::uint64_t{c & 1} | std::uint64_t{(c >> 1) & 1} << 21 | std::uint64_t{c >> 2} << 42;
    }
  }
};
const ChildTable& child_table() {
  static const ChildTable t;
  return t;
}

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
    std::uint64_t total = 0;
    bool empty = false;
    for (std::size_t i = 0; i < n_nodes; ++i) {
      empty |= occ[i] == 0;
      total += mp.popcount[occ[i]];
    }
    if (empty) return "octree depth " + std::to_string(d) + ": empty node";
    if (total > ch.cells)
      return "octree depth " + std::to_string(d) + " has " + std::to_string(total) + " nodes, more than the " +
             std::to_string(ch.cells) + " cells declared";
    // Two children are written unconditionally (8 slots of slack), the rest only when present.
    std::uint64_t* next = sc.next.resize(static_cast<std::size_t>(total) + 8);
    std::uint64_t* nx = next;
    for (std::size_t i = 0; i < n_nodes; ++i) {
      const std::uint64_t base = nodes[i] << 1;
      const std::uint8_t o = occ[i];
      const std::uint64_t* bits = ct.bits[o];
      nx[0] = base | bits[0];
      nx[1] = base | bits[1];
      if (ct.count[o] > 2)
        for (unsigned k = 2; k < ct.count[o]; ++k) nx[k] = base | bits[k];
      nx += ct.count[o];
    }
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
    sc.counts.resize(cells);
    std::uint64_t sum = 0;
    for (std::size_t i = 0; i < cells; ++i) {
      std::uint64_t c = sc.cnt[i];
      if (c == 255) {
        std::uint64_t extra;
        if (!r.varint(extra)) return "truncated count overflow list";
        if (extra > ch.points) return "cell count out of range";
        c += extra;
      }
      sum += c + 1;
      if (sum > ch.points) return "cell counts exceed the chunk's point count";
      sc.counts[i] = static_cast<std::uint32_t>(c + 1);
    }
    if (sum != ch.points) return "cell counts do not add up to the chunk's point count";
  }

  const std::size_t n = static_cast<std::size_t>(ch.points);
  sc.zg.resize(n), sc.zr.resize(n), sc.zb.resize(n), sc.base.resize(n);
  if (std::string e = get_block(r, sc.zg.span(), {}, mp.mag, kGContexts); !e.empty()) return "colour G: " + e;
  for (std::size_t i = 0; i < n; ++i) sc.base[i] = mp.mag4[sc.zg[i]];
  if (std::string e = get_block(r, sc.zr.span(), sc.base.span(), mp.mag, kRContexts); !e.empty()) return "colour R-G: " + e;
  for (std::size_t i = 0; i < n; ++i) sc.base[i] = static_cast<std::uint8_t>(sc.base[i] + mp.mag[sc.zr[i]]);
  if (std::string e = get_block(r, sc.zb.span(), sc.base.span(), nullptr, kBContexts); !e.empty()) return "colour B-G: " + e;
  if (r.remaining() != 0) return std::to_string(r.remaining()) + " unused bytes at the end of the chunk";
  const std::uint32_t m = 1u << h.color_bits, mask = m - 1;
  std::uint8_t any = 0;
  for (std::size_t i = 0; i < n; ++i) any |= sc.zg[i] | sc.zr[i] | sc.zb[i];
  if (any >= m) return "colour residual out of range for " + std::to_string(h.color_bits) + " bits";

  // Points: cell centres, colours integrated along the curve and put at their bin centres.
  std::int32_t unz[256];
  for (std::uint32_t z = 0; z < m; ++z) unz[z] = static_cast<std::int32_t>(unzigzag(z, m));
  const int shift = 8 - h.color_bits;
  const std::uint32_t half = shift ? 1u << (shift - 1) : 0;
  std::uint32_t pg = 0, pr = 0, pb = 0;
  const double s = h.step, ox = h.qmin[0], oy = h.qmin[1], oz = h.qmin[2];
  std::size_t i = 0;
  for (std::size_t c = 0; c < cells; ++c) {
    const std::uint64_t q = nodes[c];
    const float x = static_cast<float>((ox + double(q & kFieldMask)) * s);
    const float y = static_cast<float>((oy + double((q >> 21) & kFieldMask)) * s);
    const float z = static_cast<float>((oz + double(q >> 42)) * s);
    const std::uint32_t k = h.merged ? 1 : sc.counts[c];
    for (std::uint32_t j = 0; j < k; ++j, ++i) {
      pg = (pg + unz[sc.zg[i]]) & mask;
      pr = (pr + unz[sc.zr[i]]) & mask;
      pb = (pb + unz[sc.zb[i]]) & mask;
      Point& p = out[i];
      p.x = x, p.y = y, p.z = z;
      p.g = static_cast<std::uint8_t>((pg << shift) | half);
      p.r = static_cast<std::uint8_t>((((pr + pg) & mask) << shift) | half);
      p.b = static_cast<std::uint8_t>((((pb + pg) & mask) << shift) | half);
      p.a = 255;
    }
  }
  return "";
}

bool parse_double(const std::string& v, double& out) {
  try {
    std::size_t used = 0;
    out = std::stod(v, &used);
    return used == v.size() && std::isfinite(out);
  } catch (const std::exception&) {
    return false;
  }
}

}  // namespace

std::unique_ptr<Codec> make_fovea(const Params& params, const std::string& where) {
  Settings s;
  auto bad = [&](const std::string& key, const std::string& v, const std::string& want) {
    throw_input_error(where, "codec 'fovea' setting '" + key + "' must be " + want + ", got '" + v + "'");
  };
  for (const auto& [k, v] : params) {
    double d = 0;
    if (k == "step_m") {
      if (!parse_double(v, d) || d < kMinStep || d > kMaxStep) bad(k, v, "a step in metres in [1e-6, 1000]");
      s.step_m = d;
    } else if (k == "voxel_divisor") {
      if (!parse_double(v, d) || d < 1 || d > 1e6) bad(k, v, "a number in [1, 1e6]");
      s.voxel_divisor = d;
    } else if (k == "color_bits") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1 || d > 8) bad(k, v, "an integer in 1..8");
      s.color_bits = static_cast<int>(d);
    } else if (k == "sampled_color_bits") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1 || d > 8) bad(k, v, "an integer in 1..8");
      s.sampled_color_bits = static_cast<int>(d);
    } else if (k == "merge") {
      if (v == "true" || v == "1")
        s.merge = true;
      else if (v == "false" || v == "0")
        s.merge = false;
      else
        bad(k, v, "true or false");
    } else if (k == "merge_refine_bits") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 0 || d > 4) bad(k, v, "an integer in 0..4");
      s.merge_refine_bits = static_cast<int>(d);
    } else if (k == "entropy") {
      if (v == "rans")
        s.entropy.mode = EntropyMode::rans;
      else if (v == "zstd")
        s.entropy.mode = EntropyMode::zstd;
      else if (v == "stored")
        s.entropy.mode = EntropyMode::stored;
      else
        bad(k, v, "rans, zstd or stored");
    } else if (k == "zstd_level") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1 || d > 19) bad(k, v, "an integer in 1..19");
      s.entropy.zstd_level = static_cast<int>(d);
    } else if (k == "threads") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 0 || d > 256) bad(k, v, "an integer in 0..256 (0 = all cores)");
      s.threads = static_cast<unsigned>(d);
    } else if (k == "chunk_points") {
      if (!parse_double(v, d) || d != std::floor(d) || d < 1024 || d > 1e9) bad(k, v, "an integer in [1024, 1e9]");
      s.chunk_points = static_cast<std::uint32_t>(d);
    } else {
      throw_input_error(where, "codec 'fovea': unknown setting '" + k +
                                   "' (known: step_m, voxel_divisor, color_bits, sampled_color_bits, merge, merge_refine_bits, entropy, zstd_level, "
                                   "threads, chunk_points)");
    }
  }
  return std::make_unique<FoveaCodec>(s);
}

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
  auto work = [&] {
    for (std::size_t k; (k = next.fetch_add(1)) < chunks.size();)
      errors[k] = decode_chunk(h, chunks[k], out.data() + chunks[k].offset, scratch[k]);
  };
  {
    std::vector<std::thread> team;
    for (unsigned t = 1; t < threads; ++t) team.emplace_back(work);
    work();
    for (auto& th : team) th.join();
  }
  for (std::size_t k = 0; k < chunks.size(); ++k)
    if (!errors[k].empty()) {
      out.clear();
      return "chunk " + std::to_string(k) + ": " + errors[k];
    }
  return "";
}

}  // namespace fovea::codec::detail
