// Embree 3 implementation of LiveRaycaster (see the header for the structure).
//
// State between commits: a key table (open addressing, linear probing, tombstones: key → block and
// slot; a slot with kInDelta is in the block's delta layer), one Block per cell ever occupied, and
// the current view. A block's discs live in the immutable BlockView that was last built: its base
// BlockScene, the mask of base slots no longer in the set, and its delta BlockScene (Embree reads
// them in place). A commit that changes a block copies its mask and its delta discs once into the
// block's edit arrays, edits them there (removal from the base = a mask bit; from the delta = a
// hole; a changed base disc is masked and added to the delta) and builds a new BlockView: a new
// delta grid, or, once the delta outgrows its share, a new base with the delta folded in. The
// previous BlockView stays alive as long as a view holds it.
//
// A commit runs in three passes: (1) validation: every key is looked up once (new keys get a
// placeholder entry) and marked, so that a bad DiscChanges is rejected before anything changed;
// (2) edits: removals, then upserts, into the blocks' masks and deltas; (3) per changed block a new
// delta grid or a folded base, and a new top-level scene over the blocks.
#include "fovea/server/gaze/live_raycaster.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <new>
#include <limits>
#include <stdexcept>
#include <string>
#include <thread>
#include <unordered_map>
#include <vector>

#include <sys/mman.h>

#include "embree_util.hpp"

namespace fovea::server {
namespace {

using Clock = std::chrono::steady_clock;
using embree::check;
using embree::GeometryPtr;
using embree::ScenePtr;

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

constexpr std::uint64_t kEmptyKey = std::numeric_limits<std::uint64_t>::max();
constexpr std::uint64_t kTombKey = kEmptyKey - 1;
constexpr std::uint32_t kNoBlock = std::numeric_limits<std::uint32_t>::max();  ///< disc not in the scene
constexpr std::uint32_t kPending = kNoBlock - 1;  ///< new key, placed by the edit pass
constexpr std::uint32_t kMark = 1u << 31;         ///< in Entry::slot: seen in this commit
constexpr std::uint32_t kInDelta = 1u << 30;      ///< in Entry::slot and hit slots: the block's delta layer
constexpr std::size_t kNone = std::numeric_limits<std::size_t>::max();

/// key → (block, slot). Indices of entries stay valid until the next reserve() that rehashes
/// (erasing leaves a tombstone, inserting fills an empty or tombstone entry).
class KeyTable {
 public:
  struct Entry {
    std::uint64_t key;
    std::uint32_t block, slot;
  };

  KeyTable() { rehash(1024); }
  std::size_t size() const { return size_; }

  /// Room for `extra` more inserts without a rehash (load ≤ 0.7 counting tombstones).
  void reserve(std::size_t extra) {
    if ((size_ + tombs_ + extra) * 10 <= capacity_ * 7) return;
    std::size_t cap = capacity_;
    while ((size_ + extra) * 2 > cap) cap *= 2;  // load ≤ 0.5 right after a rehash
    rehash(cap);
  }
  void prefetch(std::uint64_t key) const { __builtin_prefetch(&entries_[home(key)]); }
  std::size_t find(std::uint64_t key) const {
    for (std::size_t i = home(key);; i = (i + 1) & mask_) {
      if (entries_[i].key == key) return i;
      if (entries_[i].key == kEmptyKey) return kNone;
    }
  }
  /// `key` must be absent and room reserved.
  std::size_t insert(std::uint64_t key, std::uint32_t block, std::uint32_t slot) {
    for (std::size_t i = home(key);; i = (i + 1) & mask_) {
      Entry& e = entries_[i];
      if (e.key == kEmptyKey || e.key == kTombKey) {
        if (e.key == kTombKey) --tombs_;
        e = {key, block, slot};
        ++size_;
        return i;
      }
    }
  }
  void prefetch_at(std::size_t i) const { __builtin_prefetch(&entries_[i], 1); }
  void erase_at(std::size_t i) {
    entries_[i].key = kTombKey;
    --size_;
    ++tombs_;
  }
  Entry& at(std::size_t i) { return entries_[i]; }

