#include "fovea/common/sampling.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <vector>

#include <utility>

#if defined(__SSE2__)
#include <emmintrin.h>
#include <xmmintrin.h>
#endif
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

namespace fovea {

namespace {

constexpr std::uint32_t kEmpty = UINT32_MAX;

/// Voxel index floor(p·inv) per axis, in float as pcl::VoxelGrid computes it (so both agree on
/// which voxel a point is in). Coordinates beyond ±2^31 voxels are clamped to the edge voxel.
inline void cells(const Point& p, float inv, std::int32_t& ix, std::int32_t& iy, std::int32_t& iz) {
#if defined(__SSE2__)
  // One SSE lane per axis: multiply, clamp, truncate, then subtract 1 where truncation rounded up.
  const __m128 v = _mm_mul_ps(_mm_setr_ps(p.x, p.y, p.z, 0.f), _mm_set1_ps(inv));
  const __m128 c = _mm_min_ps(_mm_max_ps(v, _mm_set1_ps(-2147483520.f)), _mm_set1_ps(2147483520.f));
  const __m128i t = _mm_cvttps_epi32(c);
  const __m128i fix = _mm_castps_si128(_mm_cmpgt_ps(_mm_cvtepi32_ps(t), c));  // -1 where t > c
  alignas(16) std::int32_t out[4];
  _mm_store_si128(reinterpret_cast<__m128i*>(out), _mm_add_epi32(t, fix));
  ix = out[0];
  iy = out[1];
  iz = out[2];
#else
  auto one = [inv](float c) {
    const float f = std::clamp(c * inv, -2147483520.f, 2147483520.f);
    return static_cast<std::int32_t>(std::floor(f));
  };
  ix = one(p.x);
  iy = one(p.y);
  iz = one(p.z);
#endif
}

/// Block-index hash: neighbouring blocks must not land in neighbouring slots, or linear probing
/// degrades into long chains. Three independent multiplies by odd constants and one more to fold
/// the high bits down (a shorter dependency chain than MurmurHash3's fmix64).
inline std::uint64_t mix(std::int32_t x, std::int32_t y, std::int32_t z) {
  const std::uint64_t h = static_cast<std::uint64_t>(static_cast<std::uint32_t>(x)) * 0x9E3779B97F4A7C15ull ^
                          static_cast<std::uint64_t>(static_cast<std::uint32_t>(y)) * 0xC2B2AE3D27D4EB4Full ^
                          static_cast<std::uint64_t>(static_cast<std::uint32_t>(z)) * 0x165667B19E3779F9ull;
  return (h ^ h >> 29) * 0xBF58476D1CE4E5B9ull >> 32;
}

/// Rounded mean (sum + n/2) / n of a colour channel (sum <= 255·n, n < 2^32). In double: the
/// quotient of two integers below 2^53 is correctly rounded, and a non-integer quotient <= 256 lies
/// at least 1/n > 2^-32 from the next integer, so the floor is exact (a 64-bit divide costs more).
inline std::uint8_t mean8(std::uint64_t sum, std::uint32_t n) {
  return static_cast<std::uint8_t>(static_cast<double>(sum + n / 2) / static_cast<double>(n));
}

}  // namespace

void VoxelSampler::sample(std::span<const Point> cloud, double voxel_m, Cloud& out) {
  if (!(voxel_m > 0) || cloud.empty()) {
    out.assign(cloud.begin(), cloud.end());
    return;
  }
  open(voxel_m);
  put(cloud);
  close(out);
}

void VoxelSampler::open(double voxel_m) {
  invf_ = static_cast<float>(1.0 / voxel_m);
  reset_blocks();
  used_ = 0;
  if (sums_.size() < 1024) sums_.resize(1024);
}

#if defined(__x86_64__) && defined(__GNUC__)
/// put() and emit() in AVX2: the same float operations for the voxel index and the same double and
/// integer additions in the same order, a voxel's sums as two 32-byte vectors.
struct SamplerKernels {
  __attribute__((target("avx2"))) static void put(VoxelSampler& vs, std::span<const Point> points) {
    std::size_t n = vs.used_;
    VoxelSampler::Sums* sums = vs.sums_.data();
    std::size_t cap = vs.sums_.size();
    std::uint32_t blk = vs.last_block_, blk2 = kEmpty;
    std::uint32_t* bidx = blk != kEmpty ? vs.blocks_[blk].idx : nullptr;
    __m128i* cache = reinterpret_cast<__m128i*>(vs.block_cache_.data());
    const unsigned cmask = static_cast<unsigned>(vs.block_cache_.size() - 1);
    const __m128i hashk = _mm_setr_epi16(1, 0, 61, 0, 227, 0, 0, 0);
    const __m128 inv = _mm_set1_ps(vs.invf_);
    const __m128 lo = _mm_set1_ps(-2147483520.f), hi = _mm_set1_ps(2147483520.f);
    const __m128 xyz = _mm_castsi128_ps(_mm_setr_epi32(-1, -1, -1, 0));
    const __m128 one = _mm_setr_ps(0.f, 0.f, 0.f, 1.f);
    const __m128i weights = _mm_setr_epi16(1, 0, 4, 0, 16, 0, 0, 0);
    __m128i key = _mm_setr_epi32(vs.last_b_[0], vs.last_b_[1], vs.last_b_[2], 0), key2 = key;
    const VoxelSampler::Sums zero{};
    for (const Point& p : points) {
      // A large map streams from memory, faster than this VM's hardware prefetch brings it.
      _mm_prefetch(reinterpret_cast<const char*>(reinterpret_cast<std::uintptr_t>(&p) + 1024), _MM_HINT_T0);
      const __m128 pv = _mm_loadu_ps(&p.x);
      const __m128 pos = _mm_and_ps(pv, xyz);
      const __m128 c = _mm_min_ps(_mm_max_ps(_mm_mul_ps(pos, inv), lo), hi);
      __m128i t = _mm_cvttps_epi32(c);
      t = _mm_add_epi32(t, _mm_castps_si128(_mm_cmpgt_ps(_mm_cvtepi32_ps(t), c)));
      const __m128i b = _mm_srai_epi32(t, 2);
      if (_mm_movemask_epi8(_mm_cmpeq_epi32(b, key)) != 0xffff || blk == kEmpty) [[unlikely]] {
        if (blk2 != kEmpty && _mm_movemask_epi8(_mm_cmpeq_epi32(b, key2)) == 0xffff) {
          std::swap(blk, blk2);
          std::swap(key, key2);
        } else {
          blk2 = blk, key2 = key;
          // Then the cache of recent blocks (the next rows come back to them), then the hash: the
          // hash's slots are spread over a table that a frame's other data pushes out of L2.
          const __m128i hm = _mm_madd_epi16(b, hashk);
          const __m128i hs = _mm_add_epi32(hm, _mm_shuffle_epi32(hm, _MM_SHUFFLE(1, 0, 3, 2)));
          const unsigned h = static_cast<unsigned>(_mm_cvtsi128_si32(_mm_add_epi32(hs, _mm_shuffle_epi32(hs, _MM_SHUFFLE(2, 3, 0, 1))))) & cmask;
          __m128i* e = cache + h;
          __m128i ek = _mm_load_si128(e);
          if ((_mm_movemask_epi8(_mm_cmpeq_epi32(ek, b)) & 0xfff) != 0xfff) {
            const std::uint32_t nb = vs.find_block(_mm_cvtsi128_si32(b), _mm_extract_epi32(b, 1), _mm_extract_epi32(b, 2));
            ek = _mm_insert_epi32(b, static_cast<int>(nb), 3);
            _mm_store_si128(e, ek);
          }
          blk = static_cast<std::uint32_t>(_mm_extract_epi32(ek, 3));
          key = b;
        }
        bidx = vs.blocks_[blk].idx;  // blocks_ may have grown
      }
      const __m128i m = _mm_madd_epi16(_mm_and_si128(t, _mm_set1_epi32(3)), weights);  // ix&3, 4(iy&3), 16(iz&3), 0
      const __m128i m2 = _mm_add_epi32(m, _mm_shuffle_epi32(m, _MM_SHUFFLE(1, 0, 3, 2)));
      const int local = _mm_cvtsi128_si32(_mm_add_epi32(m2, _mm_shuffle_epi32(m2, _MM_SHUFFLE(2, 3, 0, 1))));
      if (n >= cap) [[unlikely]] {
        vs.sums_.resize(cap * 2);
        sums = vs.sums_.data();
        cap = vs.sums_.size();
      }
      // A new voxel takes sums[n], its sums read from a zero entry: no branch (about one point in
      // five starts a voxel, too irregularly to predict), no clearing stores, no read of sums[n]
      // (a line not touched since the last frame).
      std::uint32_t& slot = bidx[local];
      const std::uint32_t old = slot;
      const std::uint64_t fresh = old == kEmpty;
      const std::uint64_t mask = 0 - fresh;  // all ones for a new voxel
      const std::uint32_t idx = old ^ ((old ^ static_cast<std::uint32_t>(n)) & static_cast<std::uint32_t>(mask));
      slot = idx;
      n += fresh;
      double* to = &sums[idx].sx;
      const auto at = reinterpret_cast<std::uintptr_t>(to);
      const double* from = reinterpret_cast<const double*>(at ^ ((at ^ reinterpret_cast<std::uintptr_t>(&zero.sx)) & mask));
      const __m256d add_pos = _mm256_cvtps_pd(_mm_blend_ps(pos, one, 8));  // x, y, z, 1
      const __m256i add_rgb = _mm256_cvtepu8_epi64(_mm_srli_si128(_mm_castps_si128(pv), 12));  // r, g, b, a
      _mm256_store_pd(to, _mm256_add_pd(_mm256_load_pd(from), add_pos));
      _mm256_store_si256(reinterpret_cast<__m256i*>(to + 4),
                         _mm256_add_epi64(_mm256_load_si256(reinterpret_cast<const __m256i*>(from + 4)), add_rgb));
    }
    vs.used_ = n;
    vs.last_block_ = blk;
    vs.last_b_[0] = _mm_cvtsi128_si32(key), vs.last_b_[1] = _mm_extract_epi32(key, 1), vs.last_b_[2] = _mm_extract_epi32(key, 2);
  }

