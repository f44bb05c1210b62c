// The `fovea` codec's encoder (format: fovea_format.hpp): quantization to the grid, the Morton
// sort keys, the radix sort, chunking and the coding of each chunk.
//
// Owns: FoveaCodec (Codec::append_payload) and make_fovea. Units: metres in, grid cells of the
// region's step inside. Work is split into tasks run by the caller's executor
// (EncodeContext::parallel; the shared pool when it is not set), at most `threads` (setting) at a
// time and one per 16384 points: 1. keys and their digit counts, one share each; 2. the radix sort
// passes (radix_sort.hpp); 3. chunk boundaries (on the caller); 4. the chunks, claimed in turn. The
// output is a function of the cloud and the settings alone, whatever the executor or task count.
// Thread-safety: encode is const and reentrant; scratch memory is kept per calling thread between
// calls (a frame loop allocates nothing) and per chunk within a call.
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <stdexcept>

#include "codec_internal.hpp"
#include "entropy.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea_format.hpp"
#include "fovea_settings.hpp"
#include "morton.hpp"
#include "radix_sort.hpp"
#include "scratch_buffer.hpp"

namespace fovea::codec::detail {

namespace {

using namespace fovea_format;

struct Item {  // a point's Morton code and index, when they do not fit one 64-bit key
  std::uint64_t code;
  std::uint32_t index;
};

struct ChunkScratch {
  ScratchBuffer<std::uint64_t> codes;  ///< the two-word key's codes (packed keys are read in place)
  ScratchBuffer<std::uint64_t> cells, level_a, level_b;
  ScratchBuffer<std::uint32_t> counts;
  ScratchBuffer<std::uint8_t> r8, g8, b8;  ///< the chunk's points' colours in curve order
  std::vector<ScratchBuffer<std::uint8_t>> occ;
  ScratchBuffer<std::uint8_t> cnt, g, r, b, zg, zr, zb, base, base_b;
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

/// A chunk's sorted Morton codes: its sort keys shifted right (the packed keys hold the code above
/// the colour or the index), read in place.
struct Codes {
  const std::uint64_t* keys;
  int shift;
  std::size_t n;
  std::uint64_t operator[](std::size_t i) const { return keys[i] >> shift; }
  std::size_t size() const { return n; }
};

/// All ones when `fresh` is 0, else 0: `bits & keep_mask(fresh)` restarts an occupancy byte on a new
/// parent. As a select (fresh ? 0 : bits), GCC compiled the two-depth pass's to a conditional jump,
/// which mispredicts at every other parent.
[[gnu::always_inline]] inline std::uint32_t keep_mask(std::size_t fresh) { return static_cast<std::uint32_t>(fresh) - 1u; }

/// Codes one chunk: its points' sorted Morton codes, with their colours in curve order in sc.r/g/b
/// already cut to color_bits (unmerged) or in full in sc.r8/g8/b8 (merged).
[[gnu::always_inline]] inline void encode_chunk_impl(const FoveaSettings& s, int D, Codes codes, ChunkScratch& sc) {
  const Maps& mp = maps();
  const std::size_t n = codes.size();
  // Cells and counts. A refined merge groups the fine-grid codes by their coarse cell (the code
  // without its last 3·bits bits) and puts the cell's point at their centroid on the fine grid,
  // which stays inside the coarse cell, so the cells stay in curve order.
  std::uint64_t* cell = sc.cells.resize(n);
  std::uint32_t* count = sc.counts.resize(n);
  std::size_t cells = 0;
  bool shared = false;  // two points in one cell
  const int group = s.merge ? 3 * s.merge_refine_bits : 0;
  if (group == 0) {
    // Branch-free: slot `cells` holds the current run and is kept when the next code differs.
    std::uint64_t last = codes[0];
    std::size_t run = 0;
    for (std::size_t i = 1; i < n; ++i) {
      const std::uint64_t c = codes[i];
      const bool fresh = c != last;
      cell[cells] = last;
      count[cells] = static_cast<std::uint32_t>(i - run);
      cells += fresh;
      run = fresh ? i : run;
      shared |= !fresh;
      last = c;
    }
    cell[cells] = last;
    count[cells++] = static_cast<std::uint32_t>(n - run);
  } else {
    for (std::size_t i = 0; i < n;) {
      std::size_t j = i + 1;
      while (j < n && codes[j] >> group == codes[i] >> group) ++j;
      std::uint64_t sx = 0, sy = 0, sz = 0;
      for (std::size_t k = i; k < j; ++k)
        sx += morton_compact(codes[k]), sy += morton_compact(codes[k] >> 1), sz += morton_compact(codes[k] >> 2);
      const std::uint64_t m = j - i;
      cell[cells] = morton_encode(static_cast<std::uint32_t>((sx + m / 2) / m), static_cast<std::uint32_t>((sy + m / 2) / m),
                                  static_cast<std::uint32_t>((sz + m / 2) / m));
      count[cells++] = static_cast<std::uint32_t>(j - i);
      shared |= j - i > 1;
      i = j;
    }
  }
  sc.cells.truncate(cells);
  sc.counts.truncate(cells);
  // Colours in curve order, cut to color_bits: unmerged, the caller wrote them to sc.r/g/b; merged
  // cells take the rounded mean of sc.r8/g8/b8.
  const int shift = 8 - s.color_bits;
  const std::size_t n_out = s.merge ? cells : n;
  std::uint8_t* R = s.merge ? sc.r.resize(n_out) : sc.r.data();
  std::uint8_t* G = s.merge ? sc.g.resize(n_out) : sc.g.data();
  std::uint8_t* B = s.merge ? sc.b.resize(n_out) : sc.b.data();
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
  // parent and kept only if it is). Two depths a pass: the nodes of depth d+1 give the occupancy
  // of their parents (depth d) and of their grandparents (depth d-1, whose child index is bits
  // 0-2 of the parent's code), and the grandparents are the next pass's nodes.
  const std::size_t levels = static_cast<std::size_t>(D - P);
  if (sc.occ.size() < levels) sc.occ.resize(levels);
  const std::uint64_t* src = cell;
  std::size_t count_src = cells;
  bool in_a = false;
  for (int d = D - 1; d >= P;) {
    std::uint64_t* up = (in_a ? sc.level_b : sc.level_a).resize(count_src);
    std::uint8_t* o = sc.occ[static_cast<std::size_t>(d - P)].resize(count_src);
    if (d - 1 >= P) {
      std::uint8_t* o2 = sc.occ[static_cast<std::size_t>(d - 1 - P)].resize(count_src);
      std::size_t k = 0, k2 = 0;
      std::uint64_t last = src[0] >> 3, last2 = src[0] >> 6;
      std::uint32_t bits = 0, bits2 = 0;
      for (std::size_t i = 0; i < count_src; ++i) {
        const std::uint64_t c = src[i], p = c >> 3, g = c >> 6;
        const std::size_t fresh = p != last, fresh2 = g != last2;
        o[k] = static_cast<std::uint8_t>(bits);
        k += fresh;
        bits = (bits & keep_mask(fresh)) | 1u << (c & 7);
        last = p;
        o2[k2] = static_cast<std::uint8_t>(bits2);
        up[k2] = last2;
        k2 += fresh2;
        bits2 = (bits2 & keep_mask(fresh2)) | 1u << (p & 7);
        last2 = g;
      }
      o[k++] = static_cast<std::uint8_t>(bits);
      o2[k2] = static_cast<std::uint8_t>(bits2);
      up[k2++] = last2;
      sc.occ[static_cast<std::size_t>(d - P)].truncate(k);
      sc.occ[static_cast<std::size_t>(d - 1 - P)].truncate(k2);
      count_src = k2;
      d -= 2;
    } else {
      std::size_t k = 0;
      std::uint64_t last = src[0] >> 3;
      std::uint32_t bits = 0;
      for (std::size_t i = 0; i < count_src; ++i) {
        const std::uint64_t c = src[i], p = c >> 3;
        const std::size_t fresh = p != last;
        o[k] = static_cast<std::uint8_t>(bits);
        up[k] = last;
        k += fresh;
        bits = (bits & keep_mask(fresh)) | 1u << (c & 7);
        last = p;
      }
      o[k] = static_cast<std::uint8_t>(bits);
      up[k++] = last;
      sc.occ[static_cast<std::size_t>(d - P)].truncate(k);
      count_src = k;
      d -= 1;
    }
    src = up;
    in_a = !in_a;
  }
  for (std::size_t l = 0; l < levels; ++l) put_block(w, sc.occ[l].span(), s.entropy, {}, mp.occ, kOccContexts, sc.entropy);

  if (!s.merge && !shared) {  // no two points share a cell: a constant block of zeros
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
  // One pass makes the residuals and both context bases (R−G's from G's residual, B−G's from
  // both), each byte kept in a register for the next use instead of read back after its store.
  std::uint8_t* base = sc.base.resize(n_out);
  std::uint8_t* base_b = sc.base_b.resize(n_out);
  std::uint32_t pg = 0, pr = 0, pb = 0;
  for (std::size_t i = 0; i < n_out; ++i) {
    const std::uint32_t g = G[i], r = (R[i] - g) & mask, b = (B[i] - g) & mask;
    const std::uint8_t vg = zz[(g - pg) & mask], vr = zz[(r - pr) & mask], vb = zz[(b - pb) & mask];
    zg[i] = vg;
    zr[i] = vr;
    zb[i] = vb;
    const std::uint8_t bg = mp.mag4[vg];
    base[i] = bg;
    base_b[i] = static_cast<std::uint8_t>(bg + mp.mag[vr]);
    pg = g, pr = r, pb = b;
  }
  put_block(w, sc.zg.span(), s.entropy, {}, mp.mag, kGContexts, sc.entropy);
  put_block(w, sc.zr.span(), s.entropy, sc.base.span(), mp.mag, kRContexts, sc.entropy);
  put_block(w, sc.zb.span(), s.entropy, sc.base_b.span(), nullptr, kBContexts, sc.entropy);
}

#if defined(__x86_64__)
// BMI2's shlx shifts by a register in one micro-op (the legacy shift by cl takes several): the
// octree's child bits are such shifts.
[[gnu::target("bmi2")]] void encode_chunk_bmi2(const FoveaSettings& s, int D, Codes codes, ChunkScratch& sc) {
  encode_chunk_impl(s, D, codes, sc);
}
#endif

void encode_chunk(const FoveaSettings& s, int D, Codes codes, ChunkScratch& sc) {
#if defined(__x86_64__)
  static const bool bmi2 = __builtin_cpu_supports("bmi2");
  if (bmi2) return encode_chunk_bmi2(s, D, codes, sc);
#endif
  encode_chunk_impl(s, D, codes, sc);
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
  explicit FoveaCodec(FoveaSettings s) : s_(s) {}
  CodecId id() const override { return CodecId::fovea; }
  std::uint8_t payload_version() const override { return kVersion; }
  bool preserves_count() const override { return !s_.merge; }
  std::string settings() const override { return describe(s_); }
  std::string unsampled_settings() const override { return describe_unsampled(s_); }
  std::vector<std::uint8_t> encode_payload(std::span<const Point> cloud, const EncodeContext& ctx) const override {
    std::vector<std::uint8_t> out;
    append_payload(cloud, ctx, out);
    return out;
  }
  void append_payload(std::span<const Point> cloud, const EncodeContext& ctx, std::vector<std::uint8_t>& out) const override;

 private:
  FoveaSettings s_;
};

}  // namespace

void FoveaCodec::append_payload(std::span<const Point> cloud, const EncodeContext& ctx, std::vector<std::uint8_t>& out) const {
  const std::size_t n = cloud.size();
  const double cell_step = ctx.voxel_size_m > 0 ? std::max(s_.step_m, ctx.voxel_size_m / s_.voxel_divisor) : s_.step_m;
  FoveaSettings s = s_;  // this region's colour bits
  if (ctx.voxel_size_m > 0 && s_.sampled_color_bits) s.color_bits = s_.sampled_color_bits;
  s.entropy.zstd_for_tables = ctx.reused;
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
  const ParallelFor& parallel = or_shared_pool(ctx.parallel);
  const unsigned threads = static_cast<unsigned>(
      std::clamp<std::size_t>(resolve_threads(s_.threads), 1, std::max<std::size_t>(1, n / 16384)));
  // The sort key: the Morton code over the point's colour (no gather after the sort), or over
  // its index, or beside its index when neither fits 64 bits.
  const int ib = n > 1 ? 64 - std::countl_zero(std::uint64_t{n - 1}) : 0;  // index bits
  const KeyMode mode = 3 * D + 24 <= 64 ? KeyMode::colour : 3 * D + ib <= 64 ? KeyMode::index : KeyMode::pair;
  const bool packed = mode != KeyMode::pair;
  const int lo_bit = mode == KeyMode::colour ? 24 : mode == KeyMode::index ? ib : 0, hi_bit = lo_bit + 3 * D;
  // Alone, every pass is counted here; in shares, pass 0 (the sort counts later passes itself).
  const int counted = threads == 1 ? radix_passes(lo_bit, hi_bit) : std::min(1, radix_passes(lo_bit, hi_bit));
  // Two copies a share (radix_count); each share zeroes the passes it counts (not all of them:
  // that would cost more than counting a small region).
  if (wk.hist.size() < 2 * radix_hist_size(threads)) wk.hist.resize(2 * radix_hist_size(threads));
  if (packed) {
    wk.keys.resize(n);
    wk.keys_tmp.resize(n);
  } else {
    wk.items.resize(n);
    wk.items_tmp.resize(n);
  }

  // 1. Keys of each share, and its digit counts.
  parallel(threads, [&](std::size_t t) {
    const std::size_t i0 = n * t / threads, i1 = n * (t + 1) / threads;
    std::uint32_t* h = wk.hist.data() + t * kRadixMaxPasses * kRadixBuckets;
    std::uint32_t* h2 = wk.hist.data() + (threads + t) * kRadixMaxPasses * kRadixBuckets;
    std::fill(h, h + counted * kRadixBuckets, 0u);
    std::fill(h2, h2 + counted * kRadixBuckets, 0u);
    fill_keys(job, mode, ib, i0, i1, wk.keys.data(), wk.items.data());
    if (packed) {
      const std::uint64_t* keys = wk.keys.data();
      radix_count([&](std::size_t i) { return keys[i] >> lo_bit; }, i0, i1, counted, hi_bit - lo_bit, h, h2);
    } else {
      const Item* items = wk.items.data();
      radix_count([&](std::size_t i) { return items[i].code; }, i0, i1, counted, hi_bit - lo_bit, h, h2);
    }
  });
  // 2. Sort.
  if (packed)
    radix_sort_counted(wk.keys, wk.keys_tmp, wk.hist.data(), threads, lo_bit, hi_bit, [](std::uint64_t k) { return k; },
                       parallel);
  else
    radix_sort_counted(wk.items, wk.items_tmp, wk.hist.data(), threads, lo_bit, hi_bit,
                       [](const Item& it) { return it.code; }, parallel);
  // 3. Chunk boundaries (every chunk_points points, moved to the next cell boundary). Cells
  // (merged blocks of cells, with refine) must not straddle two chunks.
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
  const std::size_t n_chunks = wk.chunk_begin.size() - 1;
  if (wk.chunks.size() < n_chunks) wk.chunks.resize(n_chunks);
  // 4. Chunks: colours split from the keys (the codes are read from the keys in place), coded;
  // each task takes the next chunk in turn.
  std::atomic<std::size_t> next_chunk{0};
  parallel(std::min<std::size_t>(threads, n_chunks), [&](std::size_t) {
    for (std::size_t k; (k = next_chunk.fetch_add(1)) < n_chunks;) {
      ChunkScratch& sc = wk.chunks[k];
      const std::size_t b = wk.chunk_begin[k], e = wk.chunk_begin[k + 1];
      // Unmerged chunks take their colours cut to color_bits at once; merged ones average first.
      const int cut = s.merge ? 0 : 8 - s.color_bits;
      std::uint8_t* r8 = (s.merge ? sc.r8 : sc.r).resize(e - b);
      std::uint8_t* g8 = (s.merge ? sc.g8 : sc.g).resize(e - b);
      std::uint8_t* b8 = (s.merge ? sc.b8 : sc.b).resize(e - b);
      Codes codes{packed ? wk.keys.data() + b : nullptr, lo_bit, e - b};
      // The keys through a local pointer: the byte stores may alias the vector's own pointer,
      // which the loop would otherwise reload at every store.
      const std::uint64_t* const keys = wk.keys.data();
      if (mode == KeyMode::colour) {
        for (std::size_t i = b; i < e; ++i) {
          const std::uint64_t k = keys[i];
          r8[i - b] = static_cast<std::uint8_t>(static_cast<std::uint8_t>(k) >> cut);
          g8[i - b] = static_cast<std::uint8_t>(static_cast<std::uint8_t>(k >> 8) >> cut);
          b8[i - b] = static_cast<std::uint8_t>(static_cast<std::uint8_t>(k >> 16) >> cut);
        }
      } else if (mode == KeyMode::index) {
        const std::uint64_t imask = (std::uint64_t{1} << ib) - 1;
        for (std::size_t i = b; i < e; ++i) {
          const Point& p = cloud[keys[i] & imask];
          r8[i - b] = static_cast<std::uint8_t>(p.r >> cut), g8[i - b] = static_cast<std::uint8_t>(p.g >> cut),
                 b8[i - b] = static_cast<std::uint8_t>(p.b >> cut);
        }
      } else {
        std::uint64_t* c = sc.codes.resize(e - b);
        for (std::size_t i = b; i < e; ++i) {
          c[i - b] = wk.items[i].code;
          const Point& p = cloud[wk.items[i].index];
          r8[i - b] = static_cast<std::uint8_t>(p.r >> cut), g8[i - b] = static_cast<std::uint8_t>(p.g >> cut),
                 b8[i - b] = static_cast<std::uint8_t>(p.b >> cut);
        }
        codes = {c, 0, e - b};
      }
      encode_chunk(s, D, codes, sc);
    }
  });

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

std::unique_ptr<Codec> make_fovea(const Params& params, const std::string& where) {
  return std::make_unique<FoveaCodec>(parse_fovea_settings(params, where));
}

}  // namespace fovea::codec::detail
