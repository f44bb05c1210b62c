#include "fovea/common/partition.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <stdexcept>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

namespace fovea {

namespace {

// Squared tangent of a half-angle, +inf from 90° on (such a cone holds every point in front of H).
double tan2_of_deg(double deg) {
  if (deg >= 90.0) return std::numeric_limits<double>::infinity();
  const double t = std::tan(deg * std::numbers::pi / 180.0);
  // Boundary points belong to the inner region; the tolerance (2e-6 relative on d², i.e. ~1e-6
  // relative on the radius) absorbs the rounding of tan() and of float coordinates.
  return t * t * (1.0 + 2e-6);
}

/// Counts a point of the fovea cone and adds its position to the sum (s: x, y, z), in input order:
/// every path adds the same doubles in the same order.
inline void add_to_cone(const Point& p, std::size_t& n, double* s) {
  ++n;
  s[0] += p.x;
  s[1] += p.y;
  s[2] += p.z;
}

}  // namespace

ConeClassifier::ConeClassifier(const GazeRay& ray, std::span<const double> outer_deg, double fovea_deg) {
  const double norm = ray.direction.norm();
  if (!(norm > 0) || !std::isfinite(norm)) throw std::invalid_argument("partition: gaze direction is zero or not finite");
  if (outer_deg.empty()) throw std::invalid_argument("partition: no regions");
  if (outer_deg.size() > 16) throw std::invalid_argument("partition: more than 16 regions");
  const Eigen::Vector3d L = ray.direction / norm;
  n_ = outer_deg.size();
  last_ = static_cast<std::uint8_t>(n_ - 1);
  for (std::size_t k = 0; k < 16; ++k) t2_[k] = k < n_ ? tan2_of_deg(outer_deg[k]) : 0.0;
  fovea_t2_ = tan2_of_deg(fovea_deg);
  hx_ = ray.eye.x(), hy_ = ray.eye.y(), hz_ = ray.eye.z();
  lx_ = L.x(), ly_ = L.y(), lz_ = L.z();
}

#if defined(__x86_64__) && defined(__GNUC__)
namespace {

#define FOVEA_AVX2 __attribute__((target("avx2"), always_inline)) inline

/// Four points' coordinates as doubles.
struct Xyz4 {
  __m256d x, y, z;
};

FOVEA_AVX2 Xyz4 load4(const Point* p) {
  // A large map streams from memory, faster than this VM's hardware prefetch brings it (3x on 4 M points).
  _mm_prefetch(reinterpret_cast<const char*>(reinterpret_cast<std::uintptr_t>(p) + 1024), _MM_HINT_T0);
  __m128 r0 = _mm_loadu_ps(&p[0].x), r1 = _mm_loadu_ps(&p[1].x), r2 = _mm_loadu_ps(&p[2].x), r3 = _mm_loadu_ps(&p[3].x);
  _MM_TRANSPOSE4_PS(r0, r1, r2, r3);  // r0: x of the four points, r1: y, r2: z
  return {_mm256_cvtps_pd(r0), _mm256_cvtps_pd(r1), _mm256_cvtps_pd(r2)};
}

/// A cone's eye and unit direction, broadcast.
struct Axis4 {
  __m256d hx, hy, hz, lx, ly, lz;
};

FOVEA_AVX2 Axis4 axis4(const double* params) {
  return {_mm256_set1_pd(params[0]), _mm256_set1_pd(params[1]), _mm256_set1_pd(params[2]),
          _mm256_set1_pd(params[3]), _mm256_set1_pd(params[4]), _mm256_set1_pd(params[5])};
}

/// ConeClassifier::classify()'s |PB|², |HB|² and HB·L > 0 for four points: the same IEEE double
/// operations in the same order (no FMA: the target enables AVX2 only).
struct Cone4 {
  __m256d d2, h2, front;
};

FOVEA_AVX2 Cone4 cone4(const Xyz4& p, const Axis4& a) {
  const __m256d vx = _mm256_sub_pd(p.x, a.hx), vy = _mm256_sub_pd(p.y, a.hy), vz = _mm256_sub_pd(p.z, a.hz);
  const __m256d h = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(vx, a.lx), _mm256_mul_pd(vy, a.ly)), _mm256_mul_pd(vz, a.lz));
  const __m256d cx = _mm256_sub_pd(_mm256_mul_pd(vy, a.lz), _mm256_mul_pd(vz, a.ly));
  const __m256d cy = _mm256_sub_pd(_mm256_mul_pd(vz, a.lx), _mm256_mul_pd(vx, a.lz));
  const __m256d cz = _mm256_sub_pd(_mm256_mul_pd(vx, a.ly), _mm256_mul_pd(vy, a.lx));
  const __m256d d2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(cx, cx), _mm256_mul_pd(cy, cy)), _mm256_mul_pd(cz, cz));
  return {d2, _mm256_mul_pd(h, h), _mm256_cmp_pd(h, _mm256_setzero_pd(), _CMP_GT_OQ)};
}