  /// The correctly rounded quotients sx / n, ... and the rounded colour means (sum + n/2) / n in
  /// double (the numerators are integers below 2^52, exact in double).
  __attribute__((target("avx2"))) static void emit(const VoxelSampler::Sums* sums, std::size_t n, Point* o) {
    const __m256i half_bits = _mm256_set1_epi64x(0x4330000000000000);  // 2^52: an integer below it in the mantissa
    const __m256d two52 = _mm256_set1_pd(4503599627370496.0);
    for (std::size_t i = 0; i < n; ++i) {
      const double* s = &sums[i].sx;
      const __m256d a = _mm256_load_pd(s);
      const __m256d cnt = _mm256_permute4x64_pd(a, 0xff);
      const __m128 xyz = _mm256_cvtpd_ps(_mm256_div_pd(a, cnt));
      const std::uint64_t h = static_cast<std::uint64_t>(s[3]) / 2;
      const __m256i num = _mm256_add_epi64(_mm256_load_si256(reinterpret_cast<const __m256i*>(s + 4)), _mm256_set1_epi64x(static_cast<std::int64_t>(h)));
      const __m256d numd = _mm256_sub_pd(_mm256_castsi256_pd(_mm256_or_si256(num, half_bits)), two52);
      const __m128i q = _mm256_cvttpd_epi32(_mm256_div_pd(numd, cnt));  // r, g, b, (alpha)
      const __m128i q8 = _mm_shuffle_epi8(q, _mm_setr_epi8(0, 4, 8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1));
      const __m128i rgba = _mm_or_si128(q8, _mm_cvtsi32_si128(static_cast<int>(0xff000000u)));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(o + i), _mm_blend_epi32(_mm_castps_si128(xyz), _mm_slli_si128(rgba, 12), 8));
    }
  }
};
#endif