 private:
  std::size_t home(std::uint64_t key) const { return static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_); }
  void rehash(std::size_t cap) {
    EntryArray old = std::move(entries_);
    const std::size_t old_cap = capacity_;
    entries_ = allocate(cap);
    capacity_ = cap;
    for (std::size_t i = 0; i < cap; ++i) entries_[i] = Entry{kEmptyKey, 0, 0};
    mask_ = cap - 1;
    shift_ = 64 - static_cast<unsigned>(std::countr_zero(cap));
    size_ = tombs_ = 0;
    for (std::size_t i = 0; i < old_cap; ++i)
      if (old[i].key != kEmptyKey && old[i].key != kTombKey) insert(old[i].key, old[i].block, old[i].slot);
  }
  struct Free {
    void operator()(Entry* p) const { std::free(p); }
  };
  using EntryArray = std::unique_ptr<Entry[], Free>;
  /// Large tables on transparent huge pages: the lookups are random, and with 4 KiB pages nearly
  /// each one also misses the TLB.
  static EntryArray allocate(std::size_t n) {
    constexpr std::size_t kHuge = std::size_t{2} << 20;
    const std::size_t bytes = (n * sizeof(Entry) + kHuge - 1) / kHuge * kHuge;
    void* p = std::aligned_alloc(kHuge, bytes);
    if (!p) throw std::bad_alloc();
    ::madvise(p, bytes, MADV_HUGEPAGE);  // a hint: without it the table works the same, slower
    return EntryArray(static_cast<Entry*>(p));
  }

  EntryArray entries_;
  std::size_t capacity_ = 0, mask_ = 0, size_ = 0, tombs_ = 0;
  unsigned shift_ = 64;
};

/// One block's discs (slot i: keys[i], verts[4i..4i+3] = centre and radius, normals[3i..3i+2]).
/// A removed disc leaves a hole (key kEmptyKey) that the next disc added to the block fills, so
/// that no other disc moves and the key table needs no update but the removed key's own.
struct BlockData {
  std::vector<std::uint64_t> keys;
  std::vector<float> verts;
  std::vector<float> normals;
  std::vector<std::uint32_t> holes;

  std::size_t slots() const { return keys.size(); }
  std::size_t size() const { return keys.size() - holes.size(); }
  void set(std::size_t slot, std::uint64_t key, const Disc& d) {
    keys[slot] = key;
    float* v = &verts[4 * slot];
    v[0] = d.center.x(), v[1] = d.center.y(), v[2] = d.center.z(), v[3] = d.radius_m;
    float* n = &normals[3 * slot];
    n[0] = d.normal.x(), n[1] = d.normal.y(), n[2] = d.normal.z();
  }
  std::uint32_t append(std::uint64_t key, const Disc& d) {
    std::size_t slot;
    if (!holes.empty()) {
      slot = holes.back();
      holes.pop_back();
    } else {
      slot = keys.size();
      keys.push_back(key);
      verts.resize(verts.size() + 4);
      normals.resize(normals.size() + 3);
    }
    set(slot, key, d);
    return static_cast<std::uint32_t>(slot);
  }
  void remove(std::size_t slot) {
    keys[slot] = kEmptyKey;
    holes.push_back(static_cast<std::uint32_t>(slot));
  }
};

struct Device {
  embree::DevicePtr handle;
};

/// Immutable once built: a block's discs and a uniform grid over their bounding box (each disc
/// listed in every cell its own box overlaps; compressed rows: cell c holds items[start[c] ..
/// start[c + 1])). Building it is a counting sort, linear in the block's discs.
struct BlockScene {
  BlockData data;
  Eigen::Vector3f lo, hi;  ///< bounding box of the discs (padded)
  int res[3] = {1, 1, 1};
  Eigen::Vector3f cell_inv;  ///< cells per metre along each axis
  std::vector<std::uint32_t> start;
  std::vector<std::uint32_t> items;
};

/// Half-extent of an oriented disc's bounding box along each axis: r·√(1 − n_a²) for unit n.
Eigen::Vector3f disc_extent(const float* v, const float* n) {
  const Eigen::Vector3f unit = Eigen::Vector3f(n[0], n[1], n[2]).normalized();
  const Eigen::Vector3f e = (Eigen::Vector3f::Ones() - unit.cwiseAbs2()).cwiseMax(0.f).cwiseSqrt() * v[3];
  return e + Eigen::Vector3f::Constant(1e-5f + 1e-4f * v[3]);  // conservative for rounding
}

std::shared_ptr<const BlockScene> build_grid(BlockData data, float cell_m) {
  auto bs = std::make_shared<BlockScene>();
  const std::size_t n = data.slots();
  std::vector<Eigen::Vector3f> ext(n);
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity()), hi = -lo;
  for (std::size_t i = 0; i < n; ++i) {
    if (data.keys[i] == kEmptyKey) continue;
    const float* v = &data.verts[4 * i];
    ext[i] = disc_extent(v, &data.normals[3 * i]);
    const Eigen::Vector3f c(v[0], v[1], v[2]);
    lo = lo.cwiseMin(c - ext[i]), hi = hi.cwiseMax(c + ext[i]);
  }
  bs->lo = lo, bs->hi = hi;
  std::size_t cells = 1;
  for (int a = 0; a < 3; ++a) {
    const float extent = hi[a] - lo[a];
    bs->res[a] = std::clamp(static_cast<int>(std::ceil(extent / cell_m)), 1, 64);
    bs->cell_inv[a] = static_cast<float>(bs->res[a]) / std::max(extent, 1e-6f);
    cells *= static_cast<std::size_t>(bs->res[a]);
  }
  auto index = [&](const Eigen::Vector3f& p, int a) {
    return std::clamp(static_cast<int>((p[a] - lo[a]) * bs->cell_inv[a]), 0, bs->res[a] - 1);
  };
  std::vector<std::array<int, 6>> range(n);  // per disc: first and last cell along x, y, z
  bs->start.assign(cells + 1, 0);
  for (std::size_t i = 0; i < n; ++i) {
    auto& r = range[i];
    if (data.keys[i] == kEmptyKey) {
      r = {0, -1, 0, -1, 0, -1};  // a hole: in no cell
      continue;
    }
    const float* v = &data.verts[4 * i];
    const Eigen::Vector3f c(v[0], v[1], v[2]);
    for (int a = 0; a < 3; ++a) r[2 * a] = index(c - ext[i], a), r[2 * a + 1] = index(c + ext[i], a);
    for (int z = r[4]; z <= r[5]; ++z)
      for (int y = r[2]; y <= r[3]; ++y)
        for (int x = r[0]; x <= r[1]; ++x) ++bs->start[(static_cast<std::size_t>(z) * bs->res[1] + y) * bs->res[0] + x + 1];
  }
  for (std::size_t c = 0; c < cells; ++c) bs->start[c + 1] += bs->start[c];
  bs->items.resize(bs->start[cells]);
  std::vector<std::uint32_t> fill(bs->start.begin(), bs->start.end() - 1);
  for (std::size_t i = 0; i < n; ++i) {
    const auto& r = range[i];
    for (int z = r[4]; z <= r[5]; ++z)
      for (int y = r[2]; y <= r[3]; ++y)
        for (int x = r[0]; x <= r[1]; ++x)
          bs->items[fill[(static_cast<std::size_t>(z) * bs->res[1] + y) * bs->res[0] + x]++] = static_cast<std::uint32_t>(i);
  }
  bs->data = std::move(data);
  return bs;
}

