// The radix sort under the `fovea` encoder (common/src/codec/radix_sort.hpp), on its own: against
// std::stable_sort for every share count, serial and on a pool, on keys whose digits are all equal
// in some passes (skipped), on a sub-range of key bits, on the widest range, and with the caller
// counting pass 0 itself as the encoder does.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <vector>

#include "codec/radix_sort.hpp"

namespace fovea::codec::detail {
namespace {

struct Item {
  std::uint64_t key;
  std::uint32_t index;  ///< input position: checks stability
  bool operator==(const Item&) const = default;
};

std::uint64_t bits(std::uint64_t k, int lo, int hi) {
  return hi - lo >= 64 ? k >> lo : (k >> lo) & ((std::uint64_t{1} << (hi - lo)) - 1);
}

std::vector<Item> reference(std::vector<Item> v, int lo, int hi) {
  std::stable_sort(v.begin(), v.end(), [&](const Item& a, const Item& b) { return bits(a.key, lo, hi) < bits(b.key, lo, hi); });
  return v;
}

std::vector<Item> items(std::size_t n, std::uint64_t mask, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::vector<Item> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = {rng() & mask, static_cast<std::uint32_t>(i)};
  return v;
}

TEST(RadixSort, MatchesStableSortForEveryShareCountSerialAndOnAPool) {
  WorkerPool pool(3);
  const ParallelFor executors[] = {serial_for(), pool.executor()};
  // Few distinct keys (many ties: stability matters), and 40 key bits of which 24..35 are 0.
  const std::vector<std::pair<std::uint64_t, const char*>> masks = {{0x3f, "6 bits"}, {0xff000fffffull, "gap"}};
  for (const auto& [mask, what] : masks)
    for (const ParallelFor& parallel : executors)
      for (unsigned shares : {1u, 2u, 3u, 7u}) {
        std::vector<Item> v = items(50'001, mask, shares), tmp;
        const std::vector<Item> want = reference(v, 0, 40);
        std::vector<std::uint32_t> hist;
        radix_sort(v, tmp, hist, shares, 0, 40, [](const Item& it) { return it.key; }, parallel);
        EXPECT_EQ(v, want) << what << ", " << shares << " shares";
      }
}

TEST(RadixSort, SortsOnlyTheGivenBitRange) {
  // Bits below lo and from hi on are ignored: items equal in [lo, hi) keep their input order.
  std::vector<Item> v = items(20'000, ~std::uint64_t{0}, 5), tmp;
  const std::vector<Item> want = reference(v, 24, 24 + 30);
  std::vector<std::uint32_t> hist;
  radix_sort(v, tmp, hist, 2, 24, 24 + 30, [](const Item& it) { return it.key & ((std::uint64_t{1} << 54) - 1); },
             serial_for());
  EXPECT_EQ(v, want);
}

TEST(RadixSort, WidestRangeAndTinyInputs) {
  std::vector<std::uint32_t> hist;
  for (std::size_t n : {0u, 1u, 2u, 3u, 1000u}) {
    std::vector<Item> v = items(n, ~std::uint64_t{0}, 9), tmp;
    const std::vector<Item> want = reference(v, 0, 64);
    radix_sort(v, tmp, hist, n > 2 ? 3 : 1, 0, 64, [](const Item& it) { return it.key; }, serial_for());
    EXPECT_EQ(v, want) << n << " items";
  }
}

TEST(RadixSort, AllKeysEqualLeavesTheOrder) {
  std::vector<Item> v(4097), tmp;
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = {0xabcdef, static_cast<std::uint32_t>(i)};
  const std::vector<Item> want = v;
  std::vector<std::uint32_t> hist;
  radix_sort(v, tmp, hist, 4, 0, 33, [](const Item& it) { return it.key; }, serial_for());
  EXPECT_EQ(v, want);
}

TEST(RadixSort, CallerCountedHistogramsAsTheEncoderDoes) {
  // 64-bit keys sorted by bits [24, 63): the caller fills pass 0 of each share (all passes alone).
  for (unsigned shares : {1u, 4u}) {
    std::mt19937_64 rng(shares);
    std::vector<std::uint64_t> keys(30'000), tmp(keys.size());
    for (auto& k : keys) k = rng() >> 1;
    std::vector<std::uint64_t> want = keys;
    std::stable_sort(want.begin(), want.end(), [](std::uint64_t a, std::uint64_t b) { return a >> 24 < b >> 24; });
    const int lo = 24, hi = 63, passes = shares == 1 ? radix_passes(lo, hi) : 1;
    std::vector<std::uint32_t> hist(2 * radix_hist_size(shares), 0);
    const std::size_t n = keys.size();
    for (unsigned t = 0; t < shares; ++t)
      radix_count([&](std::size_t i) { return keys[i] >> lo; }, n * t / shares, n * (t + 1) / shares, passes, hi - lo,
                  hist.data() + t * kRadixMaxPasses * kRadixBuckets,
                  hist.data() + (shares + t) * kRadixMaxPasses * kRadixBuckets);
    radix_sort_counted(keys, tmp, hist.data(), shares, lo, hi, [](std::uint64_t k) { return k; }, serial_for());
    EXPECT_EQ(keys, want) << shares << " shares";
  }
}

}  // namespace
}  // namespace fovea::codec::detail