/// The lanes inside the cone of squared tangent `t2` (d² ≤ t2·h², in front of the eye).
FOVEA_AVX2 __m256d inside4(const Cone4& c, __m256d t2) {
  return _mm256_and_pd(c.front, _mm256_cmp_pd(c.d2, _mm256_mul_pd(t2, c.h2), _CMP_LE_OQ));
}

/// Adds the points of `fov` (one bit a lane) to the fovea cone's count and sum, in input order.
inline void add_fovea(const Point* pts, int fov, std::size_t& nf, double* s) {
  for (int b = 0; b < 4; ++b)
    if (fov >> b & 1) add_to_cone(pts[b], nf, s);
}

/// classify() on four points at a time, for points [0, n & ~3), the first region whose bound holds
/// picked by blending from the outermost inwards. Sums the fovea cone in input order.
__attribute__((target("avx2"))) std::size_t classify_avx2(const Point* pts, std::size_t n, const double* params,
                                                          const double* t2, std::uint8_t last, std::uint8_t* labels,
                                                          std::size_t& n_fovea, double* sum) {
  const Axis4 axis = axis4(params);
  const __m256d ft2 = _mm256_set1_pd(params[6]);
  __m256d t2v[16], kv[16];
  for (std::uint8_t j = 0; j <= last; ++j) {
    t2v[j] = _mm256_set1_pd(t2[j]);
    kv[j] = _mm256_set1_pd(j);
  }
  double s[3] = {sum[0], sum[1], sum[2]};
  std::size_t nf = n_fovea;
  const std::size_t end = n & ~std::size_t{3};
  for (std::size_t i = 0; i < end; i += 4) {
    const Cone4 c = cone4(load4(pts + i), axis);
    __m256d k = kv[last];
    for (int j = last - 1; j >= 0; --j) k = _mm256_blendv_pd(k, kv[j], inside4(c, t2v[j]));
    const int fov = _mm256_movemask_pd(inside4(c, ft2));
    const __m128i k32 = _mm256_cvttpd_epi32(k);
    const __m128i k8 = _mm_packus_epi16(_mm_packus_epi32(k32, k32), _mm_setzero_si128());
    const std::uint32_t four = static_cast<std::uint32_t>(_mm_cvtsi128_si32(k8));
    std::memcpy(labels + i, &four, 4);
    if (fov) [[unlikely]] add_fovea(pts + i, fov, nf, s);
  }
  sum[0] = s[0], sum[1] = s[1], sum[2] = s[2];
  n_fovea = nf;
  return end;
}

/// A coarse test in float, eight points at a time, that rejects points far outside the fovea cone:
/// HP in float from the eye and gaze rounded to float, rejected when behind the eye or outside the
/// cone widened by 1° (k = tan²(fovea + 1°)). Rounding moves HP by at most 6e-8·(|H| + |HP|), so
/// while |HP| > 1e-5·|H| (`lo`) its direction by less than 0.35°, and a point within the fovea cone
/// (the exact test's tolerance adds < 1e-5°) is never rejected; |HP| below that, |HP|² ≥ 1e30 and
/// NaN never reject (classify()'s test decides). Built only for cones below 79° and |H| < 1e20.
struct Coarse8 {
  __m256 hx, hy, hz, lx, ly, lz, k, lo, hi;
};

FOVEA_AVX2 Coarse8 coarse8(const float* c) {  // hx, hy, hz, lx, ly, lz, k, lo, hi
  return {_mm256_set1_ps(c[0]), _mm256_set1_ps(c[1]), _mm256_set1_ps(c[2]), _mm256_set1_ps(c[3]), _mm256_set1_ps(c[4]),
          _mm256_set1_ps(c[5]), _mm256_set1_ps(c[6]), _mm256_set1_ps(c[7]), _mm256_set1_ps(c[8])};
}

