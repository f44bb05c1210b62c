#pragma once
// A spatial index of the live map's surfels (fusion/ only): the world is cut into cubes of
// kVoxelM metres (voxels; not the index map's per-pixel blocks), each holding the ids (indices into
// the surfel array) of the surfels whose position lies in it, found through a hash of the voxel's
// integer coordinates. Per voxel also a lower bound on the last-update time of its unstable surfels,
// so the expiry of unstable surfels outside the view visits only voxels where one may be due.
//
// SurfelMap keeps it exact: a new surfel is inserted, a surfel that changed (updated, merged into,
// penalized) is re-checked (moved when its position left its voxel; the bound lowered when it is
// unstable), a removed one is erased and the surfel that the swap-remove moves into its slot is
// relabelled. All of that is O(surfels touched); the per-frame cull is O(voxels).
//
// compact() gives the order in which SurfelMap re-sorts its surfels (voxels in Morton order of their
// coordinates, a voxel's surfels in their old order) and relabels itself to match: afterwards every
// voxel's ids are one ascending contiguous range, so what the camera sees is contiguous in memory.
#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <unordered_map>
#include <vector>

#include "../../../common/src/codec/morton.hpp"
#include "parallel.hpp"

namespace fovea::server::fusion::detail {

class VoxelIndex {
 public:
  static constexpr float kVoxelM = 0.25f;  ///< edge of a voxel, metres
  static constexpr std::uint32_t kNone = ~std::uint32_t{0};
  static constexpr std::int64_t kNoBound = std::numeric_limits<std::int64_t>::max();

  /// Integer voxel coordinates of a position (clamped far outside any room).
  static Eigen::Vector3i coords_of(const Eigen::Vector3f& p) {
    Eigen::Vector3i c;
    for (int a = 0; a < 3; ++a) {
      const float f = std::floor(p[a] * (1.f / kVoxelM));
      c[a] = !(f > -1e6f) ? -1'000'000 : f >= 1e6f ? 1'000'000 : static_cast<int>(f);  // NaN: the low end
    }
    return c;
  }

  std::size_t voxels() const { return ids_.size(); }
  const std::vector<std::uint32_t>& ids(std::uint32_t b) const { return ids_[b]; }
  const Eigen::Vector3i& coords(std::uint32_t b) const { return coords_[b]; }
  /// Lower bound on the update time of the voxel's unstable surfels (kNoBound: none).
  std::int64_t unstable_bound(std::uint32_t b) const { return bound_[b]; }
  std::vector<std::int64_t>& bounds() { return bound_; }
  std::uint32_t voxel_of(std::uint32_t id) const { return voxel_of_[id]; }

