// The `fovea` decoder's octree loops in each of their forms (octree_kernels.hpp).
#include "octree_kernels.hpp"

#include <bit>
#include <cstring>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "fovea_format.hpp"

namespace fovea::codec::detail {

ChildTable::ChildTable() {
  for (unsigned o = 0; o < 256; ++o) {
    count[o] = 0;
    for (unsigned c = 0; c < 8; ++c) bits[o][c] = 0;
    for (unsigned c = 0; c < 8; ++c)
      if (o >> c & 1)
        bits[o][count[o]++] = std::uint64_t{c & 1} | std::uint64_t{(c >> 1) & 1} << 21 | std::uint64_t{c >> 2} << 42;
  }
}

const ChildTable& child_table() {
  static const ChildTable t;
  return t;
}

namespace {

/// Eight occupancy bytes a step (the popcount of the 64-bit word; a zero byte is one whose
/// (b - 1) & ~b sets its top bit).
[[gnu::always_inline]] inline std::uint64_t count_children_impl(const std::uint8_t* occ, std::size_t n, bool& empty) {
  std::uint64_t total = 0, zero = 0;
  std::size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    std::uint64_t v;
    std::memcpy(&v, occ + i, 8);
    total += static_cast<std::uint64_t>(std::popcount(v));
    zero |= (v - 0x0101010101010101ull) & ~v & 0x8080808080808080ull;
  }
  empty = zero != 0;
  // The tail's popcounts from the format's table (std::popcount without the popcnt instruction is
  // a libgcc call).
  const std::uint8_t* popcount = fovea_format::maps().popcount;
  for (; i < n; ++i) {
    empty |= occ[i] == 0;
    total += popcount[occ[i]];
  }
  return total;
}

}  // namespace

std::uint64_t count_children_portable(const std::uint8_t* occ, std::size_t n, bool& empty) {
  return count_children_impl(occ, n, empty);
}

void expand_portable(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
                     const ChildTable& ct) {
  for (std::size_t i = 0; i < n_nodes; ++i) {
    const std::uint64_t base = nodes[i] << 1;
    const std::uint8_t o = occ[i];
    const std::uint64_t* bits = ct.bits[o];
    for (unsigned k = 0; k < 8; ++k) nx[k] = base | bits[k];
    nx += ct.count[o];
  }
}

#if defined(__x86_64__)
bool have_avx2() {
  static const bool v = __builtin_cpu_supports("avx2");
  return v;
}
bool have_popcnt() {
  static const bool v = __builtin_cpu_supports("popcnt");
  return v;
}

// popcnt in one instruction.
[[gnu::target("popcnt")]] std::uint64_t count_children_popcnt(const std::uint8_t* occ, std::size_t n, bool& empty) {
  return count_children_impl(occ, n, empty);
}

[[gnu::target("avx2")]] void expand_avx2(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes,
                                         std::uint64_t* nx, const ChildTable& ct) {
  for (std::size_t i = 0; i < n_nodes; ++i) {
    const __m256i base = _mm256_set1_epi64x(static_cast<long long>(nodes[i] << 1));
    const std::uint8_t o = occ[i];
    const auto* bits = reinterpret_cast<const __m256i*>(ct.bits[o]);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(nx), _mm256_or_si256(base, _mm256_load_si256(bits)));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(nx + 4), _mm256_or_si256(base, _mm256_load_si256(bits + 1)));
    nx += ct.count[o];
  }
}

void expand_sse2(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
                 const ChildTable& ct) {
  for (std::size_t i = 0; i < n_nodes; ++i) {
    const __m128i base = _mm_set1_epi64x(static_cast<long long>(nodes[i] << 1));
    const std::uint8_t o = occ[i];
    const auto* bits = reinterpret_cast<const __m128i*>(ct.bits[o]);
    for (int k = 0; k < 4; ++k)
      _mm_storeu_si128(reinterpret_cast<__m128i*>(nx + 2 * k), _mm_or_si128(base, _mm_load_si128(bits + k)));
    nx += ct.count[o];
  }
}
#endif

std::uint64_t count_children(const std::uint8_t* occ, std::size_t n, bool& empty) {
#if defined(__x86_64__)
  if (have_popcnt()) return count_children_popcnt(occ, n, empty);
#endif
  return count_children_impl(occ, n, empty);
}

void expand(const std::uint64_t* nodes, const std::uint8_t* occ, std::size_t n_nodes, std::uint64_t* nx,
            const ChildTable& ct) {
#if defined(__x86_64__)
  if (have_avx2()) return expand_avx2(nodes, occ, n_nodes, nx, ct);
  return expand_sse2(nodes, occ, n_nodes, nx, ct);
#else
  expand_portable(nodes, occ, n_nodes, nx, ct);
#endif
}

}  // namespace fovea::codec::detail
