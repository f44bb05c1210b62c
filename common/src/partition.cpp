#include "fovea/common/partition.hpp"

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

/// classify() on four points at a time, for points [0, n & ~3): the same IEEE double operations in
/// the same order (no FMA: the target enables AVX2 only), the first region whose bound holds picked
/// by blending from the outermost inwards. Sums the fovea cone in input order.
__attribute__((target("avx2"))) std::size_t classify_avx2(const Point* pts, std::size_t n, const double* params,
                                                          const double* t2, std::uint8_t last, std::uint8_t* labels,
                                                          std::size_t& n_fovea, double* sum) {
  const __m256d hx = _mm256_set1_pd(params[0]), hy = _mm256_set1_pd(params[1]), hz = _mm256_set1_pd(params[2]);
  const __m256d lx = _mm256_set1_pd(params[3]), ly = _mm256_set1_pd(params[4]), lz = _mm256_set1_pd(params[5]);
  const __m256d ft2 = _mm256_set1_pd(params[6]);
  __m256d t2v[16], kv[16];
  for (std::uint8_t j = 0; j <= last; ++j) {
    t2v[j] = _mm256_set1_pd(t2[j]);
    kv[j] = _mm256_set1_pd(j);
  }
  const __m256d zero = _mm256_setzero_pd();
  double sx = sum[0], sy = sum[1], sz = sum[2];
  std::size_t nf = n_fovea;
  const std::size_t end = n & ~std::size_t{3};
  for (std::size_t i = 0; i < end; i += 4) {
    // A large map streams from memory, faster than this VM's hardware prefetch brings it (3x on 4 M points).
    _mm_prefetch(reinterpret_cast<const char*>(reinterpret_cast<std::uintptr_t>(pts + i) + 1024), _MM_HINT_T0);
    __m128 r0 = _mm_loadu_ps(&pts[i].x), r1 = _mm_loadu_ps(&pts[i + 1].x), r2 = _mm_loadu_ps(&pts[i + 2].x),
           r3 = _mm_loadu_ps(&pts[i + 3].x);
    _MM_TRANSPOSE4_PS(r0, r1, r2, r3);  // r0: x of the four points, r1: y, r2: z
    const __m256d vx = _mm256_sub_pd(_mm256_cvtps_pd(r0), hx);
    const __m256d vy = _mm256_sub_pd(_mm256_cvtps_pd(r1), hy);
    const __m256d vz = _mm256_sub_pd(_mm256_cvtps_pd(r2), hz);
    const __m256d h = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(vx, lx), _mm256_mul_pd(vy, ly)), _mm256_mul_pd(vz, lz));
    const __m256d cx = _mm256_sub_pd(_mm256_mul_pd(vy, lz), _mm256_mul_pd(vz, ly));
    const __m256d cy = _mm256_sub_pd(_mm256_mul_pd(vz, lx), _mm256_mul_pd(vx, lz));
    const __m256d cz = _mm256_sub_pd(_mm256_mul_pd(vx, ly), _mm256_mul_pd(vy, lx));
    const __m256d d2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(cx, cx), _mm256_mul_pd(cy, cy)), _mm256_mul_pd(cz, cz));
    const __m256d h2 = _mm256_mul_pd(h, h);
    const __m256d front = _mm256_cmp_pd(h, zero, _CMP_GT_OQ);
    __m256d k = kv[last];
    for (int j = last - 1; j >= 0; --j) {
      const __m256d in = _mm256_and_pd(front, _mm256_cmp_pd(d2, _mm256_mul_pd(t2v[j], h2), _CMP_LE_OQ));
      k = _mm256_blendv_pd(k, kv[j], in);
    }
    const int fov = _mm256_movemask_pd(_mm256_and_pd(front, _mm256_cmp_pd(d2, _mm256_mul_pd(ft2, h2), _CMP_LE_OQ)));
    const __m128i k32 = _mm256_cvttpd_epi32(k);
    const __m128i k8 = _mm_packus_epi16(_mm_packus_epi32(k32, k32), _mm_setzero_si128());
    const std::uint32_t four = static_cast<std::uint32_t>(_mm_cvtsi128_si32(k8));
    std::memcpy(labels + i, &four, 4);
    if (fov) [[unlikely]] {
      for (int b = 0; b < 4; ++b) {
        if (fov >> b & 1) {
          ++nf;
          sx += pts[i + b].x;
          sy += pts[i + b].y;
          sz += pts[i + b].z;
        }
      }
    }
  }
  sum[0] = sx, sum[1] = sy, sum[2] = sz;
  n_fovea = nf;
  return end;
}

}  // namespace
#endif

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
    const std::uint8_t k = classify(p, in_fovea);
    out.labels[i] = k;
    if (in_fovea) {
      ++n_fovea;
      sum[0] += p.x;
      sum[1] += p.y;
      sum[2] += p.z;
    }
  }
  out.fovea_cone_points = n_fovea;
  out.fovea_cone_sum = {sum[0], sum[1], sum[2]};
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

D0 fovea_distance(std::size_t fovea_cone_points, const Eigen::Vector3d& fovea_cone_sum, std::span<const Point> cloud,
                  const GazeRay& ray, const Eigen::Vector3d* gaze_hit) {
  if (fovea_cone_points > 0) {
    const Eigen::Vector3d c = fovea_cone_sum / static_cast<double>(fovea_cone_points);
    return {(c - ray.eye).norm(), D0Source::fovea_centroid};
  }
  if (gaze_hit) return {(*gaze_hit - ray.eye).norm(), D0Source::gaze_hit};
  if (cloud.empty()) return {0.0, D0Source::none};
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  for (const Point& p : cloud) s += Eigen::Vector3d(p.x, p.y, p.z);
  return {(s / static_cast<double>(cloud.size()) - ray.eye).norm(), D0Source::cloud_centroid};
}

}  // namespace fovea
