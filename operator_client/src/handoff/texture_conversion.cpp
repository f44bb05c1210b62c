#include "fovea/client/handoff/texture_conversion.hpp"

#include <algorithm>
#include <cstring>

#include "fovea/common/frames.hpp"

namespace fovea::client::handoff {

float splat_size_cm(float voxel_size_m, float min_splat_size_cm) {
  return std::max(voxel_size_m * static_cast<float>(frames::kCentimetresPerMetre), min_splat_size_cm);
}

ConversionResult convert_to_textures(std::span<const RegionView> regions, float min_splat_size_cm,
                                     std::size_t capacity_texels, float* positions, std::uint8_t* colors) {
  ConversionResult res;
  // Eq. 3 for points: ᵁp = B·ᴼp, B the change of basis scaled from metres to centimetres.
  const Eigen::Matrix3f B = (frames::basis_U_from_O() * frames::kCentimetresPerMetre).cast<float>();
  const float b00 = B(0, 0), b01 = B(0, 1), b02 = B(0, 2);
  const float b10 = B(1, 0), b11 = B(1, 1), b12 = B(1, 2);
  const float b20 = B(2, 0), b21 = B(2, 1), b22 = B(2, 2);
  std::size_t t = 0;
  res.region_count = static_cast<std::uint32_t>(std::min(regions.size(), kMaxRegions));
  for (std::size_t k = 0; k < regions.size(); ++k) {
    const RegionView& r = regions[k];
    if (k >= kMaxRegions) {
      res.dropped += static_cast<std::uint32_t>(r.count);
      continue;
    }
    const std::size_t n = std::min(r.count, capacity_texels - t);
    const float w = splat_size_cm(r.voxel_size_m, min_splat_size_cm);
    res.region_first[k] = static_cast<std::uint32_t>(t);
    res.region_points[k] = static_cast<std::uint32_t>(n);
    res.region_splat_cm[k] = w;
    res.dropped += static_cast<std::uint32_t>(r.count - n);
    float* __restrict pos = positions + 4 * t;
    std::uint8_t* __restrict col = colors + 4 * t;
    const Point* __restrict src = r.points;
    const auto region_byte = static_cast<std::uint8_t>(k);
    for (std::size_t i = 0; i < n; ++i) {
      const float x = src[i].x, y = src[i].y, z = src[i].z;
      pos[4 * i + 0] = b00 * x + b01 * y + b02 * z;
      pos[4 * i + 1] = b10 * x + b11 * y + b12 * z;
      pos[4 * i + 2] = b20 * x + b21 * y + b22 * z;
      pos[4 * i + 3] = w;
      col[4 * i + 0] = src[i].r;
      col[4 * i + 1] = src[i].g;
      col[4 * i + 2] = src[i].b;
      col[4 * i + 3] = region_byte;
    }
    t += n;
  }
  res.written = static_cast<std::uint32_t>(t);
  return res;
}

void clear_texels(float* positions, std::uint8_t* colors, std::size_t begin, std::size_t end) {
  if (end <= begin) return;
  std::memset(positions + 4 * begin, 0, (end - begin) * 4 * sizeof(float));
  std::memset(colors + 4 * begin, 0, (end - begin) * 4);
}

}  // namespace fovea::client::handoff
