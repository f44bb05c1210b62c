#include "fovea/common/sampling.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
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

/// Voxel-index hash with a full avalanche (MurmurHash3's fmix64): neighbouring voxels must not
/// land in neighbouring slots, or linear probing degrades into long chains.
inline std::uint64_t mix(std::int32_t x, std::int32_t y, std::int32_t z) {
  std::uint64_t h = (static_cast<std::uint64_t>(static_cast<std::uint32_t>(x)) << 32 | static_cast<std::uint32_t>(y)) ^
                    static_cast<std::uint64_t>(static_cast<std::uint32_t>(z)) * 0x9E3779B97F4A7C15ull;
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdull;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ull;
  return h ^ (h >> 33);
}

inline std::uint8_t mean8(std::uint64_t sum, std::uint64_t n) { return static_cast<std::uint8_t>((sum + n / 2) / n); }

}  // namespace

inline std::uint32_t VoxelSampler::find_or_insert(std::int32_t ix, std::int32_t iy, std::int32_t iz) {
  std::size_t s = mix(ix, iy, iz) & mask_;
  for (;;) {
    const Slot& slot = slots_[s];
    if (slot.idx == kEmpty) [[unlikely]]
      return insert(s, ix, iy, iz);
    if (slot.ix == ix && slot.iy == iy && slot.iz == iz) [[likely]]
      return slot.idx;
    s = (s + 1) & mask_;
  }
}

std::uint32_t VoxelSampler::insert(std::size_t s, std::int32_t ix, std::int32_t iy, std::int32_t iz) {
  const auto idx = static_cast<std::uint32_t>(sums_.size());
  slots_[s] = {ix, iy, iz, idx};
  sums_.push_back({0, 0, 0, 0, 0, 0, 0, static_cast<std::uint32_t>(s)});
  if (sums_.size() * 2 > slots_.size()) grow();
  return idx;
}

void VoxelSampler::grow() {
  // Double the table (load factor stays <= 0.5) and re-insert this call's voxels. The table keeps
  // its size for later calls, so a frame loop grows it once.
  std::vector<Slot> old(slots_.size() * 2, Slot{0, 0, 0, kEmpty});
  old.swap(slots_);
  mask_ = slots_.size() - 1;
  for (const Slot& o : old) {
    if (o.idx == kEmpty) continue;
    std::size_t s = mix(o.ix, o.iy, o.iz) & mask_;
    while (slots_[s].idx != kEmpty) s = (s + 1) & mask_;
    slots_[s] = o;
    sums_[o.idx].slot = static_cast<std::uint32_t>(s);
  }
}

void VoxelSampler::sample(std::span<const Point> cloud, double voxel_m, Cloud& out) {
  out.clear();
  if (!(voxel_m > 0) || cloud.empty()) {
    out.assign(cloud.begin(), cloud.end());
    return;
  }
  const float inv = static_cast<float>(1.0 / voxel_m);
  prepare();
  for (const Point& p : cloud) {
    std::int32_t ix, iy, iz;
    cells(p, inv, ix, iy, iz);
    Sums& v = sums_[find_or_insert(ix, iy, iz)];
    ++v.count;
    v.sx += p.x;
    v.sy += p.y;
    v.sz += p.z;
    v.sr += p.r;
    v.sg += p.g;
    v.sb += p.b;
  }
  emit(out, true);
}

void VoxelSampler::prepare() {
  if (slots_.empty()) {
    slots_.assign(1024, Slot{0, 0, 0, kEmpty});
    mask_ = slots_.size() - 1;
  }
  sums_.clear();
}

void VoxelSampler::emit(Cloud& out, bool clear_slots) {
  out.clear();
  out.reserve(sums_.size());
  for (const Sums& v : sums_) {
    const double n = v.count;
    out.push_back({static_cast<float>(v.sx / n), static_cast<float>(v.sy / n), static_cast<float>(v.sz / n),
                   mean8(v.sr, v.count), mean8(v.sg, v.count), mean8(v.sb, v.count), 255});
    if (clear_slots) slots_[v.slot].idx = kEmpty;  // leave the table empty for the next call, touching only used slots
  }
  sums_.clear();
}

void VoxelSampler::begin(double voxel_m) {
  inv_ = 1.0 / voxel_m;
  sums_.clear();
  for (const Block& b : blocks_) block_slots_[b.slot] = kEmpty;  // touch only the used entries
  blocks_.clear();
  if (block_slots_.empty()) block_slots_.assign(256, kEmpty);
  last_block_ = kEmpty;
}

std::uint32_t VoxelSampler::find_block(std::int32_t bx, std::int32_t by, std::int32_t bz) {
  std::size_t mask = block_slots_.size() - 1;
  for (std::size_t s = mix(bx, by, bz) & mask;; s = (s + 1) & mask) {
    const std::uint32_t i = block_slots_[s];
    if (i == kEmpty) {
      const auto n = static_cast<std::uint32_t>(blocks_.size());
      Block& b = blocks_.emplace_back();
      b.bx = bx, b.by = by, b.bz = bz, b.slot = static_cast<std::uint32_t>(s);
      std::fill(std::begin(b.idx), std::end(b.idx), kEmpty);
      block_slots_[s] = n;
      if (blocks_.size() * 2 > block_slots_.size()) {  // double and re-insert this call's blocks
        block_slots_.assign(block_slots_.size() * 2, kEmpty);
        mask = block_slots_.size() - 1;
        for (std::uint32_t k = 0; k < blocks_.size(); ++k) {
          std::size_t t = mix(blocks_[k].bx, blocks_[k].by, blocks_[k].bz) & mask;
          while (block_slots_[t] != kEmpty) t = (t + 1) & mask;
          block_slots_[t] = k;
          blocks_[k].slot = static_cast<std::uint32_t>(t);
        }
      }
      return n;
    }
    const Block& b = blocks_[i];
    if (b.bx == bx && b.by == by && b.bz == bz) return i;
  }
}

void VoxelSampler::add(double x, double y, double z, double sx, double sy, double sz, std::uint64_t sr,
                       std::uint64_t sg, std::uint64_t sb, std::uint32_t count) {
  auto cell = [this](double c) {
    return static_cast<std::int32_t>(std::floor(std::clamp(c * inv_, -2147483520.0, 2147483520.0)));
  };
  const std::int32_t ix = cell(x), iy = cell(y), iz = cell(z);
  const std::int32_t bx = ix >> 2, by = iy >> 2, bz = iz >> 2;
  if (!(last_block_ != kEmpty && last_b_[0] == bx && last_b_[1] == by && last_b_[2] == bz)) {
    last_block_ = find_block(bx, by, bz);
    last_b_[0] = bx, last_b_[1] = by, last_b_[2] = bz;
  }
  std::uint32_t& idx = blocks_[last_block_].idx[(ix & 3) | (iy & 3) << 2 | (iz & 3) << 4];
  if (idx == kEmpty) {
    idx = static_cast<std::uint32_t>(sums_.size());
    sums_.push_back({0, 0, 0, 0, 0, 0, 0, kEmpty});
  }
  Sums& v = sums_[idx];
  v.count += count;
  v.sx += sx;
  v.sy += sy;
  v.sz += sz;
  v.sr += sr;
  v.sg += sg;
  v.sb += sb;
}

void VoxelSampler::finish(Cloud& out) { emit(out, false); }  // its voxels are in blocks_, not the voxel hash

Cloud voxel_centroids(std::span<const Point> cloud, double voxel_m) {
  VoxelSampler sampler;
  Cloud out;
  sampler.sample(cloud, voxel_m, out);
  return out;
}

}  // namespace fovea
