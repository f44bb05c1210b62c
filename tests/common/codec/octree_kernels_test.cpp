// The `fovea` decoder's octree loops (common/src/codec/octree_kernels.hpp) in every form this CPU
// can run, against a one-child-at-a-time reference, on random occupancy bytes: the dispatchers pick
// the widest form once, so without this the SSE2 and portable forms would run on no test here.
#include <gtest/gtest.h>

#include <bit>
#include <random>
#include <string>
#include <vector>

#include "codec/octree_kernels.hpp"

namespace fovea::codec::detail {
namespace {

using CountFn = std::uint64_t (*)(const std::uint8_t*, std::size_t, bool&);
using ExpandFn = void (*)(const std::uint64_t*, const std::uint8_t*, std::size_t, std::uint64_t*, const ChildTable&);

struct Forms {
  std::vector<std::pair<std::string, CountFn>> count{{"portable", count_children_portable}, {"dispatch", count_children}};
  std::vector<std::pair<std::string, ExpandFn>> expand{{"portable", expand_portable}, {"dispatch", detail::expand}};
  Forms() {
#if defined(__x86_64__)
    if (have_popcnt()) count.emplace_back("popcnt", count_children_popcnt);
    expand.emplace_back("sse2", expand_sse2);
    if (have_avx2()) expand.emplace_back("avx2", expand_avx2);
#endif
  }
};

/// Random packed node coordinates at a depth below 21 (so a shift by one stays in its field).
std::vector<std::uint64_t> random_nodes(std::mt19937_64& rng, std::size_t n) {
  std::vector<std::uint64_t> v(n);
  for (auto& x : v)
    x = (rng() & 0xFFFFF) | (rng() & 0xFFFFF) << 21 | (rng() & 0xFFFFF) << 42;
  return v;
}

TEST(OctreeKernels, ChildTableListsTheOccupiedChildrenInIndexOrder) {
  const ChildTable& ct = child_table();
  for (unsigned o = 0; o < 256; ++o) {
    ASSERT_EQ(ct.count[o], std::popcount(o)) << o;
    unsigned k = 0;
    for (unsigned c = 0; c < 8; ++c)
      if (o >> c & 1) {
        const std::uint64_t b = ct.bits[o][k++];
        EXPECT_EQ(b & kFieldMask, c & 1) << o;
        EXPECT_EQ(b >> 21 & kFieldMask, (c >> 1) & 1) << o;
        EXPECT_EQ(b >> 42, c >> 2) << o;
      }
    for (; k < 8; ++k) EXPECT_EQ(ct.bits[o][k], 0u) << "slot past the children of " << o;
  }
}

TEST(OctreeKernels, EveryCountFormSumsTheChildrenAndFindsAnEmptyNode) {
  std::mt19937_64 rng(7);
  const Forms forms;
  for (std::size_t n : {0u, 1u, 7u, 8u, 9u, 63u, 64u, 1000u, 4099u}) {
    for (int with_empty = 0; with_empty < 2; ++with_empty) {
      std::vector<std::uint8_t> occ(n);
      for (auto& b : occ) b = static_cast<std::uint8_t>(1 + rng() % 255);
      if (with_empty && n > 0) occ[rng() % n] = 0;
      std::uint64_t want = 0;
      for (std::uint8_t b : occ) want += static_cast<std::uint64_t>(std::popcount(static_cast<unsigned>(b)));
      for (const auto& [name, f] : forms.count) {
        bool empty = !with_empty;  // the form must set it either way
        EXPECT_EQ(f(occ.data(), n, empty), want) << name << " n=" << n;
        EXPECT_EQ(empty, with_empty && n > 0) << name << " n=" << n;
      }
    }
  }
}

TEST(OctreeKernels, EveryExpandFormWritesEachNodesChildrenInOrder) {
  std::mt19937_64 rng(11);
  const Forms forms;
  const ChildTable& ct = child_table();
  for (std::size_t n : {1u, 2u, 5u, 8u, 333u, 2048u}) {
    const std::vector<std::uint64_t> nodes = random_nodes(rng, n);
    std::vector<std::uint8_t> occ(n);
    for (auto& b : occ) b = static_cast<std::uint8_t>(1 + rng() % 255);
    occ[0] = 0xFF;  // a full node and a single child among the random ones
    if (n > 1) occ[n - 1] = 0x80;
    std::vector<std::uint64_t> want;
    for (std::size_t i = 0; i < n; ++i)
      for (unsigned c = 0; c < 8; ++c)
        if (occ[i] >> c & 1)
          want.push_back((nodes[i] << 1) | std::uint64_t{c & 1} | std::uint64_t{(c >> 1) & 1} << 21 |
                         std::uint64_t{c >> 2} << 42);
    for (const auto& [name, f] : forms.expand) {
      std::vector<std::uint64_t> got(want.size() + 8, 0xDEADBEEFull);
      f(nodes.data(), occ.data(), n, got.data(), ct);
      got.resize(want.size());
      EXPECT_EQ(got, want) << name << " n=" << n;
    }
  }
}

}  // namespace
}  // namespace fovea::codec::detail