/// Bit b: point b of eight rejected.
FOVEA_AVX2 int coarse_reject8(const Point* p, const Coarse8& c) {
  _mm_prefetch(reinterpret_cast<const char*>(reinterpret_cast<std::uintptr_t>(p) + 1024), _MM_HINT_T0);
  _mm_prefetch(reinterpret_cast<const char*>(reinterpret_cast<std::uintptr_t>(p) + 1088), _MM_HINT_T0);
  __m128 a0 = _mm_loadu_ps(&p[0].x), a1 = _mm_loadu_ps(&p[1].x), a2 = _mm_loadu_ps(&p[2].x), a3 = _mm_loadu_ps(&p[3].x);
  __m128 b0 = _mm_loadu_ps(&p[4].x), b1 = _mm_loadu_ps(&p[5].x), b2 = _mm_loadu_ps(&p[6].x), b3 = _mm_loadu_ps(&p[7].x);
  _MM_TRANSPOSE4_PS(a0, a1, a2, a3);
  _MM_TRANSPOSE4_PS(b0, b1, b2, b3);
  const __m256 vx = _mm256_sub_ps(_mm256_insertf128_ps(_mm256_castps128_ps256(a0), b0, 1), c.hx);
  const __m256 vy = _mm256_sub_ps(_mm256_insertf128_ps(_mm256_castps128_ps256(a1), b1, 1), c.hy);
  const __m256 vz = _mm256_sub_ps(_mm256_insertf128_ps(_mm256_castps128_ps256(a2), b2, 1), c.hz);
  const __m256 h = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(vx, c.lx), _mm256_mul_ps(vy, c.ly)), _mm256_mul_ps(vz, c.lz));
  const __m256 cx = _mm256_sub_ps(_mm256_mul_ps(vy, c.lz), _mm256_mul_ps(vz, c.ly));
  const __m256 cy = _mm256_sub_ps(_mm256_mul_ps(vz, c.lx), _mm256_mul_ps(vx, c.lz));
  const __m256 cz = _mm256_sub_ps(_mm256_mul_ps(vx, c.ly), _mm256_mul_ps(vy, c.lx));
  const __m256 d2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(cx, cx), _mm256_mul_ps(cy, cy)), _mm256_mul_ps(cz, cz));
  const __m256 vv = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(vx, vx), _mm256_mul_ps(vy, vy)), _mm256_mul_ps(vz, vz));
  const __m256 sure = _mm256_and_ps(_mm256_cmp_ps(vv, c.lo, _CMP_GT_OQ), _mm256_cmp_ps(vv, c.hi, _CMP_LT_OQ));
  const __m256 far = _mm256_or_ps(_mm256_cmp_ps(h, _mm256_setzero_ps(), _CMP_LE_OQ),
                                  _mm256_cmp_ps(d2, _mm256_mul_ps(c.k, _mm256_mul_ps(h, h)), _CMP_GT_OQ));
  return _mm256_movemask_ps(_mm256_and_ps(sure, far));
}

/// The fovea cone's count and sum alone, for points [0, n & ~3); `coarse` (may be null) rejects
/// most points before classify()'s test, which decides every point it leaves.
__attribute__((target("avx2"))) std::size_t fovea_cone_avx2(const Point* pts, std::size_t n, const double* params,
                                                            const float* coarse, std::size_t& n_fovea, double* sum) {
  const Axis4 axis = axis4(params);
  const __m256d ft2 = _mm256_set1_pd(params[6]);
  double s[3] = {sum[0], sum[1], sum[2]};
  std::size_t nf = n_fovea;
#define FOVEA_EXACT4(j)                                                                  \
  do {                                                                                   \
    const int fov = _mm256_movemask_pd(inside4(cone4(load4(pts + (j)), axis), ft2));    \
    if (fov) [[unlikely]] add_fovea(pts + (j), fov, nf, s);                              \
  } while (false)
  std::size_t i = 0;
  if (coarse) {
    const Coarse8 c = coarse8(coarse);
    for (const std::size_t end8 = n & ~std::size_t{7}; i < end8; i += 8) {
      const int out = coarse_reject8(pts + i, c);
      if (out == 0xFF) [[likely]] continue;
      if ((out & 0xF) != 0xF) FOVEA_EXACT4(i);
      if ((out >> 4) != 0xF) FOVEA_EXACT4(i + 4);
    }
  }
  for (const std::size_t end = n & ~std::size_t{3}; i < end; i += 4) FOVEA_EXACT4(i);
#undef FOVEA_EXACT4
  sum[0] = s[0], sum[1] = s[1], sum[2] = s[2];
  n_fovea = nf;
  return i;
}

#undef FOVEA_AVX2

}  // namespace
#endif

