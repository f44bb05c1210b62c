// Embree 3 implementation of LiveRaycaster (see the header for the structure).
//
// State between commits: a key table (open addressing, linear probing, tombstones: key → block and
// slot), one Block per cell ever occupied, and the current view. A block's discs live in the
// immutable BlockScene that was last built from them (Embree reads them in place, shared buffers);
// a commit that changes a block copies them once into the block's edit arrays, edits them there
// (removal = swap with the last slot) and builds a new BlockScene from them. The previous
// BlockScene stays alive as long as a view holds it.
//
// A commit runs in three passes: (1) validation: every key is looked up once (new keys get a
// placeholder entry) and marked, so that a bad DiscChanges is rejected before anything changed;
// (2) edits: removals, then upserts, into the blocks' edit arrays; (3) one new scene per changed
// block and a new top-level scene of instances.
#include "fovea/server/gaze/live_raycaster.hpp"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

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
    if ((size_ + tombs_ + extra) * 10 <= entries_.size() * 7) return;
    std::size_t cap = entries_.size();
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
  void erase_at(std::size_t i) {
    entries_[i].key = kTombKey;
    --size_;
    ++tombs_;
  }
  Entry& at(std::size_t i) { return entries_[i]; }

 private:
  std::size_t home(std::uint64_t key) const { return static_cast<std::size_t>((key * 0x9E3779B97F4A7C15ull) >> shift_); }
  void rehash(std::size_t cap) {
    std::vector<Entry> old = std::move(entries_);
    entries_.assign(cap, Entry{kEmptyKey, 0, 0});
    mask_ = cap - 1;
    shift_ = 64 - static_cast<unsigned>(std::countr_zero(cap));
    size_ = tombs_ = 0;
    for (const Entry& e : old)
      if (e.key != kEmptyKey && e.key != kTombKey) insert(e.key, e.block, e.slot);
  }

  std::vector<Entry> entries_;
  std::size_t mask_ = 0, size_ = 0, tombs_ = 0;
  unsigned shift_ = 64;
};

/// One block's discs in Embree's buffer layout (slot i: keys[i], verts[4i..4i+3] = centre and
/// radius, normals[3i..3i+2]).
struct BlockData {
  std::vector<std::uint64_t> keys;
  std::vector<float> verts;
  std::vector<float> normals;  ///< + one float of padding once built (Embree reads a float3 as 16 bytes)

  std::size_t size() const { return keys.size(); }
  void set(std::size_t slot, std::uint64_t key, const Disc& d) {
    keys[slot] = key;
    float* v = &verts[4 * slot];
    v[0] = d.center.x(), v[1] = d.center.y(), v[2] = d.center.z(), v[3] = d.radius_m;
    float* n = &normals[3 * slot];
    n[0] = d.normal.x(), n[1] = d.normal.y(), n[2] = d.normal.z();
  }
  std::uint32_t append(std::uint64_t key, const Disc& d) {
    keys.push_back(key);
    verts.resize(verts.size() + 4);
    normals.resize(normals.size() + 3);
    set(keys.size() - 1, key, d);
    return static_cast<std::uint32_t>(keys.size() - 1);
  }
  /// Moves the last slot into `slot` and drops the last; returns the key that moved (or kEmptyKey).
  std::uint64_t remove(std::size_t slot) {
    const std::size_t last = keys.size() - 1;
    std::uint64_t moved = kEmptyKey;
    if (slot != last) {
      moved = keys[slot] = keys[last];
      for (int k = 0; k < 4; ++k) verts[4 * slot + k] = verts[4 * last + k];
      for (int k = 0; k < 3; ++k) normals[3 * slot + k] = normals[3 * last + k];
    }
    keys.pop_back();
    verts.resize(4 * last);
    normals.resize(3 * last);
    return moved;
  }
};

struct Device {
  embree::DevicePtr handle;
};

/// Immutable once built: a block's discs, its Embree scene and the instance of it that top-level
/// scenes attach.
struct BlockScene {
  std::shared_ptr<const Device> device;
  BlockData data;
  ScenePtr scene;
  GeometryPtr instance;
};

struct Block {
  std::shared_ptr<const BlockScene> built;  ///< null while empty
  BlockData edit;                           ///< its discs while a commit changes it
  bool editing = false;
};

/// One committed disc set. Members are released in reverse order: the top scene before the blocks
/// it instances, the device last.
class View final : public GazeCaster {
 public:
  std::shared_ptr<const Device> device;
  std::vector<std::shared_ptr<const BlockScene>> blocks;  ///< index = instance geomID in `top`
  ScenePtr top;
  std::size_t discs = 0;

  std::size_t size() const override { return discs; }

 private:
  std::optional<GazeHit> cast_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                                  double max_distance_m) const override {
    Eigen::Vector3d unit;
    auto rh = embree::make_ray(eye, dir, max_distance_m, unit);
    if (!rh) return std::nullopt;
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    rtcIntersect1(top.get(), &context, &*rh);
    if (rh->hit.geomID == RTC_INVALID_GEOMETRY_ID) return std::nullopt;
    const std::uint64_t key = blocks[rh->hit.instID[0]]->data.keys[rh->hit.primID];
    const double t = rh->ray.tfar;
    return GazeHit{eye + t * unit, t, static_cast<std::uint32_t>(key), key};
  }
};