/// Embree's oriented-disc test (two-sided; t = (c − o)·n / d·n, hit when |o + t·d − c| ≤ r) for a
/// unit direction d; the nearest hit in (tnear, t_best] replaces t_best.
inline bool hit_disc(const float* v, const float* n, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float tnear,
                     float& t_best) {
  const Eigen::Vector3f c0(v[0] - o.x(), v[1] - o.y(), v[2] - o.z());
  const float dn = d.x() * n[0] + d.y() * n[1] + d.z() * n[2];
  if (dn == 0.f) return false;
  const float t = (c0.x() * n[0] + c0.y() * n[1] + c0.z() * n[2]) / dn;
  if (!(t >= tnear && t <= t_best)) return false;
  if ((c0 - t * d).squaredNorm() > v[3] * v[3]) return false;
  t_best = t;
  return true;
}

/// Walks the block's grid along the ray (3D DDA) from where it enters the box, testing each
/// cell's discs, and stops once the nearest hit so far lies before the current cell's exit.
/// Returns the slot of the nearest disc hit in (tnear, tfar] (tfar updated), or −1.
std::int64_t intersect_block(const BlockScene& b, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float tnear,
                             float& tfar, const std::uint64_t* mask = nullptr) {
  float t0 = tnear, t1 = tfar;
  for (int a = 0; a < 3; ++a) {
    const float inv = 1.f / d[a];  // ±inf on an axis the ray does not move along
    float ta = (b.lo[a] - o[a]) * inv, tb = (b.hi[a] - o[a]) * inv;
    if (ta > tb) std::swap(ta, tb);
    if (std::isnan(ta) || std::isnan(tb)) {  // d[a] = 0 and o on a face: inside iff within the slab
      if (o[a] < b.lo[a] || o[a] > b.hi[a]) return -1;
      continue;
    }
    t0 = std::max(t0, ta), t1 = std::min(t1, tb);
  }
  if (t0 > t1) return -1;
  const Eigen::Vector3f p = o + t0 * d;
  int cell[3], step[3];
  float t_next[3], t_delta[3];
  for (int a = 0; a < 3; ++a) {
    cell[a] = std::clamp(static_cast<int>((p[a] - b.lo[a]) * b.cell_inv[a]), 0, b.res[a] - 1);
    const float size = 1.f / b.cell_inv[a];
    if (d[a] > 0) {
      step[a] = 1, t_delta[a] = size / d[a];
      t_next[a] = t0 + (b.lo[a] + static_cast<float>(cell[a] + 1) * size - p[a]) / d[a];
    } else if (d[a] < 0) {
      step[a] = -1, t_delta[a] = -size / d[a];
      t_next[a] = t0 + (b.lo[a] + static_cast<float>(cell[a]) * size - p[a]) / d[a];
    } else {
      step[a] = 0, t_delta[a] = t_next[a] = std::numeric_limits<float>::infinity();
    }
  }
  std::int64_t best = -1;
  for (;;) {
    const std::size_t c = (static_cast<std::size_t>(cell[2]) * b.res[1] + cell[1]) * b.res[0] + cell[0];
    for (std::uint32_t k = b.start[c]; k < b.start[c + 1]; ++k) {
      const std::uint32_t i = b.items[k];
      if (mask && (mask[i >> 6] >> (i & 63) & 1)) continue;  // no longer in the set
      if (hit_disc(&b.data.verts[4 * i], &b.data.normals[3 * i], o, d, tnear, tfar)) best = i;
    }
    const int a = t_next[0] < t_next[1] ? (t_next[0] < t_next[2] ? 0 : 2) : (t_next[1] < t_next[2] ? 1 : 2);
    const float exit = t_next[a];
    if (best >= 0 && tfar <= exit) break;  // every later cell is beyond the hit
    if (exit > t1) break;
    cell[a] += step[a];
    if (cell[a] < 0 || cell[a] >= b.res[a]) break;
    t_next[a] += t_delta[a];
  }
  return best;
}

