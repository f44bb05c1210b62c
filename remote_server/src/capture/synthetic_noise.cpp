// The noise model's draws a row at a time (synthetic_noise.hpp). Built with -fno-math-errno
// -fno-trapping-math (remote_server/CMakeLists.txt) so that the loop, with its square root and
// clamps, vectorizes; neither changes a value.
#include "synthetic_noise.hpp"

#include <algorithm>
#include <cmath>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define FOVEA_NOISE_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FOVEA_NOISE_CLONES
#endif

namespace fovea::server::capture::synth {

namespace {

// The outputs as restrict parameters (not fields of NoiseRow): only then does GCC vectorize the loop.
FOVEA_NOISE_CLONES
void draws(const NoiseModel& nm, std::uint64_t frame_key, std::uint64_t first, int n, const float* __restrict zs,
           const float* __restrict ths, float* __restrict c0, float* __restrict c1, float* __restrict c2,
           float* __restrict ug, float* __restrict ue, double* __restrict dq) {
  const double bfs = nm.baseline_m * nm.disparity_focal_px * nm.subpixel;  // b·f in 1/subpixel units
  const double sa = nm.sigma_a_m, sb = nm.sigma_b_per_m2, z0 = nm.sigma_z0_m, sang = nm.sigma_angle_m;
  for (int u = 0; u < n; ++u) {
    const std::uint64_t h = mix64(frame_key ^ ((first + static_cast<std::uint64_t>(u)) * 0x9E3779B97F4A7C15ULL));
    // Colour: three approximate Gaussians from the 16-bit quarters of two hashes.
    const std::uint64_t a = mix64(h ^ 0xC0105ULL), b = mix64(a);
    c0[u] = approx_gauss(a);
    c1[u] = approx_gauss(b);
    c2[u] = approx_gauss((a >> 32) | (b << 32));
    // Depth: two dropout uniforms from the halves of one hash, the depth Gaussian from another.
    const std::uint64_t h1 = mix64(h ^ 0xD1ULL), h3 = mix64(h ^ 0xD3ULL);
    ug[u] = uniform01(h1 << 32);
    ue[u] = uniform01(h1);
    const double z = std::max(zs[u], 1e-3f), theta = ths[u];
    // σ(z, θ) as NoiseModel::sigma_m, term by term in the same order.
    const double th = std::min(theta, 1.52), g = 1.5707963267948966 - th;
    const double sigma = sa + sb * (z - z0) * (z - z0) + sang * th * th / (g * g * std::sqrt(std::max(z, 0.1)));
    const double zn = z + sigma * approx_gauss(h3);
    // Disparity rounded to nearest (the 2^52 trick: no libm call).
    dq[u] = (bfs / zn + 6755399441055744.0) - 6755399441055744.0;
  }
}

}  // namespace

void noise_row(const NoiseModel& nm, std::uint64_t frame_key, std::uint64_t first, int n, const float* z,
               const float* theta, const NoiseRow& out) {
  draws(nm, frame_key, first, n, z, theta, out.colour[0], out.colour[1], out.colour[2], out.u_grazing, out.u_edge,
        out.disparity);
}

}  // namespace fovea::server::capture::synth
