// Static-model rANS after F. Giesen's rans_byte.h / rans_word_sse41.h: 32-bit states kept below
// 2^31 (L = 2^15, 16-bit renormalization, so at most one word per symbol each way) so that the
// encoder can replace the division by a 31-bit reciprocal multiplication; four interleaved states
// for instruction-level parallelism; per-context tables. Plus zstd and stored blocks. See
// entropy.hpp for the format.
#include "entropy.hpp"

#include <zstd.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <memory>

namespace fovea::codec::detail {

namespace {

constexpr std::uint32_t kScaleBits = 12;
constexpr std::uint32_t kScale = 1u << kScaleBits;
constexpr std::uint32_t kL = 1u << 15;
constexpr int kStates = 4;
constexpr std::size_t kTwoCountsFrom = 4096;
/// A rANS block whose tables exceed 1/kTryZstdTables of it is also tried as zstd (level 1).
constexpr std::size_t kTryZstdTables = 8;  ///< blocks this long count into two alternating tables

enum Mode : std::uint8_t { kStored = 0, kConstant = 1, kRans = 2, kZstd = 3 };

using Freqs = std::array<std::uint16_t, 256>;

/// Scales counts (sum `total` > 0) to frequencies summing to kScale, every used symbol >= 1. Only
/// symbols [lo, hi] may have counts (f is zero elsewhere): the loops stay in that range.
void normalize(const std::uint32_t* counts, std::uint64_t total, Freqs& f, int lo, int hi) {
  std::uint32_t sum = 0;
  int best = lo;
  for (int s = lo; s <= hi; ++s) {
    if (counts[s] == 0) {
      f[s] = 0;
      continue;
    }
    // Round to nearest; every used symbol keeps at least 1.
    const std::uint64_t v = (std::uint64_t{counts[s]} * kScale + total / 2) / total;
    f[s] = static_cast<std::uint16_t>(std::max<std::uint64_t>(1, v));
    sum += f[s];
    if (counts[s] > counts[best]) best = s;
  }
  if (sum <= kScale) {
    f[best] = static_cast<std::uint16_t>(f[best] + (kScale - sum));
    return;
  }
  // Rounding and the minimum of 1 overshot: take the excess from the largest frequencies.
  while (sum > kScale) {
    int top = -1;
    for (int s = lo; s <= hi; ++s)
      if (f[s] > 1 && (top < 0 || f[s] > f[top])) top = s;
    const std::uint32_t take = std::min<std::uint32_t>(sum - kScale, std::max<std::uint32_t>(1, f[top] / 16));
    f[top] = static_cast<std::uint16_t>(f[top] - take);
    sum -= take;
  }
}

void enc_sym_init(EntropyScratch::Sym& e, std::uint32_t start, std::uint32_t freq) {
  e.x_max = ((kL >> kScaleBits) << 16) * freq;  // <= 2^31
  e.cmpl_freq = static_cast<std::uint16_t>(kScale - freq);
  if (freq < 2) {
    e.rcp_freq = ~0u;
    e.rcp_shift = 32;
    e.bias = start + kScale - 1;
  } else {
    std::uint32_t shift = 0;
    while (freq > (1u << shift)) ++shift;
    e.rcp_freq = static_cast<std::uint32_t>(((1ull << (shift + 31)) + freq - 1) / freq);
    e.rcp_shift = static_cast<std::uint16_t>(32 + shift - 1);  // both shifts of x · rcp in one
    e.bias = start;
  }
}

/// Branch-free: the word is always stored below ptr (scratch space until emitted), and ptr moves
/// only when it is emitted; the renormalization decision is data-dependent and would mispredict.
/// Written as arithmetic on the 0/1 decision (a shift by 16·emit, a pointer step of 2·emit): as
/// selects, GCC compiled them to a conditional jump, which mispredicts about as often as it is taken.
[[gnu::always_inline]] inline std::uint32_t enc_put(std::uint32_t x, std::uint8_t*& ptr, const EntropyScratch::Sym& s) {
  const std::uint32_t emit = x >= s.x_max;
  const std::uint16_t word = static_cast<std::uint16_t>(x);  // little-endian host
  std::memcpy(ptr - 2, &word, 2);
  ptr -= 2 * emit;
  x >>= 16 * emit;
  const auto q = static_cast<std::uint32_t>((std::uint64_t{x} * s.rcp_freq) >> s.rcp_shift);
  return x + s.bias + q * s.cmpl_freq;
}

/// Symbols [lo, hi] hold every non-zero frequency.
void write_table(ByteWriter& w, const Freqs& f, int lo, int hi) {
  int n = 0;
  for (int s = lo; s <= hi; ++s) n += f[s] != 0;
  w.varint(static_cast<std::uint64_t>(n));
  if (n == 0) return;
  if (n >= 32) {
    std::uint8_t bitmap[32] = {};
    for (int s = lo; s <= hi; ++s)
      if (f[s]) bitmap[s >> 3] = static_cast<std::uint8_t>(bitmap[s >> 3] | (1u << (s & 7)));
    w.bytes(bitmap);
  } else {
    for (int s = lo; s <= hi; ++s)
      if (f[s]) w.u8(static_cast<std::uint8_t>(s));
  }
  int written = 0;
  for (int s = lo; s <= hi && written < n - 1; ++s)
    if (f[s]) {
      w.varint(f[s] - 1u);
      ++written;
    }
}

/// The block is cut into kStates quarters [q·L, (q+1)·L) (L = ceil(n / kStates)), each coded by
/// its own state, in lockstep; a byte's order-1 context is the previous byte of its quarter.
struct Quarters {
  std::size_t len, begin[kStates], size[kStates];
  explicit Quarters(std::size_t n) : len((n + kStates - 1) / kStates) {
    for (int q = 0; q < kStates; ++q) {
      begin[q] = std::min(n, q * len);
      size[q] = std::min(n, (q + 1) * len) - begin[q];
    }
  }
};

/// Counts symbols per context (two alternating copies: runs of one symbol would otherwise chain
/// increments of one counter) and keeps each byte's table index context · 256 + byte in idx, so
/// the coding pass reads one 16-bit index a symbol instead of forming its context again.
template <bool kBase, bool kMap>
void count_symbols(std::span<const std::uint8_t> raw, const std::uint8_t* base, const std::uint8_t* map, int n_ctx,
                   std::vector<std::uint32_t>& counts, std::uint16_t* idx) {
  const std::size_t stride = static_cast<std::size_t>(n_ctx) * 256;
  // A short block counts into one table: zeroing and adding a second would cost more than the
  // chains of increments it breaks.
  const bool two = raw.size() >= kTwoCountsFrom;
  counts.assign(two ? 2 * stride : stride, 0);
  std::uint32_t* h[2] = {counts.data(), counts.data() + (two ? stride : 0)};
  const Quarters qs(raw.size());
  const std::uint8_t* in = raw.data();
  for (int q = 0; q < kStates; ++q) {
    const std::size_t b = qs.begin[q], e = b + qs.size[q];
    if (b == e) continue;
    // The quarter's first byte has the context of a previous byte 0.
    const std::uint32_t c0 = (kBase ? base[b] : 0u) + (kMap ? map[0] : 0u);
    idx[b] = static_cast<std::uint16_t>(c0 << 8 | in[b]);
    ++h[b & 1][idx[b]];
    for (std::size_t i = b + 1; i < e; ++i) {
      const std::uint32_t c = (kBase ? base[i] : 0u) + (kMap ? map[in[i - 1]] : 0u);
      const auto k = static_cast<std::uint16_t>(c << 8 | in[i]);
      idx[i] = k;
      ++h[i & 1][k];
    }
  }
  if (two)
    for (std::size_t k = 0; k < stride; ++k) h[0][k] += h[1][k];
}

/// Codes the symbols whose table indices count_symbols() left in idx, backwards from ptr.
[[gnu::always_inline]] inline std::uint8_t* encode_symbols_impl(const std::uint16_t* idx, std::size_t n,
                                                                const EntropyScratch::Sym* table, std::uint8_t* ptr,
                                                                std::uint32_t* x) {
  const Quarters qs(n);
  const std::uint16_t* src[kStates];
  for (int q = 0; q < kStates; ++q) src[q] = idx + qs.begin[q];
  std::uint32_t x0 = x[0], x1 = x[1], x2 = x[2], x3 = x[3];
  // Exactly the reverse of the decoder's order: rounds backwards, quarters 3..0 within a round.
  std::size_t r = qs.len;
  while (r > qs.size[kStates - 1]) {  // the rounds in which the last quarters have run out
    --r;
    if (r < qs.size[3]) x3 = enc_put(x3, ptr, table[src[3][r]]);
    if (r < qs.size[2]) x2 = enc_put(x2, ptr, table[src[2][r]]);
    if (r < qs.size[1]) x1 = enc_put(x1, ptr, table[src[1][r]]);
    if (r < qs.size[0]) x0 = enc_put(x0, ptr, table[src[0][r]]);
  }
  while (r > 0) {
    --r;
    x3 = enc_put(x3, ptr, table[src[3][r]]);
    x2 = enc_put(x2, ptr, table[src[2][r]]);
    x1 = enc_put(x1, ptr, table[src[1][r]]);
    x0 = enc_put(x0, ptr, table[src[0][r]]);
  }
  x[0] = x0, x[1] = x1, x[2] = x2, x[3] = x3;
  return ptr;
}

std::uint8_t* encode_symbols_base(const std::uint16_t* idx, std::size_t n, const EntropyScratch::Sym* table,
                                  std::uint8_t* ptr, std::uint32_t* x) {
  return encode_symbols_impl(idx, n, table, ptr, x);
}

#if defined(__x86_64__)
// BMI2's shrx shifts by a register in one micro-op (the legacy shift by cl takes several).
[[gnu::target("bmi2")]] std::uint8_t* encode_symbols_bmi2(const std::uint16_t* idx, std::size_t n,
                                                         const EntropyScratch::Sym* table, std::uint8_t* ptr,
                                                         std::uint32_t* x) {
  return encode_symbols_impl(idx, n, table, ptr, x);
}
#endif

std::uint8_t* encode_symbols(const std::uint16_t* idx, std::size_t n, const EntropyScratch::Sym* table,
                             std::uint8_t* ptr, std::uint32_t* x) {
#if defined(__x86_64__)
  static const bool bmi2 = __builtin_cpu_supports("bmi2");
  if (bmi2) return encode_symbols_bmi2(idx, n, table, ptr, x);
#endif
  return encode_symbols_base(idx, n, table, ptr, x);
}

/// Writes tables, states and words to scratch.coded. Returns false (nothing written) when the
/// block holds a single symbol, which *constant receives.
template <bool kBase, bool kMap>
bool rans_encode(std::span<const std::uint8_t> raw, const std::uint8_t* base, const std::uint8_t* map, int n_ctx,
                 EntropyScratch& sc, std::uint8_t* constant) {
  std::uint16_t* idx = sc.idx.resize(raw.size());
  count_symbols<kBase, kMap>(raw, base, map, n_ctx, sc.counts, idx);
  const std::uint32_t* counts = sc.counts.data();
  {
    std::uint32_t seen[256] = {};
    for (int c = 0; c < n_ctx; ++c)
      for (int s = 0; s < 256; ++s) seen[s] |= counts[std::size_t(c) * 256 + s];
    int distinct = 0;
    for (int s = 0; s < 256; ++s)
      if (seen[s]) ++distinct, *constant = static_cast<std::uint8_t>(s);
    if (distinct <= 1) return false;
  }
  EntropyScratch::Sym* syms = sc.syms.resize(static_cast<std::size_t>(n_ctx) * 256);
  sc.coded.clear();
  ByteWriter w(sc.coded);
  for (int c = 0; c < n_ctx; ++c) {
    const std::uint32_t* cc = counts + std::size_t(c) * 256;
    // The range of symbols present: the table's loops stay in it (contexts are often sparse).
    std::uint64_t total = 0;
    int lo = 256, hi = -1;
    for (int s = 0; s < 256; ++s) {
      total += cc[s];
      lo = cc[s] && lo == 256 ? s : lo;
      hi = cc[s] ? s : hi;
    }
    if (total == 0) {  // an unused context: an empty table
      w.varint(0);
      continue;
    }
    Freqs f{};
    normalize(cc, total, f, lo, hi);
    write_table(w, f, lo, hi);
    std::uint32_t start = 0;
    for (int s = lo; s <= hi; ++s) {
      if (f[s]) enc_sym_init(syms[std::size_t(c) * 256 + s], start, f[s]);
      start += f[s];
    }
  }
  sc.table_bytes = sc.coded.size();
  // Encode backwards: at most one 16-bit word a symbol, and 2 bytes of slack below, as every
  // enc_put writes the 2 bytes under ptr.
  const std::size_t n = raw.size();
  std::uint8_t* const begin = sc.words.resize(2 * n + 2);
  std::uint8_t* const end = begin + 2 * n + 2;
  std::uint32_t x[kStates] = {kL, kL, kL, kL};
  std::uint8_t* ptr = encode_symbols(idx, n, syms, end, x);
  // States before the words: the decoder reads state 0 first.
  for (int k = 0; k < kStates; ++k)
    for (int b = 0; b < 4; ++b) sc.coded.push_back(static_cast<std::uint8_t>(x[k] >> (8 * b)));
  sc.coded.insert(sc.coded.end(), ptr, end);
  return true;
}

/// Decoding table entry: symbol | (freq - 1) << 8 | (slot - start) << 20.
std::string read_table(ByteReader& r, std::uint32_t* tab) {
  std::uint64_t n;
  if (!r.varint(n)) return "truncated frequency table";
  if (n > 256) return "frequency table lists " + std::to_string(n) + " symbols";
  if (n == 0) {  // unused context: symbol 0 at probability 1, the state never changes
    for (std::uint32_t slot = 0; slot < kScale; ++slot) tab[slot] = (kScale - 1) << 8 | slot << 20;
    return "";
  }
  std::uint8_t symbols[256];
  if (n >= 32) {
    std::span<const std::uint8_t> bitmap;
    if (!r.bytes(32, bitmap)) return "truncated symbol bitmap";
    std::size_t k = 0;
    for (int s = 0; s < 256; ++s)
      if (bitmap[std::size_t(s) >> 3] >> (s & 7) & 1) {
        if (k == n) return "symbol bitmap disagrees with the symbol count";
        symbols[k++] = static_cast<std::uint8_t>(s);
      }
    if (k != n) return "symbol bitmap disagrees with the symbol count";
  } else {
    for (std::size_t k = 0; k < n; ++k) {
      if (!r.u8(symbols[k])) return "truncated symbol list";
      if (k > 0 && symbols[k] <= symbols[k - 1]) return "symbol list is not increasing";
    }
  }
  std::uint32_t freq[256];
  std::uint32_t sum = 0;
  for (std::size_t k = 0; k + 1 < n; ++k) {
    std::uint64_t f;
    if (!r.varint(f)) return "truncated frequencies";
    if (f >= kScale) return "frequency out of range";
    sum += static_cast<std::uint32_t>(f + 1);
    if (sum >= kScale) return "frequencies exceed the total";
    freq[k] = static_cast<std::uint32_t>(f + 1);
  }
  freq[n - 1] = kScale - sum;
  std::uint32_t start = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const std::uint32_t hi = symbols[k] | (freq[k] - 1) << 8;
    for (std::uint32_t j = 0; j < freq[k]; ++j) tab[start + j] = hi | j << 20;
    start += freq[k];
  }
  return "";
}

template <bool kBase, bool kMap>
std::string rans_decode_loop(const std::uint32_t* tab, const std::uint32_t* x_in, const std::uint8_t* p,
                             const std::uint8_t* end, std::uint8_t* out, std::size_t n, const std::uint8_t* base,
                             const std::uint8_t* map) {
  const Quarters qs(n);
  std::uint8_t* dst[kStates];
  const std::uint8_t* bs[kStates];
  for (int q = 0; q < kStates; ++q) dst[q] = out + qs.begin[q], bs[q] = kBase ? base + qs.begin[q] : nullptr;
  std::uint32_t x0 = x_in[0], x1 = x_in[1], x2 = x_in[2], x3 = x_in[3];
  std::uint32_t prev0 = 0, prev1 = 0, prev2 = 0, prev3 = 0;
  // One symbol of quarter q; `checked` guards the word it may read (off the fast path).
  bool short_input = false;
  auto step = [&](std::uint32_t& x, std::uint32_t& prev, int q, std::size_t r, bool checked) {
    const std::uint32_t c = (kBase ? bs[q][r] : 0u) + (kMap ? map[prev] : 0u);
    const std::uint32_t e = tab[(c << kScaleBits) | (x & (kScale - 1))];
    std::uint32_t s = (((e >> 8) & (kScale - 1)) + 1) * (x >> kScaleBits) + (e >> 20);
    const bool take = s < kL;
    bool have = true;
    if (checked) {
      have = end - p >= 2;
      short_input |= take & !have;
    }
    std::uint16_t word = 0;
    if (!checked || have) std::memcpy(&word, p, 2);
    // x = take ? s << 16 | word : s, as arithmetic on the 0/1 decision (GCC compiles the select
    // to a conditional jump, which mispredicts on every other renormalization).
    const std::uint32_t t = take;
    x = s << (16 * t) | (word & (0u - t));
    p += 2 * (t & have);
    prev = e & 0xff;
    dst[q][r] = static_cast<std::uint8_t>(e);
  };
  std::size_t r = 0;
  const std::size_t full = qs.size[kStates - 1];
  // A round reads at most 8 bytes: while that many remain, no per-symbol bounds check.
  for (; r < full && end - p >= 8; ++r) {
    step(x0, prev0, 0, r, false);
    step(x1, prev1, 1, r, false);
    step(x2, prev2, 2, r, false);
    step(x3, prev3, 3, r, false);
  }
  for (; r < qs.len; ++r) {
    if (r < qs.size[0]) step(x0, prev0, 0, r, true);
    if (r < qs.size[1]) step(x1, prev1, 1, r, true);
    if (r < qs.size[2]) step(x2, prev2, 2, r, true);
    if (r < qs.size[3]) step(x3, prev3, 3, r, true);
  }
  if (short_input) return "rANS data ends early";
  if (p != end) return "rANS data has " + std::to_string(end - p) + " trailing bytes";
  if (x0 != kL || x1 != kL || x2 != kL || x3 != kL) return "rANS final state mismatch (corrupt data)";
  return "";
}

std::string rans_decode(std::span<const std::uint8_t> coded, std::span<std::uint8_t> out,
                        std::span<const std::uint8_t> base, const std::uint8_t* map, int n_ctx) {
  ByteReader r(coded);
  thread_local std::vector<std::uint32_t> tables;
  tables.resize(static_cast<std::size_t>(n_ctx) << kScaleBits);
  for (int c = 0; c < n_ctx; ++c)
    if (std::string e = read_table(r, tables.data() + (std::size_t(c) << kScaleBits)); !e.empty()) return e;
  std::uint32_t x[kStates];
  for (auto& s : x)
    if (!r.u32(s)) return "truncated rANS state";
  if (r.remaining() % 2) return "rANS data is not a whole number of words";
  std::span<const std::uint8_t> rest;
  r.bytes(r.remaining(), rest);
  const std::uint8_t* p = rest.data();
  const std::uint8_t* end = p + rest.size();
  const bool has_base = !base.empty();
  const std::uint32_t* tab = tables.data();
  if (has_base && map) return rans_decode_loop<true, true>(tab, x, p, end, out.data(), out.size(), base.data(), map);
  if (has_base) return rans_decode_loop<true, false>(tab, x, p, end, out.data(), out.size(), base.data(), map);
  if (map) return rans_decode_loop<false, true>(tab, x, p, end, out.data(), out.size(), base.data(), map);
  return rans_decode_loop<false, false>(tab, x, p, end, out.data(), out.size(), base.data(), map);
}

}  // namespace

