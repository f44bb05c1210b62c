#pragma once
// The encoded pieces of regions that many frames and operators send (issue 20, docs/LOD.md
// "Parts"): a map node's run of points taken whole into an unsampled region (RegionPart) is the
// same points in every frame that takes it, for as long as the map's layout stands, so its
// envelope is made once and its bytes are sent again.
//
// Owns: the pieces' envelopes by key (layout, slot, count, the codec's identity), their byte
// budget, the order of their last use (least recently used goes first) and the counters.
// Does not own: what a piece is (FramePipeline::encode decides and encodes it), the map.
// Threads: every method is thread-safe; one cache is shared by every operator's FramePipeline of a
// server. Two pipelines that miss the same key at once both encode it; the first insert stands and
// both send its bytes (equal anyway: a codec's output is a function of the points and its settings).
// No I/O.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "fovea/common/codec/codec.hpp"
#include "fovea/common/lod_map.hpp"

namespace fovea::server {

class PartCache {
 public:
  using Bytes = std::shared_ptr<const std::vector<std::uint8_t>>;

  /// A piece: the map's slots [slot, slot + count) under LodMap::layout_id() `layout`, encoded by
  /// the codec of identity `codec` (codec_identity(): not its address, which a freed codec's
  /// successor may reuse with other settings).
  struct Key {
    std::uint64_t layout = 0;
    std::uint32_t slot = 0, count = 0;
    std::string codec;
    bool operator==(const Key&) const = default;
  };

  struct Stats {
    std::uint64_t hits = 0, misses = 0, evictions = 0;
    std::size_t bytes = 0;    ///< envelope bytes held
    std::size_t entries = 0;
    std::size_t budget = 0;   ///< bytes
  };

  /// Holds at most `budget_bytes` of envelopes (a piece larger than that is encoded, not kept).
  /// `min_points`: the smallest map node its pipelines send as a piece
  /// (LodSelectConfig::part_min_points of their selection; pipeline.part_min_points).
  explicit PartCache(std::size_t budget_bytes, std::uint32_t min_points = LodSelectConfig{}.part_min_points);

  /// A codec's identity for Key::codec: its id, payload version and unsampled_settings() (parts are
  /// unsampled regions' nodes: codecs that differ only in their sampled regions' settings, as rate
  /// control's quality levels do, share them).
  static std::string codec_identity(const codec::Codec& c);

  /// The envelope of `key`: the cached one (a hit), or `encode()`'s (a miss; called without the
  /// lock held, what it throws passes through and nothing is cached), kept when it fits the budget.
  /// `hit`, when given, says which.
  Bytes get(const Key& key, const std::function<std::vector<std::uint8_t>()>& encode, bool* hit = nullptr);

  /// The cached envelope of `key` (counted as a hit) or null (counted as a miss).
  Bytes find(const Key& key);
  /// Keeps `bytes` for `key` unless an entry stands already (the first insert wins): returns the
  /// envelope that stands, or `bytes` when it does not fit the budget. Evicts the least recently
  /// used entries until the budget holds.
  Bytes insert(const Key& key, Bytes bytes);

  Stats stats() const;
  std::size_t budget_bytes() const { return budget_; }
  std::uint32_t min_points() const { return min_points_; }

 private:
  struct KeyHash {
    std::size_t operator()(const Key& k) const;
  };
  struct Entry {
    Key key;
    Bytes bytes;
  };
  using Lru = std::list<Entry>;  ///< front: used last

  const std::size_t budget_;
  const std::uint32_t min_points_;
  mutable std::mutex mutex_;
  Lru lru_;
  std::unordered_map<Key, Lru::iterator, KeyHash> index_;
  std::size_t held_ = 0;
  std::uint64_t hits_ = 0, misses_ = 0, evictions_ = 0;
};

}  // namespace fovea::server
