#pragma once
// The synthetic scenes' procedural textures, in float and inline so that the renderer's per-pixel
// loops (compiled for AVX2 where the CPU has it) inline them: value noise from a periodic lattice
// table, fractal sums of it, and the eight patterns of synth::Pattern. synth::albedo() wraps them.
#include <Eigen/Core>
#include <cmath>
#include <cstdint>

#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::capture::synth::tex {

/// Hash of a 2D lattice point (and a salt) to [0, 1): a cheap 32-bit integer mix, plenty for textures.
constexpr float hash01(std::int64_t x, std::int64_t y, std::uint64_t salt) {
  std::uint32_t h = static_cast<std::uint32_t>(x) * 0x8da6b343u ^ static_cast<std::uint32_t>(y) * 0xd8163841u ^
                    static_cast<std::uint32_t>(salt) * 0xcb1ab31fu;
  h ^= h >> 16;
  h *= 0x7feb352du;
  h ^= h >> 15;
  h *= 0x846ca68bu;
  h ^= h >> 16;
  return static_cast<float>(h >> 8) * (1.0f / 16777216.0f);
}

/// sin(x) to about 1e-3, for textures (Bhaskara-style parabola with one refinement step).
[[gnu::always_inline]] inline float fast_sin(float x) {
  constexpr float tp = static_cast<float>(1.0 / (2.0 * 3.14159265358979323846));
  float t = x * tp - 0.25f;  // the parabola approximates cos; sin(x) = cos(x − π/2)
  t -= 0.25f + std::floor(t + 0.25f);
  t *= 16.0f * (std::abs(t) - 0.5f);
  t += 0.225f * t * (std::abs(t) - 1.0f);
  return t;
}

inline float smooth(float t) { return t * t * (3.f - 2.f * t); }
inline float fract(float v) { return v - std::floor(v); }

/// Lattice values of the value noise: a 256×256 periodic table of hash01 values, so that a noise
/// sample costs four table reads instead of four hashes (textures repeat every 256 lattice cells).
struct NoiseLattice {
  float v[256 * 256];
  constexpr NoiseLattice() : v() {
    for (int y = 0; y < 256; ++y)
      for (int x = 0; x < 256; ++x) v[y * 256 + x] = hash01(x, y, 0x7a11);
  }
};
inline constexpr NoiseLattice kNoiseLattice{};

/// 2D value noise in [0, 1).
[[gnu::always_inline]] inline float value_noise(float x, float y, std::uint32_t salt) {
  const float* T = kNoiseLattice.v;
  const float fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<std::uint32_t>(static_cast<std::int32_t>(fx)) + salt * 67u;
  const auto iy = static_cast<std::uint32_t>(static_cast<std::int32_t>(fy)) + salt * 131u;
  const float tx = smooth(x - fx), ty = smooth(y - fy);
  const std::uint32_t x0 = ix & 255u, x1 = (ix + 1) & 255u, y0 = (iy & 255u) << 8, y1 = ((iy + 1) & 255u) << 8;
  const float a = T[y0 | x0], b = T[y0 | x1], c = T[y1 | x0], d = T[y1 | x1];
  const float ab = a + (b - a) * tx, cd = c + (d - c) * tx;
  return ab + (cd - ab) * ty;
}

/// Three octaves of value noise, in [0, 1).
[[gnu::always_inline]] inline float fbm(float x, float y, std::uint32_t salt) {
  return 0.55f * value_noise(x, y, salt) + 0.3f * value_noise(2.03f * x + 17.1f, 2.03f * y + 3.7f, salt + 1) +
         0.15f * value_noise(4.1f * x + 5.3f, 4.1f * y + 11.9f, salt + 2);
}

inline Eigen::Vector3f lerp(const Eigen::Vector3f& a, const Eigen::Vector3f& b, float t) { return a + (b - a) * t; }

/// Axis (0 x, 1 y, 2 z) of the largest component of a local normal: the face's texture plane is
/// spanned by the two others (tex_uv).
inline int dominant_axis(float ax, float ay, float az) {
  if (ax >= ay && ax >= az) return 0;
  return ay >= az ? 1 : 2;
}

/// Texture coordinates of a local point on a face whose normal's dominant axis is `axis`: the two
/// other axes, the first one horizontal where possible.
inline void tex_uv(int axis, float px, float py, float pz, float& u, float& v) {
  if (axis == 0) {
    u = pz, v = py;
  } else if (axis == 1) {
    u = px, v = pz;
  } else {
    u = px, v = py;
  }
}

/// Albedo (linear RGB) of material m at texture coordinates (u, v), metres.
[[gnu::always_inline]] inline Eigen::Vector3f albedo_uv(const Material& m, float u, float v) {
  constexpr float kPi = 3.14159265358979323846f;
  const float s = std::max(1e-3f, m.scale_m), is = 1.f / s;  // one division, then products
  switch (m.pattern) {
    case Pattern::kSolid:
      return m.base * (0.93f + 0.07f * fbm(u * 2.5f, v * 2.5f, 11));
    case Pattern::kPlanks: {
      const float row = std::floor(v * is);
      const auto irow = static_cast<std::int64_t>(row);
      const float along = u + 3.1f * hash01(irow, 7, 3);
      const float seg = std::floor(along * (1.f / 1.3f));
      const float fv = fract(v * is), fu = fract(along * (1.f / 1.3f));
      if (fv < 0.025f || fv > 0.975f || fu < 0.004f) return m.accent * 0.35f;
      const float tone = hash01(irow, static_cast<std::int64_t>(seg), 5);
      const float grain = 0.5f + 0.5f * fast_sin(v * 70.f + 9.f * fbm(along * 1.5f, v * 12.f, 13));
      return lerp(m.base, m.accent, 0.6f * tone) * (0.82f + 0.18f * grain);
    }
    case Pattern::kTiles: {
      const float fu = fract(u * is), fv = fract(v * is);
      if (fu < 0.03f || fv < 0.03f) return m.accent;
      const float tone =
          hash01(static_cast<std::int64_t>(std::floor(u * is)), static_cast<std::int64_t>(std::floor(v * is)), 17);
      return m.base * (0.85f + 0.15f * tone) * (0.9f + 0.1f * fbm(u * 20, v * 20, 19));
    }
    case Pattern::kStripes: {
      const bool a = fract(u * (0.5f * is)) < 0.5f;
      return (a ? m.base : m.accent) * (0.94f + 0.06f * fbm(u * 8, v * 8, 23));
    }
    case Pattern::kChecker: {
      const auto iu = static_cast<std::int64_t>(std::floor(u * is)), iv = static_cast<std::int64_t>(std::floor(v * is));
      const bool a = ((iu + iv) & 1) == 0;
      return (a ? m.base : m.accent) * (0.88f + 0.12f * fbm(u * 25, v * 25, 29));
    }
    case Pattern::kFabric: {
      const float f = fbm(u * (0.25f * is), v * (0.25f * is), 31);
      const float weave = 0.9f + 0.1f * fast_sin(u * is * 6.f) * fast_sin(v * is * 6.f);
      return lerp(m.base, m.accent, f) * weave;
    }
    case Pattern::kGrain: {
      const float t = 0.5f + 0.5f * fast_sin((u * is + 2.5f * fbm(u * 2, v * 6, 37)) * kPi);
      return lerp(m.base, m.accent, 0.7f * t);
    }
    case Pattern::kScreen: {
      const float r2 = (u * u + v * v) * (is * is);
      return m.base + m.accent * std::exp(-r2 * 2.0f);
    }
  }
  return m.base;
}

}  // namespace fovea::server::capture::synth::tex