  /// The surfel array grew to n: the new ids are in no voxel yet (insert them with place()).
  void grow(std::size_t n) {
    voxel_of_.resize(n, kNone);
    slot_.resize(n, 0);
  }
  /// Puts surfel `id` (position p) into its voxel (moving it when it left the one it was in); when it
  /// is unstable, lowers that voxel's bound to its update time. True when it changed voxels.
  bool place(std::uint32_t id, const Eigen::Vector3f& p, bool unstable, std::int64_t update_ns) {
    std::uint32_t b = voxel_of_[id];
    const Eigen::Vector3i c = coords_of(p);
    const bool moved = b == kNone || coords_[b] != c;
    if (moved) {
      if (b != kNone) take_out(id);
      b = voxel_at(c);
      voxel_of_[id] = b;
      slot_[id] = static_cast<std::uint32_t>(ids_[b].size());
      ids_[b].push_back(id);
    }
    if (unstable && update_ns < bound_[b]) bound_[b] = update_ns;
    return moved;
  }
  /// Whether place() would move surfel `id` (in no voxel yet, or its position p left its voxel).
  /// Read-only: safe from several threads at once.
  bool must_move(std::uint32_t id, const Eigen::Vector3f& p) const {
    const std::uint32_t b = voxel_of_[id];
    return b == kNone || coords_[b] != coords_of(p);
  }
  /// Lowers the bound of the voxel of surfel `id` (which stays there) to update_ns: what place()
  /// does for an unstable surfel that does not move, safe from several threads at once.
  void lower_bound_shared(std::uint32_t id, std::int64_t update_ns) {
    std::atomic_ref<std::int64_t> a(bound_[voxel_of_[id]]);
    std::int64_t cur = a.load(std::memory_order_relaxed);
    while (update_ns < cur && !a.compare_exchange_weak(cur, update_ns, std::memory_order_relaxed)) {
    }
  }
  /// Surfel `id` is removed and the last one (`last`, ≥ id) moves into its slot.
  void remove_swap(std::uint32_t id, std::uint32_t last) {
    take_out(id);
    if (id != last) {
      const std::uint32_t b = voxel_of_[last];
      voxel_of_[id] = b;
      slot_[id] = slot_[last];
      if (b != kNone) ids_[b][slot_[id]] = id;
    }
    voxel_of_.pop_back();
    slot_.pop_back();
  }
  /// The permutation that puts the surfels in voxel order (perm[new id] = old id; every surfel must be
  /// in a voxel), after which the index describes the surfels as permuted: voxel by voxel in Morton
  /// order, each voxel's ids ascending and contiguous, empty voxels dropped. The voxels' ids are
  /// sorted on `threads` threads.
  std::vector<std::uint32_t> compact(int threads = 1) {
    std::vector<std::pair<std::uint64_t, std::uint32_t>> order;  // Morton code, voxel
    order.reserve(ids_.size());
    for (std::uint32_t b = 0; b < static_cast<std::uint32_t>(ids_.size()); ++b)
      if (!ids_[b].empty()) order.emplace_back(morton(coords_[b]), b);
    std::sort(order.begin(), order.end());
    parallel_for(threads, ids_.size(), [&](std::size_t b, std::size_t e) {
      for (std::size_t k = b; k < e; ++k)
        if (!std::is_sorted(ids_[k].begin(), ids_[k].end())) std::sort(ids_[k].begin(), ids_[k].end());
    }, 256);
    std::vector<std::uint32_t> perm;
    perm.reserve(voxel_of_.size());
    std::vector<std::vector<std::uint32_t>> ids;
    std::vector<Eigen::Vector3i> coords;
    std::vector<std::int64_t> bound;
    ids.reserve(order.size()), coords.reserve(order.size()), bound.reserve(order.size());
    lookup_.clear();
    last_ = kNone;
    for (const auto& [code, b] : order) {
      std::vector<std::uint32_t>& v = ids_[b];
      const auto nb = static_cast<std::uint32_t>(ids.size());
      for (std::size_t k = 0; k < v.size(); ++k) {
        const auto id = static_cast<std::uint32_t>(perm.size());
        perm.push_back(v[k]);
        v[k] = id;
      }
      lookup_.emplace(hash_key(coords_[b]), nb);
      ids.push_back(std::move(v));
      coords.push_back(coords_[b]);
      bound.push_back(bound_[b]);
    }
    for (std::uint32_t b = 0; b < static_cast<std::uint32_t>(ids.size()); ++b)
      for (std::size_t k = 0; k < ids[b].size(); ++k) voxel_of_[ids[b][k]] = b, slot_[ids[b][k]] = static_cast<std::uint32_t>(k);
    ids_ = std::move(ids), coords_ = std::move(coords), bound_ = std::move(bound);
    return perm;
  }
  void clear() {
    ids_.clear();
    coords_.clear();
    bound_.clear();
    lookup_.clear();
    last_ = kNone;
    voxel_of_.clear();
    slot_.clear();
  }

 private:
  static std::uint64_t hash_key(const Eigen::Vector3i& c) {
    auto u = [](int v) { return static_cast<std::uint64_t>(static_cast<std::uint32_t>(v + (1 << 20)) & 0x1fffff); };
    return u(c.x()) | (u(c.y()) << 21) | (u(c.z()) << 42);
  }
  /// Interleaved bits of the coordinates (21 each, as the codec's octree keys), so that nearby
  /// voxels get nearby codes.
  static std::uint64_t morton(const Eigen::Vector3i& c) {
    auto u = [](int v) { return static_cast<std::uint32_t>(v + (1 << 20)) & 0x1fffff; };
    return codec::detail::morton_encode(u(c.x()), u(c.y()), u(c.z()));
  }
  std::uint32_t voxel_at(const Eigen::Vector3i& c) {
    if (last_ != kNone && coords_[last_] == c) return last_;  // new surfels come in runs of one voxel
    const auto [it, fresh] = lookup_.try_emplace(hash_key(c), static_cast<std::uint32_t>(ids_.size()));
    if (fresh) {
      ids_.emplace_back();
      coords_.push_back(c);
      bound_.push_back(kNoBound);
    }
    return last_ = it->second;
  }
  void take_out(std::uint32_t id) {
    const std::uint32_t b = voxel_of_[id];
    if (b == kNone) return;
    std::vector<std::uint32_t>& v = ids_[b];
    const std::uint32_t s = slot_[id];
    const std::uint32_t moved = v.back();
    v[s] = moved;
    slot_[moved] = s;
    v.pop_back();
    voxel_of_[id] = kNone;
  }

  std::vector<std::vector<std::uint32_t>> ids_;  ///< per voxel its surfels (any order)
  std::vector<Eigen::Vector3i> coords_;          ///< per voxel
  std::vector<std::int64_t> bound_;              ///< per voxel (see unstable_bound)
  std::unordered_map<std::uint64_t, std::uint32_t> lookup_;
  std::uint32_t last_ = kNone;                   ///< the voxel voxel_at() found last
  std::vector<std::uint32_t> voxel_of_, slot_;   ///< per surfel: its voxel and its place in the voxel's ids
};

}  // namespace fovea::server::fusion::detail