constexpr float kIdentity3x4[12] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};  // column major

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

  BlockData& edit(std::uint32_t b) {
    Block& block = blocks[b];
    if (!block.editing) {
      block.editing = true;
      if (block.built) {
        block.edit = block.built->data;
        block.edit.normals.resize(3 * block.edit.size());  // without the padding
      }
      dirty.push_back(b);
    }
    return block.edit;
  }

  void remove_slot(std::uint32_t b, std::uint32_t slot) {
    const std::uint64_t moved = edit(b).remove(slot);
    if (moved != kEmptyKey) {
      KeyTable::Entry& e = table.at(table.find(moved));
      e.slot = (e.slot & kMark) | slot;
    }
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
    for (std::size_t at : removed_at) {
      const KeyTable::Entry e = table.at(at);
      if (e.block != kNoBlock) remove_slot(e.block, e.slot & ~kMark);
      table.erase_at(at);
    }
    for (std::size_t i = 0; i < changes.upserted.size(); ++i) {
      const auto& [key, disc] = changes.upserted[i];
      const std::size_t at = upserted_at[i];
      const bool valid = embree::valid_disc(disc.center.data(), disc.normal.data(), disc.radius_m);
      const std::uint32_t target = valid ? block_of_cell(cell_of(disc.center)) : kNoBlock;
      KeyTable::Entry& e = table.at(at);
      const std::uint32_t block = e.block, slot = e.slot & ~kMark;
      if (block == target && target != kNoBlock) {
        edit(target).set(slot, key, disc);
        e.slot = slot;
        continue;
      }
      if (block != kNoBlock && block != kPending) remove_slot(block, slot);
      // remove_slot never moves this key (it is the one removed), so `e` is still this key's entry.
      if (target == kNoBlock) {
        e.block = kNoBlock, e.slot = 0;
      } else {
        e.slot = edit(target).append(key, disc);
        e.block = target;
      }
    }
  }

  std::shared_ptr<const BlockScene> build_block(BlockData data) {
    RTCDevice d = dev();
    auto bs = std::make_shared<BlockScene>();
    bs->device = device;
    bs->data = std::move(data);
    bs->data.normals.push_back(0.f);
    const std::size_t n = bs->data.size();
    const RTCBuildQuality quality = config.medium_quality_blocks ? RTC_BUILD_QUALITY_MEDIUM : RTC_BUILD_QUALITY_LOW;
    bs->scene.reset(rtcNewScene(d));
    check(d, "rtcNewScene(block)");
    rtcSetSceneBuildQuality(bs->scene.get(), quality);
    {
      GeometryPtr geom(rtcNewGeometry(d, RTC_GEOMETRY_TYPE_ORIENTED_DISC_POINT));
      check(d, "rtcNewGeometry(discs)");
      rtcSetGeometryBuildQuality(geom.get(), quality);
      rtcSetSharedGeometryBuffer(geom.get(), RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4, bs->data.verts.data(), 0,
                                 4 * sizeof(float), n);
      rtcSetSharedGeometryBuffer(geom.get(), RTC_BUFFER_TYPE_NORMAL, 0, RTC_FORMAT_FLOAT3, bs->data.normals.data(),
                                 0, 3 * sizeof(float), n);
      check(d, "rtcSetSharedGeometryBuffer");
      rtcCommitGeometry(geom.get());
      rtcAttachGeometry(bs->scene.get(), geom.get());
      check(d, "rtcAttachGeometry(discs)");
    }
    rtcCommitScene(bs->scene.get());
    check(d, "rtcCommitScene(block)");
    bs->instance.reset(rtcNewGeometry(d, RTC_GEOMETRY_TYPE_INSTANCE));
    check(d, "rtcNewGeometry(instance)");
    rtcSetGeometryInstancedScene(bs->instance.get(), bs->scene.get());
    rtcSetGeometryTransform(bs->instance.get(), 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, kIdentity3x4);
    rtcCommitGeometry(bs->instance.get());
    check(d, "rtcCommitGeometry(instance)");
    return bs;
  }

  void publish() {
    RTCDevice d = dev();
    auto v = std::make_shared<View>();
    v->device = device;
    v->top.reset(rtcNewScene(d));
    check(d, "rtcNewScene(top)");
    for (const Block& b : blocks) {
      if (!b.built) continue;
      rtcAttachGeometryByID(v->top.get(), b.built->instance.get(), static_cast<unsigned>(v->blocks.size()));
      v->blocks.push_back(b.built);
      v->discs += b.built->data.size();
    }
    check(d, "rtcAttachGeometryByID(top)");
    rtcCommitScene(v->top.get());
    check(d, "rtcCommitScene(top)");
    view = std::move(v);
  }
};

LiveRaycaster::LiveRaycaster(LiveRaycasterConfig config) : impl_(std::make_unique<Impl>()) {
  if (!(std::isfinite(config.block_size_m) && config.block_size_m > 0.f))
    throw std::invalid_argument("LiveRaycaster: block_size_m must be finite and > 0");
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
  m.dirty.clear();
  m.apply(changes);
  const auto t1 = Clock::now();
  for (std::uint32_t b : m.dirty) {
    Block& block = m.blocks[b];
    block.editing = false;
    if (block.edit.size() == 0) {
      block.built.reset();
      block.edit = {};
      continue;
    }
    st.discs_rebuilt += block.edit.size();
    ++st.blocks_rebuilt;
    block.built = m.build_block(std::move(block.edit));
    block.edit = {};
  }
  const auto t2 = Clock::now();
  m.publish();
  const auto t3 = Clock::now();
  st.blocks = m.view->blocks.size();
  st.discs = m.view->discs;
  st.apply_ms = ms_between(t0, t1);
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
