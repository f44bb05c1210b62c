// The server's cache of encoded pieces (part_cache.hpp): hits and misses, the byte budget with the
// least recently used piece going first, keys that differ by layout, slot, count or codec settings
// kept apart, and several threads at once getting equal bytes.
#include "fovea/server/part_cache.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "fovea/common/codec/codec.hpp"

namespace fovea::server {
namespace {

std::vector<std::uint8_t> bytes_of(std::size_t n, std::uint8_t v) { return std::vector<std::uint8_t>(n, v); }

PartCache::Key key(std::uint64_t layout, std::uint32_t slot, std::uint32_t count = 4096, std::string codec = "raw/1:") {
  return {layout, slot, count, std::move(codec)};
}

TEST(PartCache, MissEncodesOnceThenHits) {
  PartCache c(1 << 20);
  int encoded = 0;
  const auto encode = [&] {
    ++encoded;
    return bytes_of(100, 7);
  };
  bool hit = true;
  const auto a = c.get(key(1, 0), encode, &hit);
  EXPECT_FALSE(hit);
  const auto b = c.get(key(1, 0), encode, &hit);
  EXPECT_TRUE(hit);
  EXPECT_EQ(encoded, 1);
  EXPECT_EQ(a, b) << "a hit hands out the stored envelope itself";
  const auto s = c.stats();
  EXPECT_EQ(s.hits, 1u);
  EXPECT_EQ(s.misses, 1u);
  EXPECT_EQ(s.bytes, 100u);
  EXPECT_EQ(s.entries, 1u);
  EXPECT_EQ(s.evictions, 0u);
  EXPECT_EQ(c.find(key(1, 4096)), nullptr);
  EXPECT_EQ(c.stats().misses, 2u);
}

TEST(PartCache, EvictsTheLeastRecentlyUsedWithinTheBudget) {
  PartCache c(1000);
  for (std::uint32_t i = 0; i < 3; ++i) c.insert(key(1, i), std::make_shared<const std::vector<std::uint8_t>>(bytes_of(300, i)));
  ASSERT_NE(c.find(key(1, 0)), nullptr);  // 0 used last: 1 is now the oldest
  c.insert(key(1, 3), std::make_shared<const std::vector<std::uint8_t>>(bytes_of(300, 3)));
  auto s = c.stats();
  EXPECT_EQ(s.evictions, 1u);
  EXPECT_LE(s.bytes, 1000u);
  EXPECT_EQ(s.entries, 3u);
  EXPECT_EQ(c.find(key(1, 1)), nullptr) << "the least recently used piece went first";
  EXPECT_NE(c.find(key(1, 0)), nullptr);
  EXPECT_NE(c.find(key(1, 2)), nullptr);
  EXPECT_NE(c.find(key(1, 3)), nullptr);
  // A piece larger than the budget is handed back, not kept, and evicts nothing.
  const auto big = std::make_shared<const std::vector<std::uint8_t>>(bytes_of(1001, 9));
  EXPECT_EQ(c.insert(key(2, 0), big), big);
  EXPECT_EQ(c.find(key(2, 0)), nullptr);
  s = c.stats();
  EXPECT_EQ(s.evictions, 1u);
  EXPECT_EQ(s.bytes, 900u);
  // One that needs the whole budget evicts every other.
  c.insert(key(2, 1), std::make_shared<const std::vector<std::uint8_t>>(bytes_of(1000, 9)));
  s = c.stats();
  EXPECT_EQ(s.entries, 1u);
  EXPECT_EQ(s.bytes, 1000u);
  EXPECT_EQ(s.evictions, 4u);
}

TEST(PartCache, FirstInsertWins) {
  PartCache c(1 << 20);
  const auto first = std::make_shared<const std::vector<std::uint8_t>>(bytes_of(10, 1));
  const auto second = std::make_shared<const std::vector<std::uint8_t>>(bytes_of(10, 2));
  EXPECT_EQ(c.insert(key(1, 0), first), first);
  EXPECT_EQ(c.insert(key(1, 0), second), first);
  EXPECT_EQ(c.stats().bytes, 10u);
}

TEST(PartCache, LayoutsSlotsCountsAndCodecsDoNotCollide) {
  const CodecSpec fine{"fovea", {{"step_m", "0.001"}}}, coarse{"fovea", {{"step_m", "0.002"}}};
  const auto a = codec::make_codec(fine, "test"), b = codec::make_codec(coarse, "test"), r = codec::make_codec({"raw", {}}, "test");
  const std::string ia = PartCache::codec_identity(*a), ib = PartCache::codec_identity(*b), ir = PartCache::codec_identity(*r);
  EXPECT_NE(ia, ib) << "the same codec with other settings is another identity";
  EXPECT_NE(ia, ir);
  EXPECT_EQ(ia, PartCache::codec_identity(*codec::make_codec(fine, "again"))) << "an identity does not depend on the instance";
  // Rate control's quality levels change only the sampled regions' settings: the same parts.
  const CodecSpec level0{"fovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}},
      level3{"fovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "4"}, {"threads", "1"}}},
      lossy{"fovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}, {"color_bits", "7"}}};
  EXPECT_EQ(PartCache::codec_identity(*codec::make_codec(level0, "test")), PartCache::codec_identity(*codec::make_codec(level3, "test")));
  EXPECT_NE(PartCache::codec_identity(*codec::make_codec(level0, "test")), PartCache::codec_identity(*codec::make_codec(lossy, "test")));
  PartCache c(1 << 20);
  const std::vector<PartCache::Key> keys = {key(1, 0, 4096, ia), key(2, 0, 4096, ia), key(1, 8, 4096, ia),
                                            key(1, 0, 4097, ia), key(1, 0, 4096, ib), key(1, 0, 4096, ir)};
  for (std::size_t i = 0; i < keys.size(); ++i)
    c.insert(keys[i], std::make_shared<const std::vector<std::uint8_t>>(bytes_of(16, static_cast<std::uint8_t>(i))));
  EXPECT_EQ(c.stats().entries, keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) {
    const auto got = c.find(keys[i]);
    ASSERT_NE(got, nullptr) << "key " << i;
    EXPECT_EQ((*got)[0], i) << "key " << i << " holds its own bytes";
  }
}

TEST(PartCache, ThreadsAtOnceGetEqualBytes) {
  // Eight threads, each getting 64 keys in its own order, many times over, with a budget that holds
  // half of them: evictions and misses of the same key at once, every answer the key's own bytes.
  PartCache c(32 * 256);
  constexpr int kThreads = 8, kKeys = 64, kRounds = 200;
  std::atomic<int> wrong{0}, encodes{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      for (int round = 0; round < kRounds; ++round)
        for (int i = 0; i < kKeys; ++i) {
          const auto k = static_cast<std::uint32_t>((i * 7 + t * 13 + round) % kKeys);
          const auto b = c.get(key(5, k * 4096), [&] {
            ++encodes;
            return bytes_of(256, static_cast<std::uint8_t>(k));
          });
          if (!b || b->size() != 256 || (*b)[0] != k || (*b)[255] != k) ++wrong;
        }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(wrong.load(), 0);
  const auto s = c.stats();
  EXPECT_EQ(s.hits + s.misses, std::uint64_t{kThreads} * kRounds * kKeys);
  EXPECT_EQ(s.misses, static_cast<std::uint64_t>(encodes.load()));
  EXPECT_GT(s.hits, 0u);
  EXPECT_GT(s.evictions, 0u);
  EXPECT_LE(s.bytes, 32u * 256);
  EXPECT_EQ(s.bytes, s.entries * 256);
}

}  // namespace
}  // namespace fovea::server