void VoxelSampler::put(std::span<const Point> points) {
#if defined(__x86_64__) && defined(__GNUC__)
  if (!portable_ && __builtin_cpu_supports("avx2")) return SamplerKernels::put(*this, points);
#endif
  std::size_t n = used_;
  // The current block and the one before it: consecutive points of a depth image's row mostly
  // share a block, and its depth noise flips points between two.
  std::uint32_t blk = last_block_, blk2 = kEmpty;
  std::uint32_t* bidx = blk != kEmpty ? blocks_[blk].idx : nullptr;  // blocks_[blk].idx
  std::int32_t key[3] = {last_b_[0], last_b_[1], last_b_[2]}, key2[3] = {0, 0, 0};
  for (const Point& p : points) {
    std::int32_t ix, iy, iz;
    cells(p, invf_, ix, iy, iz);
    const std::int32_t b[3] = {ix >> 2, iy >> 2, iz >> 2};
    if (blk == kEmpty || b[0] != key[0] || b[1] != key[1] || b[2] != key[2]) {
      if (blk2 != kEmpty && b[0] == key2[0] && b[1] == key2[1] && b[2] == key2[2]) {
        std::swap(blk, blk2);
        std::swap(key, key2);
      } else {
        blk2 = blk, std::copy(key, key + 3, key2);
        blk = find_block(b[0], b[1], b[2]);
        std::copy(b, b + 3, key);
      }
      bidx = blocks_[blk].idx;  // blocks_ may have grown
    }
    const int local = (ix & 3) | (iy & 3) << 2 | (iz & 3) << 4;
    if (n >= sums_.size()) sums_.resize(sums_.size() * 2);
    std::uint32_t& slot = bidx[local];
    if (slot == kEmpty) {
      slot = static_cast<std::uint32_t>(n++);
      sums_[slot] = Sums{};
    }
    Sums& s = sums_[slot];
    s.sx += p.x;
    s.sy += p.y;
    s.sz += p.z;
    s.n += 1;
    s.sr += p.r;
    s.sg += p.g;
    s.sb += p.b;
  }
  used_ = n;
  last_block_ = blk;
  std::copy(key, key + 3, last_b_);
}

