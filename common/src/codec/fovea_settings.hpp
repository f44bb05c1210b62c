#pragma once
// Settings of the `fovea` codec: the parsed form of a profile's `codec: fovea:k=v,...` (keys and
// ranges below and in README's codec table), their canonical text (Codec::settings()) and the
// thread count they ask for.
// Owns: defaults and validation of every setting. Units: metres (step_m), bits (colour), points
// (chunk_points). Thread-safety: plain values; the functions are reentrant.
#include <cstdint>
#include <string>

#include "codec_internal.hpp"
#include "entropy.hpp"

namespace fovea::codec::detail {

struct FoveaSettings {
  double step_m = 0.001;
  double voxel_divisor = 8;
  int color_bits = 8;
  int sampled_color_bits = 0;  ///< colour bits of sampled regions (voxel_size_m > 0); 0: color_bits
  bool merge = false;
  int merge_refine_bits = 0;  ///< merged points at their centroid on a grid of step / 2^bits
  EntropyOptions entropy;
  unsigned threads = 0;  ///< 0: one per hardware thread
  std::uint32_t chunk_points = 1u << 17;
};

/// Parses `fovea`'s settings; throws InputError naming `where` and the setting for a bad one.
FoveaSettings parse_fovea_settings(const Params& params, const std::string& where);

/// "step_m=0.001,voxel_divisor=8,...": every effective setting.
std::string describe(const FoveaSettings& s);
/// The settings that shape an unsampled region's bytes (Codec::unsampled_settings()).
std::string describe_unsampled(const FoveaSettings& s);

/// The task count a setting of `threads` asks for (0: one per hardware thread).
unsigned resolve_threads(unsigned requested);

}  // namespace fovea::codec::detail
