// The live map's multi-resolution map (live_lod.hpp).
#include "fovea/server/fusion/live_lod.hpp"

#include <atomic>
#include <chrono>
#include <stdexcept>

namespace fovea::server::fusion {

LiveLod::LiveLod(LodMapConfig config, std::size_t maps) : config_(config) {
  if (maps < 2) throw std::invalid_argument("live lod: at least 2 maps (one published, one updated)");
  LodMap probe(config_);  // reject a bad config here, not on the first frame
  slots_.resize(maps);
  for (Slot& s : slots_) s.map = std::make_shared<LodMap>(config_);
}

void LiveLod::catch_up(Slot& s) {
  for (const Frame& f : log_) {
    if (f.version <= s.version) continue;
    s.map->apply(f.removed, f.upserted);
    s.version = f.version;
    ++last_.frames_applied;
  }
}

std::shared_ptr<const LodMap> LiveLod::commit(const DiscChanges& changes) {
  const auto t0 = std::chrono::steady_clock::now();
  last_ = {};
  last_.removed = changes.removed.size();
  last_.upserted = changes.upserted.size();
  Frame f{++version_, changes.removed, {}};
  f.upserted.reserve(changes.upserted.size());
  for (const auto& [key, d] : changes.upserted) {
    Point p;
    p.x = d.center.x(), p.y = d.center.y(), p.z = d.center.z();
    p.r = d.rgb[0], p.g = d.rgb[1], p.b = d.rgb[2];
    f.upserted.push_back({key, p});
  }
  log_.push_back(std::move(f));

  // The freshest map nobody else holds (a snapshot or a reader keeps its own reference).
  Slot* pick = nullptr;
  Slot* freshest = nullptr;
  for (Slot& s : slots_) {
    if (!s.map) continue;
    if (!freshest || s.version > freshest->version) freshest = &s;
    if (s.map.use_count() != 1) continue;
    if (!pick || s.version > pick->version) pick = &s;
  }
  if (pick) std::atomic_thread_fence(std::memory_order_acquire);  // the last reader's accesses come before ours
  if (!pick) {
    // Every map is held: copy the freshest into the slot of the stalest (its holders keep theirs).
    Slot* stale = &slots_.front();
    for (Slot& s : slots_)
      if (!s.map || s.version < stale->version) stale = &s;
    auto copy = std::make_shared<LodMap>(*freshest->map);
    stale->version = freshest->version;
    stale->map = std::move(copy);
    pick = stale;
    last_.copied = true;
  }
  catch_up(*pick);
  // apply() leaves the nodes it did not touch their runs of points; once the changes since the
  // last compaction reach 1/kCompactShare of the map, it is laid out again (O(map), so amortized
  // O(kCompactShare) a change): the selection copies runs instead of walking the leaves' lists.
  if (kCompactShare * pick->map->changes_since_compact() >= pick->map->size()) {
    const auto t1 = std::chrono::steady_clock::now();
    pick->map->compact();
    last_.compacted = true;
    last_.compact_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
  }

  // A map held for more than kMaxLag frames is let go (recreated as a copy when needed); the log
  // keeps only the frames some map still lacks.
  std::uint64_t oldest = version_;
  for (Slot& s : slots_) {
    if (s.map && version_ - s.version > kMaxLag) s.map.reset();
    if (s.map) oldest = std::min(oldest, s.version);
  }
  while (!log_.empty() && log_.front().version <= oldest) log_.pop_front();
  last_.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return pick->map;
}

std::size_t LiveLod::memory_bytes() const {
  std::size_t b = 0;
  for (const Slot& s : slots_)
    if (s.map) b += s.map->memory().bytes;
  return b;
}

}  // namespace fovea::server::fusion
