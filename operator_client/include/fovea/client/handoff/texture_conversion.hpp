#pragma once
// Conversion of a frame's decoded regions into the handoff textures (fovea_handoff.h): positions
// as RGBA32F (x, y, z in Unreal's frame U, centimetres, by Eq. 3; w = splat size in cm) and
// colours as RGBA8 (r, g, b sRGB; a = region index). Pure functions; thread-safe.
#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "fovea/client/handoff/fovea_handoff.h"
#include "fovea/common/point.hpp"

namespace fovea::client::handoff {

inline constexpr std::size_t kMaxRegions = FOVEA_HANDOFF_MAX_REGIONS;

/// One region of a frame as the conversion sees it: points in the map frame O (metres).
struct RegionView {
  const Point* points = nullptr;
  std::size_t count = 0;
  float voxel_size_m = 0;  ///< 0 = not sampled
};

struct ConversionResult {
  std::uint32_t written = 0;  ///< texels written with points
  std::uint32_t dropped = 0;  ///< points beyond the capacity (outermost regions lose them first)
  std::uint32_t region_count = 0;
  std::array<std::uint32_t, kMaxRegions> region_points{};  ///< written per region
  std::array<std::uint32_t, kMaxRegions> region_first{};   ///< first texel per region
  std::array<float, kMaxRegions> region_splat_cm{};
};

/// Splat size of a region in centimetres: its voxel edge, at least min_splat_size_cm.
float splat_size_cm(float voxel_size_m, float min_splat_size_cm);

/// Writes regions[0], regions[1], ... one after the other into the first `capacity_texels` texels
/// of `positions_rgba32f` (4 floats per texel) and `colors_rgba8` (4 bytes per texel). Regions
/// beyond kMaxRegions count as dropped. Does not touch texels after the last point.
ConversionResult convert_to_textures(std::span<const RegionView> regions, float min_splat_size_cm,
                                     std::size_t capacity_texels, float* positions_rgba32f, std::uint8_t* colors_rgba8);

/// Zeroes texels [begin, end) of both textures (w = 0: nothing drawn there).
void clear_texels(float* positions_rgba32f, std::uint8_t* colors_rgba8, std::size_t begin, std::size_t end);

}  // namespace fovea::client::handoff