/// A block as one view sees it (immutable): the base grid, the base slots that are no longer in
/// the set (a bit mask, null when none), and a small delta grid of the discs added or changed since
/// the base was built (null when none). A commit that touches a block copies only its mask and its
/// delta; the base is rebuilt (the delta folded into it) once the delta outgrows its share.
struct BlockView {
  std::shared_ptr<const BlockScene> base, delta;
  std::shared_ptr<const std::vector<std::uint64_t>> mask;
  Eigen::Vector3f lo, hi;  ///< bounds of base and delta
  std::size_t discs = 0;   ///< in the set
  std::size_t masked = 0;  ///< base slots masked out
};

struct Block {
  std::shared_ptr<const BlockView> built;  ///< null while empty
  // While a commit changes it: its delta discs and its base mask, edited in copies.
  BlockData delta;
  std::vector<std::uint64_t> mask;
  std::size_t masked = 0;
  bool editing = false;
};

/// Embree's intersect context, extended by the slot that was hit (the callbacks see it).
struct HitContext {
  RTCIntersectContext embree;
  std::uint32_t block = 0, slot = 0;
};

/// One committed disc set: an Embree scene of one user geometry whose primitives are the blocks.
/// Members are released in reverse order: the scene before the blocks, the device last.
class View final : public GazeCaster {
 public:
  std::shared_ptr<const Device> device;
  std::vector<std::shared_ptr<const BlockView>> blocks;  ///< index = primID in `top`
  ScenePtr top;
  std::size_t discs = 0;

  std::size_t size() const override { return discs; }

  static void bounds(const RTCBoundsFunctionArguments* args) {
    const auto* view = static_cast<const View*>(args->geometryUserPtr);
    const BlockView& b = *view->blocks[args->primID];
    *args->bounds_o = RTCBounds{b.lo.x(), b.lo.y(), b.lo.z(), 0.f, b.hi.x(), b.hi.y(), b.hi.z(), 0.f};
  }
  /// The nearest disc of block b hit in (tnear, tfar] (tfar updated): its slot, kInDelta set when it
  /// is in the delta layer; −1 when none.
  static std::int64_t intersect(const BlockView& b, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float tnear,
                                float& tfar) {
    std::int64_t slot = -1;
    if (b.base) slot = intersect_block(*b.base, o, d, tnear, tfar, b.mask ? b.mask->data() : nullptr);
    if (b.delta) {
      const std::int64_t in_delta = intersect_block(*b.delta, o, d, tnear, tfar);
      if (in_delta >= 0) slot = in_delta | kInDelta;
    }
    return slot;
  }
  static const BlockData& data_of(const BlockView& b, std::int64_t slot) {
    return (slot & kInDelta) ? b.delta->data : b.base->data;
  }
  static void intersect(const RTCIntersectFunctionNArguments* args) {
    if (args->N != 1 || !args->valid[0]) return;
    const auto* view = static_cast<const View*>(args->geometryUserPtr);
    auto* rh = reinterpret_cast<RTCRayHit*>(args->rayhit);
    const Eigen::Vector3f o(rh->ray.org_x, rh->ray.org_y, rh->ray.org_z), d(rh->ray.dir_x, rh->ray.dir_y, rh->ray.dir_z);
    float tfar = rh->ray.tfar;
    const BlockView& b = *view->blocks[args->primID];
    const std::int64_t slot = intersect(b, o, d, rh->ray.tnear, tfar);
    if (slot < 0) return;
    rh->ray.tfar = tfar;
    rh->hit.geomID = args->geomID;
    rh->hit.primID = args->primID;
    rh->hit.instID[0] = args->context->instID[0];
    rh->hit.u = rh->hit.v = 0.f;
    const float* n = &data_of(b, slot).normals[3 * static_cast<std::size_t>(slot & ~std::int64_t{kInDelta})];
    rh->hit.Ng_x = n[0], rh->hit.Ng_y = n[1], rh->hit.Ng_z = n[2];
    auto* context = reinterpret_cast<HitContext*>(args->context);
    context->block = args->primID;
    context->slot = static_cast<std::uint32_t>(slot);
  }
  static void occluded(const RTCOccludedFunctionNArguments* args) {
    if (args->N != 1 || !args->valid[0]) return;
    const auto* view = static_cast<const View*>(args->geometryUserPtr);
    auto* ray = reinterpret_cast<RTCRay*>(args->ray);
    const Eigen::Vector3f o(ray->org_x, ray->org_y, ray->org_z), d(ray->dir_x, ray->dir_y, ray->dir_z);
    float tfar = ray->tfar;
    if (intersect(*view->blocks[args->primID], o, d, ray->tnear, tfar) >= 0)
      ray->tfar = -std::numeric_limits<float>::infinity();
  }