namespace {

/// Copies the kept points of `src` to `out` in runs: keep(i) / drop(i) in increasing i, then finish().
class RunCopy {
 public:
  RunCopy(std::span<const Point> src, Cloud& out) : src_(src), out_(out) {}
  void keep(std::size_t i) {
    if (start_ == kNone) start_ = i;
  }
  void drop(std::size_t i) {
    if (start_ == kNone) return;
    out_.insert(out_.end(), src_.begin() + static_cast<std::ptrdiff_t>(start_), src_.begin() + static_cast<std::ptrdiff_t>(i));
    start_ = kNone;
  }
  /// Four points from i on, one bit each (bit b: point i + b).
  void four(std::size_t i, int bits) {
    if (bits == 0xF) return keep(i);
    if (bits == 0) return drop(i);
    for (int b = 0; b < 4; ++b) (bits >> b & 1) ? keep(i + b) : drop(i + b);
  }
  void finish() { drop(src_.size()); }

 private:
  static constexpr std::size_t kNone = ~std::size_t{0};
  std::span<const Point> src_;
  Cloud& out_;
  std::size_t start_ = kNone;
};

#if defined(__x86_64__) && defined(__GNUC__)
/// select_first_region() for points [0, n & ~3): `axes` holds 6 doubles a cone (eye, unit
/// direction), `t2` each cone's first bound.
__attribute__((target("avx2"))) std::size_t first_region_avx2(const Point* pts, std::size_t n, const double* axes,
                                                              const double* t2, std::size_t cones, RunCopy& copy) {
  Axis4 axis[16];
  __m256d t2v[16];
  for (std::size_t c = 0; c < cones; ++c) {
    axis[c] = axis4(axes + 6 * c);
    t2v[c] = _mm256_set1_pd(t2[c]);
  }
  const std::size_t end = n & ~std::size_t{3};
  for (std::size_t i = 0; i < end; i += 4) {
    const Xyz4 p = load4(pts + i);
    int in = 0xF;
    for (std::size_t c = 0; c < cones && in; ++c) in &= _mm256_movemask_pd(inside4(cone4(p, axis[c]), t2v[c]));
    copy.four(i, in);
  }
  return end;
}
#endif

}  // namespace

void ConeClassifier::classify(std::span<const Point> cloud, ConeLabels& out) const {
  out.labels.resize(cloud.size());
  std::size_t n_fovea = 0;
  double sum[3] = {0, 0, 0};
  std::size_t i = 0;
#if defined(__x86_64__) && defined(__GNUC__)
  if (__builtin_cpu_supports("avx2")) {
    const double params[7] = {hx_, hy_, hz_, lx_, ly_, lz_, fovea_t2_};
    i = classify_avx2(cloud.data(), cloud.size(), params, t2_, last_, out.labels.data(), n_fovea, sum);
  }
#endif
  for (; i < cloud.size(); ++i) {
    const Point& p = cloud[i];
    bool in_fovea;
    out.labels[i] = classify(p, in_fovea);
    if (in_fovea) add_to_cone(p, n_fovea, sum);
  }
  out.fovea_cone_points = n_fovea;
  out.fovea_cone_sum = {sum[0], sum[1], sum[2]};
}

void ConeClassifier::fovea_cone(std::span<const Point> cloud, std::size_t& points, Eigen::Vector3d& sum) const {
  std::size_t n_fovea = 0;
  double s[3] = {0, 0, 0};
  std::size_t i = 0;
#if defined(__x86_64__) && defined(__GNUC__)
  if (__builtin_cpu_supports("avx2")) {
    const double params[7] = {hx_, hy_, hz_, lx_, ly_, lz_, fovea_t2_};
    const double fovea_rad = std::atan(std::sqrt(fovea_t2_));
    const double eye2 = hx_ * hx_ + hy_ * hy_ + hz_ * hz_;
    // false for an infinite cone and a non-finite eye
    const bool narrow = fovea_rad + 1.0 * std::numbers::pi / 180 < 79.0 * std::numbers::pi / 180 && eye2 < 1e40;
    float coarse[9] = {};
    if (narrow) {
      const double k = std::tan(fovea_rad + std::numbers::pi / 180);
      const double c[9] = {hx_, hy_, hz_, lx_, ly_, lz_, k * k, std::max(1e-20, 1e-10 * eye2), 1e30};
      for (int j = 0; j < 9; ++j) coarse[j] = static_cast<float>(c[j]);
    }
    i = fovea_cone_avx2(cloud.data(), cloud.size(), params, narrow ? coarse : nullptr, n_fovea, s);
  }
#endif
  for (; i < cloud.size(); ++i) {
    const Point& p = cloud[i];
    bool in_fovea;
    classify(p, in_fovea);
    if (in_fovea) add_to_cone(p, n_fovea, s);
  }
  points = n_fovea;
  sum = {s[0], s[1], s[2]};
}

