// The entropy-coded blocks under the `fovea` codec (an internal module, tested directly): every
// length (quarters may be empty), skewed and uniform sources, contexts from another stream and
// from the stream itself, and corrupt blocks.
#include <gtest/gtest.h>

#include <random>

#include "codec/entropy.hpp"

namespace fovea::codec::detail {
namespace {

std::vector<std::uint8_t> source(std::size_t n, int alphabet, double skew, unsigned seed) {
  std::mt19937 rng(seed);
  std::geometric_distribution<int> geo(skew);
  std::uniform_int_distribution<int> uni(0, alphabet - 1);
  std::vector<std::uint8_t> v(n);
  for (auto& b : v) b = static_cast<std::uint8_t>(skew > 0 ? std::min(geo(rng), alphabet - 1) : uni(rng));
  return v;
}

struct Coded {
  std::vector<std::uint8_t> bytes;
};

Coded put(std::span<const std::uint8_t> raw, EntropyMode mode, std::span<const std::uint8_t> base = {},
          const std::uint8_t* map = nullptr, int n_ctx = 1) {
  Coded c;
  ByteWriter w(c.bytes);
  EntropyScratch sc;
  put_block(w, raw, EntropyOptions{mode, 3}, base, map, n_ctx, sc);
  return c;
}

std::string get(const Coded& c, std::vector<std::uint8_t>& out, std::span<const std::uint8_t> base = {},
                const std::uint8_t* map = nullptr, int n_ctx = 1) {
  ByteReader r(c.bytes);
  std::string e = get_block(r, out, base, map, n_ctx);
  if (e.empty() && r.remaining() != 0) e = "block left bytes unread";
  return e;
}

TEST(EntropyBlock, EveryLengthRoundTripsInEveryMode) {
  for (EntropyMode mode : {EntropyMode::rans, EntropyMode::zstd, EntropyMode::stored})
    for (std::size_t n = 0; n < 300; n += (n < 80 ? 1 : 37)) {
      const auto raw = source(n, 200, 0.3, static_cast<unsigned>(n));
      const Coded c = put(raw, mode);
      std::vector<std::uint8_t> out(n);
      ASSERT_EQ(get(c, out), "") << "n = " << n;
      ASSERT_EQ(out, raw) << "n = " << n;
    }
}

TEST(EntropyBlock, RansCompressesSkewedDataNearItsEntropy) {
  const auto raw = source(200000, 256, 0.5, 1);  // geometric(1/2): 2 bits a symbol
  const Coded c = put(raw, EntropyMode::rans);
  EXPECT_LT(8.0 * c.bytes.size() / raw.size(), 2.05);
  std::vector<std::uint8_t> out(raw.size());
  ASSERT_EQ(get(c, out), "");
  EXPECT_EQ(out, raw);
}

TEST(EntropyBlock, ConstantAndIncompressibleBlocks) {
  const std::vector<std::uint8_t> same(5000, 42);
  const Coded c = put(same, EntropyMode::rans);
  EXPECT_EQ(c.bytes.size(), 2u);  // mode + value
  std::vector<std::uint8_t> out(5000);
  ASSERT_EQ(get(c, out), "");
  EXPECT_EQ(out, same);
  const auto noise = source(5000, 256, 0, 2);
  const Coded s = put(noise, EntropyMode::rans);
  EXPECT_EQ(s.bytes.size(), noise.size() + 1);  // stored: never larger than the data + 1
}

TEST(EntropyBlock, ContextsFromAnotherStreamAndFromThePreviousByte) {
  // b depends on a (base) and on its own previous byte (map): both kinds of context at once.
  std::mt19937 rng(4);
  const std::size_t n = 50001;
  std::vector<std::uint8_t> a(n), b(n), base(n);
  std::uint8_t map[256];
  for (int v = 0; v < 256; ++v) map[v] = static_cast<std::uint8_t>(v & 1);
  for (std::size_t i = 0; i < n; ++i) {
    a[i] = static_cast<std::uint8_t>(rng() % 4);
    base[i] = static_cast<std::uint8_t>(2 * a[i]);
    b[i] = static_cast<std::uint8_t>((a[i] * 16 + (i > 0 ? b[i - 1] & 1 : 0) * 8 + rng() % 3) & 0xff);
  }
  const Coded plain = put(b, EntropyMode::rans);
  const Coded ctx = put(b, EntropyMode::rans, base, map, 8);
  EXPECT_LT(ctx.bytes.size(), plain.bytes.size() * 3 / 4);
  std::vector<std::uint8_t> out(n);
  ASSERT_EQ(get(ctx, out, base, map, 8), "");
  EXPECT_EQ(out, b);
  // Short blocks with empty quarters keep their contexts straight too.
  for (std::size_t m : {49u, 50u, 51u, 53u, 97u}) {
    const std::span<const std::uint8_t> bs(b.data(), m), cs(base.data(), m);
    const Coded c = put(bs, EntropyMode::rans, cs, map, 8);
    std::vector<std::uint8_t> o(m);
    ASSERT_EQ(get(c, o, cs, map, 8), "") << m;
    EXPECT_TRUE(std::equal(o.begin(), o.end(), bs.begin())) << m;
  }
}

TEST(EntropyBlock, ZstdForTablesKeepsTheSmallerFormOfAShortManyContextBlock) {
  // 3,000 skewed bytes over 16 contexts (the previous byte's class): 16 tables of ~20 symbols cost
  // more than zstd's form of the block; a long block keeps rANS (its tables are a small share).
  std::uint8_t map[256];
  for (int b = 0; b < 256; ++b) map[b] = static_cast<std::uint8_t>(b % 16);
  auto code = [&](const std::vector<std::uint8_t>& raw, bool zstd_for_tables) {
    Coded c;
    ByteWriter w(c.bytes);
    EntropyScratch sc;
    EntropyOptions o{EntropyMode::rans, 1};
    o.zstd_for_tables = zstd_for_tables;
    put_block(w, raw, o, {}, map, 16, sc);
    std::vector<std::uint8_t> out(raw.size());
    EXPECT_EQ(get(c, out, {}, map, 16), "");
    EXPECT_EQ(out, raw);
    return c.bytes;
  };
  const std::vector<std::uint8_t> shortblock = source(3000, 256, 0.3, 5);
  const auto plain = code(shortblock, false), tried = code(shortblock, true);
  EXPECT_EQ(plain[0], 2) << "rANS without the option";
  EXPECT_EQ(tried[0], 3) << "zstd kept: smaller than rANS with 16 tables";
  EXPECT_LT(tried.size(), plain.size());
  const auto longblock = source(200000, 256, 0.5, 6);
  EXPECT_EQ(code(longblock, true), code(longblock, false)) << "tables a small share: not tried";
}

TEST(EntropyBlock, ManyContextBlocksOfEveryLengthDecodeAndFlipsNeverCrash) {
  // 32 contexts (16 order-1 classes and a context from another stream), blocks from 60 bytes (a
  // map node's part) to 9,000: each decodes what was coded; a flipped byte is an error or other
  // bytes, never a crash.
  std::uint8_t map[256];
  for (int b = 0; b < 256; ++b) map[b] = static_cast<std::uint8_t>(std::min(b, 15));
  for (std::size_t n : {60u, 700u, 4095u, 4096u, 4097u, 9000u}) {
    const auto raw = source(n, 256, 0.35, static_cast<unsigned>(n));
    const auto base = source(n, 2, 0.0, static_cast<unsigned>(n + 1));
    std::vector<std::uint8_t> base16(n);
    for (std::size_t i = 0; i < n; ++i) base16[i] = static_cast<std::uint8_t>(16 * base[i]);
    const Coded c = put(raw, EntropyMode::rans, base16, map, 32);
    if (n >= 700) {
      ASSERT_EQ(c.bytes[0], 2) << n << ": a rANS block";
    }
    std::vector<std::uint8_t> out(n);
    ASSERT_EQ(get(c, out, base16, map, 32), "") << n;
    ASSERT_EQ(out, raw) << n;
    for (std::size_t i = 1; i < c.bytes.size(); i += std::max<std::size_t>(1, c.bytes.size() / 40)) {
      Coded bad = c;
      bad.bytes[i] ^= 0x21;
      std::vector<std::uint8_t> o(n);
      const std::string e = get(bad, o, base16, map, 32);
      if (e.empty()) {
        EXPECT_NE(o, raw) << n << ": byte " << i;
      }
    }
  }
}

TEST(EntropyBlock, CorruptBlocksFailCleanly) {
  const auto raw = source(3000, 64, 0.2, 9);
  for (EntropyMode mode : {EntropyMode::rans, EntropyMode::zstd}) {
    const Coded c = put(raw, mode);
    ASSERT_GT(c.bytes.size(), 20u);
    std::size_t caught = 0, tries = 0;
    for (std::size_t i = 0; i < c.bytes.size(); ++i) {
      Coded bad = c;
      bad.bytes[i] ^= 0x24;
      std::vector<std::uint8_t> out(raw.size());
      ++tries;
      if (!get(bad, out).empty() || out != raw) ++caught;
    }
    // rANS notices every change (tables, states, words); zstd frames have fields it may ignore.
    if (mode == EntropyMode::rans)
      EXPECT_EQ(caught, tries) << "a corrupted block decoded to the original";
    else
      EXPECT_GE(caught * 10, tries * 9);
    for (std::size_t n = 0; n < c.bytes.size(); n += 3) {
      Coded cut{{c.bytes.begin(), c.bytes.begin() + static_cast<long>(n)}};
      std::vector<std::uint8_t> out(raw.size());
      EXPECT_NE(get(cut, out), "") << "truncated to " << n;
    }
  }
  Coded unknown{{9, 1, 2, 3}};
  std::vector<std::uint8_t> out(3);
  EXPECT_NE(get(unknown, out).find("unknown block mode"), std::string::npos);
}

}  // namespace
}  // namespace fovea::codec::detail