 private:
  std::optional<GazeHit> cast_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                                  double max_distance_m) const override {
    Eigen::Vector3d unit;
    auto rh = embree::make_ray(eye, dir, max_distance_m, unit);
    if (!rh) return std::nullopt;
    HitContext context;
    rtcInitIntersectContext(&context.embree);
    rtcIntersect1(top.get(), &context.embree, &*rh);
    if (rh->hit.geomID == RTC_INVALID_GEOMETRY_ID) return std::nullopt;
    const BlockView& b = *blocks[context.block];
    const std::uint64_t key = data_of(b, context.slot).keys[context.slot & ~kInDelta];
    const double t = rh->ray.tfar;
    return GazeHit{eye + t * unit, t, static_cast<std::uint32_t>(key), key};
  }
};

/// A delta holds a few dozen to a few hundred discs: its grid's cells are this many times larger
/// than a base's (fewer cells to clear and count than discs; measured in raycaster_bench).
constexpr float kDeltaCoarsening = 4.f;

/// One changed block's grid build in a commit.
struct BuildWork {
  std::uint32_t block = 0;
  BlockData base, delta;  ///< what to build: a folded base, or the delta
  bool fold = false;
  std::shared_ptr<const BlockScene> built_base, built_delta;
};

}  // namespace

struct LiveRaycaster::Impl {
  LiveRaycasterConfig config;
  std::shared_ptr<const Device> device;
  KeyTable table;
  std::vector<Block> blocks;
  std::unordered_map<std::uint64_t, std::uint32_t> cell_block;
  std::shared_ptr<const View> view;
  LiveCommitStats stats;

  // Per-commit scratch (kept to reuse its memory).
  std::vector<std::size_t> removed_at, upserted_at;
  std::vector<std::uint32_t> dirty;
  std::vector<BuildWork> work;
  std::uint64_t last_cell = kEmptyKey;
  std::uint32_t last_cell_block = kNoBlock;

  RTCDevice dev() const { return device->handle.get(); }

  std::uint64_t cell_of(const Eigen::Vector3f& c) const {
    constexpr double kHalf = 1 << 20;  // 21 bits per axis
    auto axis = [&](float x) {
      const double i = std::floor(static_cast<double>(x) / config.block_size_m);
      return static_cast<std::uint64_t>(std::clamp(i, -kHalf, kHalf - 1) + kHalf);
    };
    return axis(c.x()) | axis(c.y()) << 21 | axis(c.z()) << 42;
  }

  std::uint32_t block_of_cell(std::uint64_t cell) {
    if (cell == last_cell) return last_cell_block;
    auto [it, inserted] = cell_block.try_emplace(cell, static_cast<std::uint32_t>(blocks.size()));
    if (inserted) blocks.emplace_back();
    last_cell = cell;
    return last_cell_block = it->second;
  }

  /// Block b, ready for edits in this commit (its delta and mask copied once).
  Block& edit(std::uint32_t b) {
    Block& block = blocks[b];
    if (!block.editing) {
      block.editing = true;
      const BlockView* v = block.built.get();
      if (v && v->delta) block.delta = v->delta->data;
      if (v && v->mask) block.mask = *v->mask;
      else block.mask.assign(v && v->base ? (v->base->data.slots() + 63) / 64 : 0, 0);
      block.masked = v ? v->masked : 0;
      dirty.push_back(b);
    }
    return block;
  }

