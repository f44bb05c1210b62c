#pragma once
// 64-bit FNV-1a, the digest the codec's golden tests pin and the benchmarks print to compare builds.
// Its offset basis is the one the golden digests were pinned with, 1469598103934665603: a digit
// short of FNV's 14695981039346656037, which changes the values, not the hash's use here.
#include <cstdint>
#include <span>

namespace fovea::test {

constexpr std::uint64_t kFnv1aBasis = 1469598103934665603ull;

/// FNV-1a of `bytes`, continuing from `h` (kFnv1aBasis to start), so several pieces hash as one.
inline std::uint64_t fnv1a(std::span<const std::uint8_t> bytes, std::uint64_t h = kFnv1aBasis) {
  for (const std::uint8_t b : bytes) h = (h ^ b) * 1099511628211ull;
  return h;
}

}  // namespace fovea::test
