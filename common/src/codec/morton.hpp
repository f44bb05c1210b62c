#pragma once
// 3-D Morton (Z-order) codes of up to 21 bits an axis (the radix sort is in radix_sort.hpp).
// Bit 3k of a code is bit k of x, 3k+1 of y, 3k+2 of z, so the child index of an octree node at
// any level is (x & 1) | (y & 1) << 1 | (z & 1) << 2 of the coordinates at that level.
#include <cstdint>
#if defined(__x86_64__)
#include <cpuid.h>
#include <immintrin.h>
#endif

namespace fovea::codec::detail {

inline std::uint64_t morton_spread(std::uint32_t v) {
  std::uint64_t x = v & 0x1fffff;
  x = (x | x << 32) & 0x1f00000000ffffull;
  x = (x | x << 16) & 0x1f0000ff0000ffull;
  x = (x | x << 8) & 0x100f00f00f00f00full;
  x = (x | x << 4) & 0x10c30c30c30c30c3ull;
  x = (x | x << 2) & 0x1249249249249249ull;
  return x;
}

inline std::uint32_t morton_compact(std::uint64_t x) {
  x &= 0x1249249249249249ull;
  x = (x ^ (x >> 2)) & 0x10c30c30c30c30c3ull;
  x = (x ^ (x >> 4)) & 0x100f00f00f00f00full;
  x = (x ^ (x >> 8)) & 0x1f0000ff0000ffull;
  x = (x ^ (x >> 16)) & 0x1f00000000ffffull;
  x = (x ^ (x >> 32)) & 0x1fffffull;
  return static_cast<std::uint32_t>(x);
}

inline std::uint64_t morton_encode(std::uint32_t x, std::uint32_t y, std::uint32_t z) {
  return morton_spread(x) | morton_spread(y) << 1 | morton_spread(z) << 2;
}

/// The same through a 256-entry table of spread bytes (fewer instructions than the magic bits).
struct MortonTable {
  std::uint32_t spread[256];
  MortonTable() {
    for (std::uint32_t b = 0; b < 256; ++b) spread[b] = static_cast<std::uint32_t>(morton_spread(b));
  }
  std::uint64_t axis(std::uint32_t v) const {
    return std::uint64_t{spread[v & 0xff]} | std::uint64_t{spread[(v >> 8) & 0xff]} << 24 |
           std::uint64_t{spread[(v >> 16) & 0x1f]} << 48;
  }
  std::uint64_t encode(std::uint32_t x, std::uint32_t y, std::uint32_t z) const {
    return axis(x) | axis(y) << 1 | axis(z) << 2;
  }
};

#if defined(__x86_64__)
/// The same with BMI2's pdep (three instructions); only where pdep_is_fast().
struct PdepMorton {
  [[gnu::target("bmi2")]] std::uint64_t operator()(std::uint32_t x, std::uint32_t y, std::uint32_t z) const {
    return _pdep_u64(x, 0x1249249249249249ull) | _pdep_u64(y, 0x2492492492492492ull) |
           _pdep_u64(z, 0x4924924924924924ull);
  }
};
#endif

/// Whether the CPU has BMI2 and runs pdep in hardware: Intel, and AMD from Zen 3 (family 19h) on;
/// Zen 1 and 2 microcode it at tens of cycles, slower than the table.
inline bool pdep_is_fast() {
#if defined(__x86_64__)
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("bmi2")) return false;
  unsigned a = 0, b = 0, c = 0, d = 0;
  if (!__get_cpuid(0, &a, &b, &c, &d)) return false;
  if (b == 0x756e6547) return true;  // "GenuineIntel"
  if (b != 0x68747541) return false;  // not "AuthenticAMD"
  if (!__get_cpuid(1, &a, &b, &c, &d)) return false;
  unsigned family = (a >> 8) & 0xf;
  if (family == 0xf) family += (a >> 20) & 0xff;
  return family >= 0x19;
#else
  return false;
#endif
}

}  // namespace fovea::codec::detail