  /// Takes the disc at `code` (a base slot, or a delta slot with kInDelta) out of block b.
  void remove_slot(std::uint32_t b, std::uint32_t code) {
    Block& block = edit(b);
    if (code & kInDelta) {
      block.delta.remove(code & ~kInDelta);
    } else {
      block.mask[code >> 6] |= std::uint64_t{1} << (code & 63);
      ++block.masked;
    }
  }
  /// Adds a disc to block b's delta; returns its code.
  std::uint32_t add_disc(std::uint32_t b, std::uint64_t key, const Disc& d) {
    return edit(b).delta.append(key, d) | kInDelta;
  }
  /// A disc that stays in block b changes: in place in the delta, else out of the base into the delta.
  std::uint32_t change_disc(std::uint32_t b, std::uint32_t code, std::uint64_t key, const Disc& d) {
    if (code & kInDelta) {
      edit(b).delta.set(code & ~kInDelta, key, d);
      return code;
    }
    remove_slot(b, code);
    return add_disc(b, key, d);
  }

  /// The discs of block b's base and delta as one base (masked slots become holes, delta discs
  /// fill them or are appended; the moved discs' table entries follow them).
  BlockData fold(Block& block) {
    BlockData data;
    const BlockView* v = block.built.get();
    if (v && v->base) {
      data = v->base->data;
      for (std::size_t w = 0; w < block.mask.size(); ++w)
        for (std::uint64_t bits = block.mask[w]; bits; bits &= bits - 1) {
          const std::size_t slot = 64 * w + static_cast<std::size_t>(std::countr_zero(bits));
          data.remove(slot);
        }
    }
    for (std::size_t i = 0; i < block.delta.slots(); ++i) {
      const std::uint64_t key = block.delta.keys[i];
      if (key == kEmptyKey) continue;
      const float* vt = &block.delta.verts[4 * i];
      const float* n = &block.delta.normals[3 * i];
      const Disc d{Eigen::Vector3f(vt[0], vt[1], vt[2]), Eigen::Vector3f(n[0], n[1], n[2]), vt[3]};
      table.at(table.find(key)).slot = data.append(key, d);
    }
    pack(data);
    return data;
  }

  /// A block that is more holes than discs is packed before it is built (the moved discs' table
  /// entries follow them).
  void pack(BlockData& data) {
    if (data.holes.size() <= 64 || data.holes.size() <= data.size()) return;
    std::size_t to = 0;
    for (std::size_t from = 0; from < data.slots(); ++from) {
      if (data.keys[from] == kEmptyKey) continue;
      if (from != to) {
        data.keys[to] = data.keys[from];
        std::copy_n(&data.verts[4 * from], 4, &data.verts[4 * to]);
        std::copy_n(&data.normals[3 * from], 3, &data.normals[3 * to]);
        table.at(table.find(data.keys[to])).slot = static_cast<std::uint32_t>(to);
      }
      ++to;
    }
    data.keys.resize(to), data.verts.resize(4 * to), data.normals.resize(3 * to);
    data.holes.clear();
  }

  /// Pass 1: every key looked up once and marked; new keys get a kPending entry. Throws with the
  /// table as it was.
  void validate(const DiscChanges& changes) {
    table.reserve(changes.upserted.size());
    removed_at.clear();
    upserted_at.clear();
    auto fail = [&](const std::string& what) {
      for (std::size_t i : removed_at) table.at(i).slot &= ~kMark;
      for (std::size_t i : upserted_at) {
        KeyTable::Entry& e = table.at(i);
        if (e.block == kPending) table.erase_at(i);
        else e.slot &= ~kMark;
      }
      removed_at.clear();
      upserted_at.clear();
      throw std::invalid_argument("LiveRaycaster::commit: " + what);
    };
    auto reserved = [](std::uint64_t key) { return key == kEmptyKey || key == kTombKey; };
    constexpr std::size_t kAhead = 8;
    const auto& rem = changes.removed;
    for (std::size_t i = 0; i < rem.size(); ++i) {
      if (i + kAhead < rem.size() && !reserved(rem[i + kAhead])) table.prefetch(rem[i + kAhead]);
      const std::uint64_t key = rem[i];
      if (reserved(key)) fail("removed key " + std::to_string(key) + " is a reserved value");
      const std::size_t at = table.find(key);
      if (at == kNone) fail("removed key " + std::to_string(key) + " is not in the set");
      KeyTable::Entry& e = table.at(at);
      if (e.slot & kMark) fail("key " + std::to_string(key) + " appears twice in removed");
      e.slot |= kMark;
      removed_at.push_back(at);
    }
    const auto& up = changes.upserted;
    for (std::size_t i = 0; i < up.size(); ++i) {
      if (i + kAhead < up.size() && !reserved(up[i + kAhead].first)) table.prefetch(up[i + kAhead].first);
      const std::uint64_t key = up[i].first;
      if (reserved(key)) fail("upserted key " + std::to_string(key) + " is a reserved value");
      std::size_t at = table.find(key);
      if (at == kNone) {
        at = table.insert(key, kPending, kMark);
      } else {
        KeyTable::Entry& e = table.at(at);
        if (e.slot & kMark) fail("key " + std::to_string(key) + " appears twice in the changes");
        e.slot |= kMark;
      }
      upserted_at.push_back(at);
    }
  }

