#pragma once
// The random numbers and the disparity of the synthetic camera's noise model (synth::NoiseModel),
// a row at a time: every hash, Gaussian and the one division per pixel in straight-line code that
// the compiler vectorizes (synthetic_noise.cpp). The decisions (dropouts, range, edges) stay with
// the caller, per pixel, on these numbers.
#include <cstdint>

#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::capture::synth {

/// Approximately N(0, 1): sum of four 16-bit uniforms, centred and scaled (|n| ≤ 2√3).
inline float approx_gauss(std::uint64_t h) {
  const float s = static_cast<float>(static_cast<std::uint32_t>(h & 0xffff)) +
                  static_cast<float>(static_cast<std::uint32_t>((h >> 16) & 0xffff)) +
                  static_cast<float>(static_cast<std::uint32_t>((h >> 32) & 0xffff)) +
                  static_cast<float>(static_cast<std::uint32_t>(h >> 48));
  return (s * (1.0f / 65536.0f) - 2.0f) * 1.7320508f;
}

/// Uniform in [0, 1) from the top 24 bits.
inline float uniform01(std::uint64_t h) {
  return static_cast<float>(static_cast<std::uint32_t>(h >> 40)) * (1.0f / 16777216.0f);
}

/// Per pixel of one row, the noise model's draws.
struct NoiseRow {
  float* colour[3];     ///< colour Gaussians, one per channel
  float* u_grazing;     ///< uniform for the grazing-angle dropout
  float* u_edge;        ///< uniform for the edge dropout
  double* disparity;    ///< b·f/(z + σ(z, θ)·n) rounded to an integer (1/subpixel units)
};

/// Fills `out` for pixels first … first + n − 1 of a frame (frame_key: the frame's hash), from their
/// exact depth z (values ≤ 0 are treated as 1 mm, the caller ignores them) and incidence θ.
void noise_row(const NoiseModel& nm, std::uint64_t frame_key, std::uint64_t first, int n, const float* z,
               const float* theta, const NoiseRow& out);

}  // namespace fovea::server::capture::synth
