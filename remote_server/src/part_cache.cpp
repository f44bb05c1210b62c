// The encoded pieces shared by a server's pipelines (part_cache.hpp).
#include "fovea/server/part_cache.hpp"

namespace fovea::server {

PartCache::PartCache(std::size_t budget_bytes, std::uint32_t min_points) : budget_(budget_bytes), min_points_(min_points) {}

std::string PartCache::codec_identity(const codec::Codec& c) {
  return std::string(codec::to_string(c.id())) + "/" + std::to_string(c.payload_version()) + ":" + c.unsampled_settings();
}

std::size_t PartCache::KeyHash::operator()(const Key& k) const {
  std::size_t h = std::hash<std::string>{}(k.codec);
  for (const std::uint64_t v : {k.layout, std::uint64_t{k.slot} << 32 | k.count})
    h ^= std::hash<std::uint64_t>{}(v) + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
  return h;
}

PartCache::Bytes PartCache::find(const Key& key) {
  std::lock_guard lk(mutex_);
  const auto it = index_.find(key);
  if (it == index_.end()) {
    ++misses_;
    return nullptr;
  }
  ++hits_;
  lru_.splice(lru_.begin(), lru_, it->second);
  return it->second->bytes;
}

PartCache::Bytes PartCache::insert(const Key& key, Bytes bytes) {
  if (!bytes || bytes->size() > budget_) return bytes;
  std::lock_guard lk(mutex_);
  if (const auto it = index_.find(key); it != index_.end()) {
    lru_.splice(lru_.begin(), lru_, it->second);
    return it->second->bytes;
  }
  while (!lru_.empty() && held_ + bytes->size() > budget_) {
    held_ -= lru_.back().bytes->size();
    index_.erase(lru_.back().key);
    lru_.pop_back();
    ++evictions_;
  }
  lru_.push_front({key, bytes});
  index_.emplace(key, lru_.begin());
  held_ += bytes->size();
  return bytes;
}

PartCache::Bytes PartCache::get(const Key& key, const std::function<std::vector<std::uint8_t>()>& encode, bool* hit) {
  if (Bytes b = find(key)) {
    if (hit) *hit = true;
    return b;
  }
  if (hit) *hit = false;
  return insert(key, std::make_shared<const std::vector<std::uint8_t>>(encode()));
}

PartCache::Stats PartCache::stats() const {
  std::lock_guard lk(mutex_);
  return {hits_, misses_, evictions_, held_, index_.size(), budget_};
}

}  // namespace fovea::server
