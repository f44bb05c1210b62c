#pragma once
// Stable LSD radix sort by a bit range of a 64-bit key, split into contiguous shares that run as
// the tasks of a caller's ParallelFor (the `fovea` encoder sorts its Morton keys with it).
//
// Owns: 11-bit digits, at most kRadixMaxPasses passes (66 key bits), the histogram layout
// hist[(share · kRadixMaxPasses + pass) · kRadixBuckets + digit], and the rule that a pass in
// which every key has the same digit is skipped (the order stays).
// Each pass: the shares' digit counts (pass 0's may come from the caller, who can count while it
// builds the keys), then every share scatters its items [n·t/shares, n·(t+1)/shares) of the current
// order to the offsets of its digits — all smaller digits, then the same digit of earlier shares —
// so the result is the stable order whatever the share count and however the tasks are scheduled.
// Thread-safety: one sort uses its vectors and histograms alone; the tasks of a pass write
// disjoint outputs and never wait for each other.
#include <algorithm>
#include <cstdint>
#include <vector>

#include "fovea/common/parallel.hpp"

namespace fovea::codec::detail {

inline constexpr int kRadixDigitBits = 11, kRadixBuckets = 1 << kRadixDigitBits, kRadixMaxPasses = 6;

inline int radix_passes(int lo, int hi) { return hi > lo ? (hi - lo + kRadixDigitBits - 1) / kRadixDigitBits : 0; }

/// Entries of a histogram array for `shares` shares (zero them before radix_count()).
inline std::size_t radix_hist_size(unsigned shares) { return std::size_t(shares) * kRadixMaxPasses * kRadixBuckets; }

/// One read of each key for all passes' counts (kPasses known at compile time: unrolled).
template <int kPasses, class Digits>
void radix_count_fused(Digits digits_of, std::size_t i0, std::size_t i1, int bits, std::uint32_t* h,
                       std::uint32_t* h2) {
  std::uint64_t mask[kPasses];
  for (int p = 0; p < kPasses; ++p)
    mask[p] = (std::uint64_t{1} << std::min(kRadixDigitBits, bits - p * kRadixDigitBits)) - 1;
  std::size_t i = i0;
  for (; i + 2 <= i1; i += 2) {
    const std::uint64_t d0 = digits_of(i), d1 = digits_of(i + 1);
    for (int p = 0; p < kPasses; ++p) {
      ++h[p * kRadixBuckets + ((d0 >> (p * kRadixDigitBits)) & mask[p])];
      ++h2[p * kRadixBuckets + ((d1 >> (p * kRadixDigitBits)) & mask[p])];
    }
  }
  if (i < i1) {
    const std::uint64_t d0 = digits_of(i);
    for (int p = 0; p < kPasses; ++p) ++h[p * kRadixBuckets + ((d0 >> (p * kRadixDigitBits)) & mask[p])];
  }
  for (int k = 0; k < kPasses * kRadixBuckets; ++k) h[k] += h2[k], h2[k] = 0;
}

/// Adds the digit counts of passes [0, passes) of digits_of(i) for i in [i0, i1) to h (one share's
/// kRadixMaxPasses × kRadixBuckets block); digits_of(i) is the key already shifted right by lo.
/// h2 is a zeroed scratch block of the same size: neighbouring keys often share digits, and two
/// histograms, alternating, halve the chains of increments of one counter. Every key is read once
/// for all the passes.
template <class Digits>
void radix_count(Digits digits_of, std::size_t i0, std::size_t i1, int passes, int bits, std::uint32_t* h,
                 std::uint32_t* h2) {
  switch (passes) {
    case 0: return;
    case 1: return radix_count_fused<1>(digits_of, i0, i1, bits, h, h2);
    case 2: return radix_count_fused<2>(digits_of, i0, i1, bits, h, h2);
    case 3: return radix_count_fused<3>(digits_of, i0, i1, bits, h, h2);
    case 4: return radix_count_fused<4>(digits_of, i0, i1, bits, h, h2);
    case 5: return radix_count_fused<5>(digits_of, i0, i1, bits, h, h2);
    default: return radix_count_fused<kRadixMaxPasses>(digits_of, i0, i1, bits, h, h2);
  }
}

/// Sorts items stably by bits [lo, hi) of key(item) (hi - lo <= 66), on `shares` tasks of
/// `parallel`; tmp is scratch of items.size() elements. `hist` (2 · radix_hist_size(shares)
/// entries: the second half is scratch, as radix_count's h2) holds on entry, for every share, the
/// counts of pass 0 over its share of the input order (of every pass when shares == 1), as
/// radix_count() leaves them. The sorted items end up in `items`.
template <class T, class Key>
void radix_sort_counted(std::vector<T>& items, std::vector<T>& tmp, std::uint32_t* hist, unsigned shares, int lo,
                        int hi, Key key, const ParallelFor& parallel) {
  const std::size_t n = items.size();
  const int passes = radix_passes(lo, hi);
  auto H = [&](unsigned share, int p) { return hist + (std::size_t(share) * kRadixMaxPasses + p) * kRadixBuckets; };
  bool swapped = false;
  for (int p = 0; p < passes; ++p) {
    const int shift = lo + p * kRadixDigitBits;
    const std::uint64_t mask = (std::uint64_t{1} << std::min(kRadixDigitBits, hi - shift)) - 1;
    const std::vector<T>& src = swapped ? tmp : items;
    std::vector<T>& dst = swapped ? items : tmp;
    if (shares > 1 && p > 0)  // the shares hold other items than when pass 0 was counted
      parallel(shares, [&](std::size_t t) {
        // Two alternating copies (the second in the share's scratch half, as radix_count's h2).
        std::uint32_t* h = H(static_cast<unsigned>(t), p);
        std::uint32_t* h2 = H(static_cast<unsigned>(shares + t), p);
        std::fill(h, h + kRadixBuckets, 0u);
        std::fill(h2, h2 + kRadixBuckets, 0u);
        const T* in = src.data();
        const std::uint64_t m = mask;
        const int sh = shift;
        std::size_t i = n * t / shares;
        const std::size_t i1 = n * (t + 1) / shares;
        for (; i + 2 <= i1; i += 2) ++h[(key(in[i]) >> sh) & m], ++h2[(key(in[i + 1]) >> sh) & m];
        if (i < i1) ++h[(key(in[i]) >> sh) & m];
        for (int d = 0; d < kRadixBuckets; ++d) h[d] += h2[d];
      });
    bool trivial = false;
    for (int d = 0; d < kRadixBuckets && !trivial; ++d) {
      std::size_t total = 0;
      for (unsigned s = 0; s < shares; ++s) total += H(s, p)[d];
      trivial = total == n;
    }
    if (trivial) continue;  // every key has the same digit: the order stays
    parallel(shares, [&](std::size_t share) {
      const auto t = static_cast<unsigned>(share);
      std::uint32_t offs[kRadixBuckets];
      std::uint32_t sum = 0;
      for (int d = 0; d < kRadixBuckets; ++d) {
        std::uint32_t total = 0, before = 0;
        for (unsigned s = 0; s < shares; ++s) {
          if (s == t) before = total;
          total += H(s, p)[d];
        }
        offs[d] = sum + before;
        sum += total;
      }
      // Four items at a time, their offsets read before any is written back: equal digits among
      // them are resolved by counting (runs of one digit are common once the order is partly
      // sorted) instead of waiting for the previous item's store of the same counter.
      const T* in = src.data();
      T* out = dst.data();
      const std::uint64_t m = mask;
      const int sh = shift;
      std::size_t i = n * t / shares;
      const std::size_t i1 = n * (t + 1) / shares;
      for (; i + 4 <= i1; i += 4) {
        const T a = in[i], b = in[i + 1], c = in[i + 2], d = in[i + 3];
        auto digit = [&](const T& it) { return static_cast<std::uint32_t>((key(it) >> sh) & m); };
        const std::uint32_t da = digit(a), db = digit(b), dc = digit(c), dd = digit(d);
        const std::uint32_t pa = offs[da];
        const std::uint32_t pb = offs[db] + (db == da);
        const std::uint32_t pc = offs[dc] + (dc == da) + (dc == db);
        const std::uint32_t pd = offs[dd] + (dd == da) + (dd == db) + (dd == dc);
        offs[da] = pa + 1;
        offs[db] = pb + 1;
        offs[dc] = pc + 1;
        offs[dd] = pd + 1;
        out[pa] = a;
        out[pb] = b;
        out[pc] = c;
        out[pd] = d;
      }
      for (; i < i1; ++i) out[offs[(key(in[i]) >> sh) & m]++] = in[i];
    });
    swapped = !swapped;
  }
  if (swapped) items.swap(tmp);
}

/// The same, counting pass 0 (every pass when alone) itself. hist is resized as needed.
template <class T, class Key>
void radix_sort(std::vector<T>& items, std::vector<T>& tmp, std::vector<std::uint32_t>& hist, unsigned shares, int lo,
                int hi, Key key, const ParallelFor& parallel) {
  const std::size_t n = items.size();
  shares = std::max(1u, shares);
  tmp.resize(n);
  hist.assign(2 * radix_hist_size(shares), 0);
  const int passes = shares == 1 ? radix_passes(lo, hi) : std::min(1, radix_passes(lo, hi));
  parallel(shares, [&](std::size_t t) {
    std::uint32_t* h = hist.data() + t * kRadixMaxPasses * kRadixBuckets;
    std::uint32_t* h2 = hist.data() + (shares + t) * kRadixMaxPasses * kRadixBuckets;
    radix_count([&](std::size_t i) { return key(items[i]) >> lo; }, n * t / shares, n * (t + 1) / shares, passes,
                hi - lo, h, h2);
  });
  radix_sort_counted(items, tmp, hist.data(), shares, lo, hi, key, parallel);
}

}  // namespace fovea::codec::detail