void VoxelSampler::close(Cloud& out) {
  emit(sums_.data(), used_, out);
  used_ = 0;
}

void VoxelSampler::emit(const Sums* sums, std::size_t n, Cloud& out) {
  out.resize(n);
#if defined(__x86_64__) && defined(__GNUC__)
  if (!portable_ && __builtin_cpu_supports("avx2")) return SamplerKernels::emit(sums, n, out.data());
#endif
  for (std::size_t i = 0; i < n; ++i) {
    const Sums& v = sums[i];
    const auto c = static_cast<std::uint32_t>(v.n);
    out[i] = {static_cast<float>(v.sx / v.n), static_cast<float>(v.sy / v.n), static_cast<float>(v.sz / v.n),
              mean8(v.sr, c), mean8(v.sg, c), mean8(v.sb, c), 255};
  }
}

void VoxelSampler::reset_blocks() {
  for (const Block& b : blocks_) block_slots_[b.slot].block = kEmpty;  // touch only the used entries
  blocks_.clear();
  if (block_slots_.empty()) block_slots_.assign(256, BlockSlot{0, 0, 0, kEmpty});
  last_block_ = kEmpty;
  if (block_cache_.empty()) block_cache_.resize(512);
  std::fill(block_cache_.begin(), block_cache_.end(), BlockSlot{INT32_MIN, INT32_MIN, INT32_MIN, kEmpty});
}

std::uint32_t VoxelSampler::find_block(std::int32_t bx, std::int32_t by, std::int32_t bz) {
  std::size_t mask = block_slots_.size() - 1;
  for (std::size_t s = mix(bx, by, bz) & mask;; s = (s + 1) & mask) {
    const BlockSlot& slot = block_slots_[s];
    if (slot.block == kEmpty) {
      const auto n = static_cast<std::uint32_t>(blocks_.size());
      Block& b = blocks_.emplace_back();
      b.bx = bx, b.by = by, b.bz = bz, b.slot = static_cast<std::uint32_t>(s);
      std::fill(std::begin(b.idx), std::end(b.idx), kEmpty);
      block_slots_[s] = {bx, by, bz, n};
      if (blocks_.size() * 2 > block_slots_.size()) {  // double and re-insert this call's blocks
        block_slots_.assign(block_slots_.size() * 2, BlockSlot{0, 0, 0, kEmpty});
        mask = block_slots_.size() - 1;
        for (std::uint32_t k = 0; k < blocks_.size(); ++k) {
          Block& o = blocks_[k];
          std::size_t t = mix(o.bx, o.by, o.bz) & mask;
          while (block_slots_[t].block != kEmpty) t = (t + 1) & mask;
          block_slots_[t] = {o.bx, o.by, o.bz, k};
          o.slot = static_cast<std::uint32_t>(t);
        }
      }
      return n;
    }
    if (slot.bx == bx && slot.by == by && slot.bz == bz) return slot.block;
  }
}

Cloud voxel_centroids(std::span<const Point> cloud, double voxel_m) {
  VoxelSampler sampler;
  Cloud out;
  sampler.sample(cloud, voxel_m, out);
  return out;
}

}  // namespace fovea