void ConeClassifier::select_first_region(std::span<const ConeClassifier> cones, std::span<const Point> cloud, Cloud& out) {
  out.clear();
  // A classifier of one region holds every point: only the others select.
  const ConeClassifier* sel[16];
  std::size_t n = 0;
  for (const ConeClassifier& c : cones)
    if (c.n_ > 1) {
      if (n == 16) throw std::invalid_argument("select_first_region: more than 16 cones");
      sel[n++] = &c;
    }
  if (n == 0) {
    out.assign(cloud.begin(), cloud.end());
    return;
  }
  out.reserve(cloud.size());
  RunCopy copy(cloud, out);
  std::size_t i = 0;
#if defined(__x86_64__) && defined(__GNUC__)
  if (__builtin_cpu_supports("avx2")) {
    double axes[6 * 16], t2[16];
    for (std::size_t c = 0; c < n; ++c) {
      const ConeClassifier& k = *sel[c];
      const double a[6] = {k.hx_, k.hy_, k.hz_, k.lx_, k.ly_, k.lz_};
      std::memcpy(axes + 6 * c, a, sizeof a);
      t2[c] = k.t2_[0];
    }
    i = first_region_avx2(cloud.data(), cloud.size(), axes, t2, n, copy);
  }
#endif
  for (; i < cloud.size(); ++i) {
    bool in = true, in_fovea;
    for (std::size_t c = 0; c < n && in; ++c) in = sel[c]->classify(cloud[i], in_fovea) == 0;
    in ? copy.keep(i) : copy.drop(i);
  }
  copy.finish();
}

void partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
               PartitionResult& out, double fovea_deg) {
  const ConeClassifier cone(ray, outer_deg, fovea_deg);
  thread_local ConeLabels labels;  // the labels' buffer stays warm across frames
  cone.classify(cloud, labels);
  out.regions.resize(cone.regions());
  for (Cloud& c : out.regions) c.clear();  // keeps capacity
  labels.for_each_run([&](std::uint8_t k, std::size_t i, std::size_t j) {  // runs of one region, copied whole
    out.regions[k].insert(out.regions[k].end(), cloud.begin() + static_cast<std::ptrdiff_t>(i),
                          cloud.begin() + static_cast<std::ptrdiff_t>(j));
  });
  out.fovea_cone_points = labels.fovea_cone_points;
  out.fovea_cone_sum = labels.fovea_cone_sum;
}

PartitionResult partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
                          double fovea_deg) {
  PartitionResult out;
  partition(cloud, ray, outer_deg, out, fovea_deg);
  return out;
}

const char* to_string(D0Source s) {
  switch (s) {
    case D0Source::fovea_centroid: return "fovea_centroid";
    case D0Source::gaze_hit: return "gaze_hit";
    case D0Source::cloud_centroid: return "cloud_centroid";
    case D0Source::none: break;
  }
  return "none";
}

D0 fovea_distance(const PartitionResult& part, std::span<const Point> cloud, const GazeRay& ray,
                  const Eigen::Vector3d* gaze_hit) {
  return fovea_distance(part.fovea_cone_points, part.fovea_cone_sum, cloud, ray, gaze_hit);
}

Eigen::Vector3d cloud_position_sum(std::span<const Point> cloud) {
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  for (const Point& p : cloud) s += Eigen::Vector3d(p.x, p.y, p.z);
  return s;
}

D0 fovea_distance(std::size_t fovea_cone_points, const Eigen::Vector3d& fovea_cone_sum, std::span<const Point> cloud,
                  const GazeRay& ray, const Eigen::Vector3d* gaze_hit, const Eigen::Vector3d* cloud_sum) {
  if (fovea_cone_points > 0) {
    const Eigen::Vector3d c = fovea_cone_sum / static_cast<double>(fovea_cone_points);
    return {(c - ray.eye).norm(), D0Source::fovea_centroid};
  }
  if (gaze_hit) return {(*gaze_hit - ray.eye).norm(), D0Source::gaze_hit};
  if (cloud.empty()) return {0.0, D0Source::none};
  const Eigen::Vector3d s = cloud_sum ? *cloud_sum : cloud_position_sum(cloud);
  return {(s / static_cast<double>(cloud.size()) - ray.eye).norm(), D0Source::cloud_centroid};
}

}  // namespace fovea