  /// Pass 2: removals, then upserts, into the blocks' edit arrays.
  void apply(const DiscChanges& changes) {
    constexpr std::size_t kAhead = 16;  // the entries were looked up in validate() but have left the cache
    for (std::size_t i = 0; i < removed_at.size(); ++i) {
      if (i + kAhead < removed_at.size()) table.prefetch_at(removed_at[i + kAhead]);
      const std::size_t at = removed_at[i];
      const KeyTable::Entry e = table.at(at);
      if (e.block != kNoBlock) remove_slot(e.block, e.slot & ~kMark);
      table.erase_at(at);
    }
    for (std::size_t i = 0; i < changes.upserted.size(); ++i) {
      if (i + kAhead < upserted_at.size()) table.prefetch_at(upserted_at[i + kAhead]);
      const auto& [key, disc] = changes.upserted[i];
      const std::size_t at = upserted_at[i];
      const bool valid = embree::valid_disc(disc.center.data(), disc.normal.data(), disc.radius_m);
      const std::uint32_t target = valid ? block_of_cell(cell_of(disc.center)) : kNoBlock;
      KeyTable::Entry& e = table.at(at);
      const std::uint32_t block = e.block, slot = e.slot & ~kMark;
      if (block == target && target != kNoBlock) {
        e.slot = change_disc(target, slot, key, disc);
        continue;
      }
      if (block != kNoBlock && block != kPending) remove_slot(block, slot);
      if (target == kNoBlock) {
        e.block = kNoBlock, e.slot = 0;
      } else {
        e.slot = add_disc(target, key, disc);
        e.block = target;
      }
    }
  }

  void publish() {
    RTCDevice d = dev();
    auto v = std::make_shared<View>();
    v->device = device;
    for (const Block& b : blocks) {
      if (!b.built) continue;
      v->blocks.push_back(b.built);
      v->discs += b.built->discs;
    }
    v->top.reset(rtcNewScene(d));
    check(d, "rtcNewScene");
    if (!v->blocks.empty()) {
      GeometryPtr geom(rtcNewGeometry(d, RTC_GEOMETRY_TYPE_USER));
      check(d, "rtcNewGeometry(user)");
      rtcSetGeometryUserPrimitiveCount(geom.get(), static_cast<unsigned>(v->blocks.size()));
      rtcSetGeometryUserData(geom.get(), v.get());
      rtcSetGeometryBoundsFunction(geom.get(), &View::bounds, nullptr);
      rtcSetGeometryIntersectFunction(geom.get(), &View::intersect);
      rtcSetGeometryOccludedFunction(geom.get(), &View::occluded);
      rtcCommitGeometry(geom.get());
      rtcAttachGeometry(v->top.get(), geom.get());
      check(d, "rtcAttachGeometry(user)");
    }
    rtcCommitScene(v->top.get());
    check(d, "rtcCommitScene");
    view = std::move(v);
  }
};

LiveRaycaster::LiveRaycaster(LiveRaycasterConfig config) : impl_(std::make_unique<Impl>()) {
  if (!(std::isfinite(config.block_size_m) && config.block_size_m > 0.f))
    throw std::invalid_argument("LiveRaycaster: block_size_m must be finite and > 0");
  if (config.cells_per_block < 1 || config.cells_per_block > 64)
    throw std::invalid_argument("LiveRaycaster: cells_per_block must be in 1..64");
  if (config.threads < 1 || config.threads > 2) throw std::invalid_argument("LiveRaycaster: threads must be 1 or 2");
  if (!(std::isfinite(config.delta_fraction) && config.delta_fraction >= 0.f))
    throw std::invalid_argument("LiveRaycaster: delta_fraction must be finite and >= 0");
  impl_->config = config;
  auto device = std::make_shared<Device>();
  device->handle = embree::new_device();
  impl_->device = std::move(device);
  impl_->publish();
}

LiveRaycaster::~LiveRaycaster() = default;

