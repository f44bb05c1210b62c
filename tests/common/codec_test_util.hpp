#pragma once
// Helpers shared by the codec tests: synthetic clouds, a nearest-point distance check for codecs
// that reorder points, and re-sealing an envelope after tampering with its payload (to reach the
// payload decoder past the checksum, as a hostile sender could).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include "fovea/common/bytes.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/point.hpp"

namespace fovea::codec::test {

/// n points uniform in [-2, 2] x [-2, 2] x [1, 5] m with random colours.
inline Cloud random_cloud(std::size_t n, unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-2, 2);
  std::uniform_int_distribution<int> c(0, 255);
  Cloud out(n);
  for (auto& p : out)
    p = {u(rng), u(rng), u(rng) + 3, std::uint8_t(c(rng)), std::uint8_t(c(rng)), std::uint8_t(c(rng))};
  return out;
}

/// Largest distance from a point of `from` to its nearest point of `to`, searched within `cell`
/// (a point with nothing within `cell` gives +inf). A sorted grid; for large clouds an evenly spread
/// sample of about 50,000 points of `from` is checked.
inline double max_nearest_distance(const Cloud& from, const Cloud& to, double cell) {
  auto cell_of = [cell](float v) { return static_cast<std::int64_t>(std::floor(v / cell)) + (1 << 20); };
  auto pack = [](std::int64_t x, std::int64_t y, std::int64_t z) {
    return static_cast<std::uint64_t>(x & 0x1fffff) << 42 | static_cast<std::uint64_t>(y & 0x1fffff) << 21 |
           static_cast<std::uint64_t>(z & 0x1fffff);
  };
  std::vector<std::pair<std::uint64_t, std::uint32_t>> grid(to.size());
  for (std::size_t i = 0; i < to.size(); ++i)
    grid[i] = {pack(cell_of(to[i].x), cell_of(to[i].y), cell_of(to[i].z)), static_cast<std::uint32_t>(i)};
  std::sort(grid.begin(), grid.end());
  double worst = 0;
  const std::size_t stride = std::max<std::size_t>(1, from.size() / 50000);
  for (std::size_t f = 0; f < from.size(); f += stride) {
    const Point& p = from[f];
    const std::int64_t cx = cell_of(p.x), cy = cell_of(p.y), cz = cell_of(p.z);
    double best = std::numeric_limits<double>::infinity();
    for (std::int64_t dx = -1; dx <= 1; ++dx)
      for (std::int64_t dy = -1; dy <= 1; ++dy)
        for (std::int64_t dz = -1; dz <= 1; ++dz) {
          const std::uint64_t k = pack(cx + dx, cy + dy, cz + dz);
          auto it = std::lower_bound(grid.begin(), grid.end(), std::make_pair(k, std::uint32_t{0}));
          for (; it != grid.end() && it->first == k; ++it) {
            const Point& q = to[it->second];
            const double ex = double(q.x) - p.x, ey = double(q.y) - p.y, ez = double(q.z) - p.z;
            best = std::min(best, std::sqrt(ex * ex + ey * ey + ez * ez));
          }
        }
    worst = std::max(worst, best);
  }
  return worst;
}

/// Rewrites the envelope's payload size and checksum after the payload was changed.
inline void reseal(std::vector<std::uint8_t>& bytes) {
  if (bytes.size() < kEnvelopeSize) return;
  const std::uint32_t size = static_cast<std::uint32_t>(bytes.size() - kEnvelopeSize);
  for (int i = 0; i < 4; ++i) bytes[12 + i] = static_cast<std::uint8_t>(size >> (8 * i));
  const std::span<const std::uint8_t> all(bytes);
  const std::uint32_t c = fovea::bytes::crc32(all.subspan(kEnvelopeSize), fovea::bytes::crc32(all.first(16)));
  for (int i = 0; i < 4; ++i) bytes[16 + i] = static_cast<std::uint8_t>(c >> (8 * i));
}

}  // namespace fovea::codec::test