namespace {

/// A thread's zstd contexts, made once: ZSTD_compress/ZSTD_decompress set one up (and allocate
/// its workspace) on every call, which costs more than a short block's coding.
ZSTD_CCtx* zstd_cctx() {
  thread_local const std::unique_ptr<ZSTD_CCtx, std::size_t (*)(ZSTD_CCtx*)> c(ZSTD_createCCtx(), ZSTD_freeCCtx);
  return c.get();
}
ZSTD_DCtx* zstd_dctx() {
  thread_local const std::unique_ptr<ZSTD_DCtx, std::size_t (*)(ZSTD_DCtx*)> c(ZSTD_createDCtx(), ZSTD_freeDCtx);
  return c.get();
}

}  // namespace

void put_block(ByteWriter& w, std::span<const std::uint8_t> raw, const EntropyOptions& options,
               std::span<const std::uint8_t> base, const std::uint8_t* map, int n_ctx, EntropyScratch& sc) {
  if (n_ctx < 1 || n_ctx > kMaxContexts) n_ctx = 1, base = {}, map = nullptr;
  Mode mode = kStored;
  std::uint8_t constant = 0;
  // Tables cost more than a short block can save: short blocks are stored (or constant).
  constexpr std::size_t kMinCoded = 48;
  if (options.mode == EntropyMode::rans && raw.size() >= kMinCoded) {
    const bool has_base = !base.empty();
    const bool coded = has_base && map  ? rans_encode<true, true>(raw, base.data(), map, n_ctx, sc, &constant)
                       : has_base       ? rans_encode<true, false>(raw, base.data(), map, n_ctx, sc, &constant)
                       : map            ? rans_encode<false, true>(raw, base.data(), map, n_ctx, sc, &constant)
                                        : rans_encode<false, false>(raw, base.data(), map, n_ctx, sc, &constant);
    mode = coded ? kRans : kConstant;
    // A block whose frequency tables are a large share of its rANS form (short blocks, many
    // contexts: a map node coded as a part of its own, a region of a few thousand points) is often
    // smaller as one zstd frame, which needs no tables: with zstd_for_tables the smaller is kept
    // (the decoder reads either). Larger blocks, whose tables are a small share, are not tried.
    if (mode == kRans && options.zstd_for_tables && sc.table_bytes * kTryZstdTables > sc.coded.size()) {
      sc.alt.resize(ZSTD_compressBound(raw.size()));
      ZSTD_CCtx* const cctx = zstd_cctx();
      const std::size_t n = cctx ? ZSTD_compressCCtx(cctx, sc.alt.data(), sc.alt.size(), raw.data(), raw.size(), 1) : 0;
      if (n > 0 && !ZSTD_isError(n) && n < sc.coded.size()) {
        sc.alt.resize(n);
        std::swap(sc.coded, sc.alt);
        mode = kZstd;
      }
    }
  } else if (!raw.empty() && std::all_of(raw.begin(), raw.end(), [&](std::uint8_t b) { return b == raw[0]; })) {
    constant = raw[0];
    mode = kConstant;
  } else if (options.mode == EntropyMode::zstd && raw.size() >= kMinCoded) {
    sc.coded.resize(ZSTD_compressBound(raw.size()));
    ZSTD_CCtx* const cctx = zstd_cctx();
    const std::size_t n = cctx ? ZSTD_compressCCtx(cctx, sc.coded.data(), sc.coded.size(), raw.data(), raw.size(), options.zstd_level)
                               : ZSTD_compress(sc.coded.data(), sc.coded.size(), raw.data(), raw.size(), options.zstd_level);
    if (!ZSTD_isError(n)) {
      sc.coded.resize(n);
      mode = kZstd;
    }
  }
  if (mode == kConstant) {
    w.u8(kConstant);
    w.u8(constant);
    return;
  }
  if (mode == kStored || sc.coded.size() + 4 >= raw.size()) {
    w.u8(kStored);
    w.bytes(raw);
    return;
  }
  w.u8(mode);
  w.varint(sc.coded.size());
  w.bytes(sc.coded);
}