std::shared_ptr<const GazeCaster> LiveRaycaster::commit(const DiscChanges& changes) {
  Impl& m = *impl_;
  const auto t0 = Clock::now();
  LiveCommitStats st;
  st.removed = changes.removed.size();
  st.upserted = changes.upserted.size();
  if (changes.empty()) {
    st.blocks = m.view->blocks.size();
    st.discs = m.view->discs;
    m.stats = st;
    return m.view;
  }
  m.validate(changes);
  const auto t_valid = Clock::now();
  m.dirty.clear();
  m.apply(changes);
  const auto t1 = Clock::now();
  // Per changed block: fold its delta into a new base once the delta outgrows its share, else
  // build only a new delta grid (and keep the base, with an updated mask). The folds' key-table
  // updates run here; the grids are independent, and with enough discs a second thread takes every
  // other one.
  std::vector<BuildWork>& work = m.work;
  work.clear();
  std::size_t discs_to_build = 0;
  for (std::uint32_t b : m.dirty) {
    Block& block = m.blocks[b];
    block.editing = false;
    const BlockView* v = block.built.get();
    const std::size_t base_slots = v && v->base ? v->base->data.slots() - v->base->data.holes.size() : 0;
    const std::size_t base_live = base_slots - block.masked;
    const std::size_t delta_live = block.delta.size();
    if (base_live + delta_live == 0) {
      block.built.reset();
      block.delta = {}, block.mask = {}, block.masked = 0;
      continue;
    }
    BuildWork w;
    w.block = b;
    w.fold = delta_live > m.config.delta_min + static_cast<std::size_t>(m.config.delta_fraction * static_cast<float>(base_live)) ||
             block.masked > base_live;
    if (w.fold) {
      w.base = m.fold(block);
      discs_to_build += w.base.size();
      ++st.blocks_rebuilt, st.discs_rebuilt += w.base.size();
    } else {
      w.delta = std::move(block.delta);
      discs_to_build += w.delta.size();
      ++st.deltas_rebuilt, st.delta_discs_rebuilt += w.delta.size();
    }
    block.delta = {};
    work.push_back(std::move(w));
  }
  const float cell_m = m.config.block_size_m / static_cast<float>(m.config.cells_per_block);
  auto build_every = [&](std::size_t first, std::size_t stride) {
    for (std::size_t i = first; i < work.size(); i += stride) {
      BuildWork& w = work[i];
      if (w.fold) w.built_base = build_grid(std::move(w.base), cell_m);
      else if (w.delta.size() > 0) w.built_delta = build_grid(std::move(w.delta), kDeltaCoarsening * cell_m);
    }
  };
  if (m.config.threads > 1 && discs_to_build >= 20'000 && work.size() > 1) {
    std::thread helper(build_every, 1, 2);
    build_every(0, 2);
    helper.join();
  } else {
    build_every(0, 1);
  }
  for (BuildWork& w : work) {
    Block& block = m.blocks[w.block];
    auto v = std::make_shared<BlockView>();
    if (w.fold) {
      v->base = std::move(w.built_base);
      v->discs = v->base->data.size();
    } else {
      v->base = block.built ? block.built->base : nullptr;
      v->delta = std::move(w.built_delta);
      v->masked = block.masked;
      if (block.masked > 0) v->mask = std::make_shared<const std::vector<std::uint64_t>>(std::move(block.mask));
      v->discs = (v->base ? v->base->data.size() : 0) - block.masked + (v->delta ? v->delta->data.size() : 0);
    }
    const BlockScene* first = v->base ? v->base.get() : v->delta.get();
    v->lo = first->lo, v->hi = first->hi;
    if (v->base && v->delta) v->lo = v->lo.cwiseMin(v->delta->lo), v->hi = v->hi.cwiseMax(v->delta->hi);
    block.built = std::move(v);
    block.mask = {}, block.masked = 0;
  }
  const auto t2 = Clock::now();
  m.publish();
  const auto t3 = Clock::now();
  st.blocks = m.view->blocks.size();
  st.discs = m.view->discs;
  for (const auto& b : m.view->blocks) st.delta_discs += b->delta ? b->delta->data.size() : 0;
  st.validate_ms = ms_between(t0, t_valid);
  st.apply_ms = ms_between(t_valid, t1);
  st.blocks_ms = ms_between(t1, t2);
  st.top_ms = ms_between(t2, t3);
  st.total_ms = ms_between(t0, t3);
  m.stats = st;
  return m.view;
}

std::shared_ptr<const GazeCaster> LiveRaycaster::view() const { return impl_->view; }
std::size_t LiveRaycaster::keys() const { return impl_->table.size(); }
const LiveCommitStats& LiveRaycaster::last_commit() const { return impl_->stats; }

}  // namespace fovea::server
