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
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <limits>
#include <unordered_map>
#include <vector>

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
  /// is unstable, lowers that voxel's bound to its update time.
  void place(std::uint32_t id, const Eigen::Vector3f& p, bool unstable, std::int64_t update_ns) {
    std::uint32_t b = voxel_of_[id];
    const Eigen::Vector3i c = coords_of(p);
    if (b == kNone || coords_[b] != c) {
      if (b != kNone) take_out(id);
      b = voxel_at(c);
      voxel_of_[id] = b;
      slot_[id] = static_cast<std::uint32_t>(ids_[b].size());
      ids_[b].push_back(id);
    }
    if (unstable && update_ns < bound_[b]) bound_[b] = update_ns;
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
  void clear() {
    ids_.clear();
    coords_.clear();
    bound_.clear();
    lookup_.clear();
    voxel_of_.clear();
    slot_.clear();
  }

 private:
  static std::uint64_t hash_key(const Eigen::Vector3i& c) {
    auto u = [](int v) { return static_cast<std::uint64_t>(static_cast<std::uint32_t>(v + (1 << 20)) & 0x1fffff); };
    return u(c.x()) | (u(c.y()) << 21) | (u(c.z()) << 42);
  }
  std::uint32_t voxel_at(const Eigen::Vector3i& c) {
    const auto [it, fresh] = lookup_.try_emplace(hash_key(c), static_cast<std::uint32_t>(ids_.size()));
    if (fresh) {
      ids_.emplace_back();
      coords_.push_back(c);
      bound_.push_back(kNoBound);
    }
    return it->second;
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
  std::vector<std::uint32_t> voxel_of_, slot_;   ///< per surfel: its voxel and its place in the voxel's ids
};

}  // namespace fovea::server::fusion::detail