std::string get_block(ByteReader& r, std::span<std::uint8_t> out, std::span<const std::uint8_t> base,
                      const std::uint8_t* map, int n_ctx) {
  if (n_ctx < 1 || n_ctx > kMaxContexts) return "internal: bad context count";
  if (!base.empty() && base.size() != out.size()) return "internal: context count differs from the block size";
  {  // every context the decoder can form must have a table
    int top = 0;
    for (std::uint8_t b : base) top = std::max<int>(top, b);
    if (map) top += *std::max_element(map, map + 256);
    if (top >= n_ctx) return "internal: context out of range";
  }
  std::uint8_t mode;
  if (!r.u8(mode)) return "truncated block header";
  if (mode == kStored) {
    std::span<const std::uint8_t> b;
    if (!r.bytes(out.size(), b)) return "stored block is truncated";
    std::copy(b.begin(), b.end(), out.begin());
    return "";
  }
  if (mode == kConstant) {
    std::uint8_t v;
    if (!r.u8(v)) return "truncated constant block";
    std::fill(out.begin(), out.end(), v);
    return "";
  }
  if (mode != kRans && mode != kZstd) return "unknown block mode " + std::to_string(mode);
  std::uint64_t size;
  if (!r.varint(size)) return "truncated block size";
  std::span<const std::uint8_t> coded;
  if (size > r.remaining() || !r.bytes(static_cast<std::size_t>(size), coded))
    return "block of " + std::to_string(size) + " bytes exceeds the " + std::to_string(r.remaining()) + " left";
  if (mode == kRans) return rans_decode(coded, out, base, map, n_ctx);
  const unsigned long long content = ZSTD_getFrameContentSize(coded.data(), coded.size());
  if (content == ZSTD_CONTENTSIZE_ERROR || content == ZSTD_CONTENTSIZE_UNKNOWN) return "bad zstd frame header";
  if (content != out.size())
    return "zstd frame holds " + std::to_string(content) + " bytes, expected " + std::to_string(out.size());
  ZSTD_DCtx* const dctx = zstd_dctx();
  const std::size_t n = dctx ? ZSTD_decompressDCtx(dctx, out.data(), out.size(), coded.data(), coded.size())
                             : ZSTD_decompress(out.data(), out.size(), coded.data(), coded.size());
  if (ZSTD_isError(n)) return std::string("zstd: ") + ZSTD_getErrorName(n);
  if (n != out.size()) return "zstd frame decoded to the wrong size";
  return "";
}

}  // namespace fovea::codec::detail
