#include "fovea/common/sampling.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#include <xmmintrin.h>
#include <utility>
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
  sums_[0] = Sums{};
}

void VoxelSampler::put(std::span<const Point> points) {
  // A new voxel takes the zeroed entry sums_[n] past the last one without a branch: about one point
  // in five starts a voxel, too often and too irregularly for a branch to be predicted.
  std::size_t n = used_;
  Sums* sums = sums_.data();
  // The current block and the one before it: consecutive points of a depth image's row mostly
  // share a block, and its depth noise flips points between two.
  std::uint32_t blk = last_block_, blk2 = kEmpty;
  std::uint32_t* bidx = blk != kEmpty ? blocks_[blk].idx : nullptr;  // blocks_[blk].idx
#if defined(__SSE2__)
  const __m128 inv = _mm_set1_ps(invf_);
  const __m128 lo = _mm_set1_ps(-2147483520.f), hi = _mm_set1_ps(2147483520.f);
  const __m128 xyz = _mm_castsi128_ps(_mm_setr_epi32(-1, -1, -1, 0));
  const __m128i weights = _mm_setr_epi16(1, 0, 4, 0, 16, 0, 0, 0);
  __m128i key = _mm_setr_epi32(last_b_[0], last_b_[1], last_b_[2], 0), key2 = key;
#else
  const float inv = invf_;
  std::int32_t key[3] = {last_b_[0], last_b_[1], last_b_[2]}, key2[3] = {0, 0, 0};
#endif
  for (const Point& p : points) {
#if defined(__SSE2__)
    // A large map streams from memory, faster than this VM's hardware prefetch brings it.
    _mm_prefetch(reinterpret_cast<const char*>(reinterpret_cast<std::uintptr_t>(&p) + 1024), _MM_HINT_T0);
    // cells() on the point's three coordinates at once (the colour lane zeroed), then the block
    // (index >> 2 an axis) compared in one instruction and the voxel within it (index & 3 an axis).
    const __m128 v = _mm_mul_ps(_mm_and_ps(_mm_loadu_ps(&p.x), xyz), inv);
    const __m128 c = _mm_min_ps(_mm_max_ps(v, lo), hi);
    __m128i t = _mm_cvttps_epi32(c);
    t = _mm_add_epi32(t, _mm_castps_si128(_mm_cmpgt_ps(_mm_cvtepi32_ps(t), c)));
    const __m128i b = _mm_srai_epi32(t, 2);
    if (_mm_movemask_epi8(_mm_cmpeq_epi32(b, key)) != 0xffff || blk == kEmpty) [[unlikely]] {
      if (blk2 != kEmpty && _mm_movemask_epi8(_mm_cmpeq_epi32(b, key2)) == 0xffff) {
        std::swap(blk, blk2);
        std::swap(key, key2);
      } else {
        blk2 = blk, key2 = key;
        blk = find_block(_mm_cvtsi128_si32(b), _mm_cvtsi128_si32(_mm_shuffle_epi32(b, 0x55)),
                         _mm_cvtsi128_si32(_mm_shuffle_epi32(b, 0xaa)));
        key = b;
      }
      bidx = blocks_[blk].idx;  // blocks_ may have grown
    }
    const __m128i m = _mm_madd_epi16(_mm_and_si128(t, _mm_set1_epi32(3)), weights);  // ix&3, 4(iy&3), 16(iz&3), 0
    const __m128i m2 = _mm_add_epi32(m, _mm_shuffle_epi32(m, _MM_SHUFFLE(1, 0, 3, 2)));
    const int local = _mm_cvtsi128_si32(_mm_add_epi32(m2, _mm_shuffle_epi32(m2, _MM_SHUFFLE(2, 3, 0, 1))));
#else
    std::int32_t ix, iy, iz;
    cells(p, inv, ix, iy, iz);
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
#endif
    if (n + 2 > sums_.size()) [[unlikely]] {
      sums_.resize(sums_.size() * 2);
      sums = sums_.data();
    }
    std::uint32_t& slot = bidx[local];
    const bool fresh = slot == kEmpty;
    const std::uint32_t idx = fresh ? static_cast<std::uint32_t>(n) : slot;
    slot = idx;
    n += fresh;
    sums[n] = Sums{};
    Sums& s = sums[idx];
    ++s.count;
    s.sx += p.x;
    s.sy += p.y;
    s.sz += p.z;
    s.sr += p.r;
    s.sg += p.g;
    s.sb += p.b;
  }
  used_ = n;
  last_block_ = blk;
#if defined(__SSE2__)
  last_b_[0] = _mm_cvtsi128_si32(key), last_b_[1] = _mm_cvtsi128_si32(_mm_shuffle_epi32(key, 0x55)),
  last_b_[2] = _mm_cvtsi128_si32(_mm_shuffle_epi32(key, 0xaa));
#else
  std::copy(key, key + 3, last_b_);
#endif
}

void VoxelSampler::close(Cloud& out) {
  emit(sums_.data(), used_, out);
  used_ = 0;
}

void VoxelSampler::emit(const Sums* sums, std::size_t n, Cloud& out) {
  out.resize(n);
  Point* o = out.data();
  for (std::size_t i = 0; i < n; ++i) {
    const Sums& v = sums[i];
    const double c = v.count;
#if defined(__SSE2__)
    // The same correctly rounded quotients as sx / c, ..., mean8(), two to a division (the colour
    // sums plus n/2 are integers below 2^53, exact in double).
    const __m128d cc = _mm_set1_pd(c);
    const auto h = v.count / 2;
    const __m128d xy = _mm_div_pd(_mm_setr_pd(v.sx, v.sy), cc);
    const __m128d zr = _mm_div_pd(_mm_setr_pd(v.sz, static_cast<double>(v.sr + h)), cc);
    const __m128d gb = _mm_div_pd(_mm_setr_pd(static_cast<double>(v.sg + h), static_cast<double>(v.sb + h)), cc);
    o[i] = {static_cast<float>(_mm_cvtsd_f64(xy)), static_cast<float>(_mm_cvtsd_f64(_mm_unpackhi_pd(xy, xy))),
            static_cast<float>(_mm_cvtsd_f64(zr)), static_cast<std::uint8_t>(_mm_cvtsd_f64(_mm_unpackhi_pd(zr, zr))),
            static_cast<std::uint8_t>(_mm_cvtsd_f64(gb)), static_cast<std::uint8_t>(_mm_cvtsd_f64(_mm_unpackhi_pd(gb, gb))),
            255};
#else
    o[i] = {static_cast<float>(v.sx / c), static_cast<float>(v.sy / c), static_cast<float>(v.sz / c),
            mean8(v.sr, v.count), mean8(v.sg, v.count), mean8(v.sb, v.count), 255};
#endif
  }
}

void VoxelSampler::reset_blocks() {
  for (const Block& b : blocks_) block_slots_[b.slot].block = kEmpty;  // touch only the used entries
  blocks_.clear();
  if (block_slots_.empty()) block_slots_.assign(256, BlockSlot{0, 0, 0, kEmpty});
  last_block_ = kEmpty;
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
