// The shared byte layer (fovea/common/bytes.hpp): little-endian layout of every type, varints at
// their limits, both reader styles on short input with the latched error, strings, and CRC-32
// against the standard check value and zlib's chaining.
#include <gtest/gtest.h>

#include <zlib.h>

#include <limits>
#include <string>
#include <vector>

#include "fovea/common/bytes.hpp"

namespace fovea::bytes {
namespace {

TEST(Bytes, LittleEndianLayoutAndRoundTrip) {
  std::vector<std::uint8_t> b;
  ByteWriter w(b);
  w.u8(0x01);
  w.u16(0x0302);
  w.u32(0x07060504);
  w.u64(0x0f0e0d0c0b0a0908ull);
  w.i32(-2);
  w.i64(-3);
  w.f32(1.5f);
  w.f64(-0.25);
  std::vector<std::uint8_t> head(b.begin(), b.begin() + 15);
  for (int i = 0; i < 15; ++i) EXPECT_EQ(head[i], i + 1) << "byte " << i;
  ByteReader r(b);
  EXPECT_EQ(r.u8(), 0x01);
  EXPECT_EQ(r.u16(), 0x0302);
  EXPECT_EQ(r.u32(), 0x07060504u);
  EXPECT_EQ(r.u64(), 0x0f0e0d0c0b0a0908ull);
  std::int32_t i32 = 0;
  EXPECT_TRUE(r.i32(i32));
  EXPECT_EQ(i32, -2);
  EXPECT_EQ(r.i64(), -3);
  EXPECT_EQ(r.f32(), 1.5f);
  double d = 0;
  EXPECT_TRUE(r.f64(d));
  EXPECT_EQ(d, -0.25);
  EXPECT_EQ(r.remaining(), 0u);
  EXPECT_TRUE(r.ok());
}

TEST(Bytes, VarintLimits) {
  for (std::uint64_t v : {std::uint64_t{0}, std::uint64_t{127}, std::uint64_t{128}, std::uint64_t{300},
                          std::numeric_limits<std::uint64_t>::max()}) {
    std::vector<std::uint8_t> b;
    ByteWriter(b).varint(v);
    std::uint64_t got = 1;
    ByteReader r(b);
    ASSERT_TRUE(r.varint(got)) << v;
    EXPECT_EQ(got, v);
    EXPECT_EQ(r.remaining(), 0u);
  }
  const std::vector<std::uint8_t> b300 = {0xac, 0x02};  // 300, LEB128
  std::vector<std::uint8_t> b;
  ByteWriter(b).varint(300);
  EXPECT_EQ(b, b300);
  const std::vector<std::uint8_t> eleven(11, 0x80), cut = {0x80};
  std::uint64_t v = 0;
  ByteReader too_long(eleven);
  EXPECT_FALSE(too_long.varint(v));
  EXPECT_NE(too_long.error().find("longer than 10 bytes"), std::string::npos) << too_long.error();
  ByteReader truncated(cut);
  EXPECT_FALSE(truncated.varint(v));
  EXPECT_FALSE(truncated.ok());
}

TEST(Bytes, ShortInputLatchesTheFirstError) {
  const std::vector<std::uint8_t> b = {1, 2, 3};
  ByteReader r(b);
  EXPECT_EQ(r.u16(), 0x0201);
  EXPECT_EQ(r.u32(), 0u);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.error(), "truncated: needed 4 more bytes at offset 2, 1 left");
  std::uint8_t v = 0;
  EXPECT_FALSE(r.u8(v)) << "nothing is read once an error is latched";
  EXPECT_EQ(r.error(), "truncated: needed 4 more bytes at offset 2, 1 left") << "the first error wins";
  ByteReader s(b);
  std::span<const std::uint8_t> view;
  EXPECT_FALSE(s.bytes(4, view));
  EXPECT_FALSE(s.bytes(3, view)) << "latched";
  ByteReader t(b);
  EXPECT_TRUE(t.bytes(3, view));
  EXPECT_EQ(view.data(), b.data());
  EXPECT_TRUE(t.bytes(1).empty());
  EXPECT_EQ(t.error(), "truncated: needed 1 bytes at offset 3, 0 left");
}

TEST(Bytes, Strings) {
  std::vector<std::uint8_t> b;
  ByteWriter w(b);
  w.str("gaze");
  EXPECT_EQ(b, (std::vector<std::uint8_t>{4, 0, 'g', 'a', 'z', 'e'}));
  ByteReader r(b);
  EXPECT_EQ(r.str(), "gaze");
  ByteReader limited(b);
  EXPECT_EQ(limited.str(3), "");
  EXPECT_NE(limited.error().find("exceeds the limit of 3"), std::string::npos);
  EXPECT_THROW(w.str(std::string(70000, 'x')), std::length_error);
}

TEST(Bytes, Crc32IsZlibsAndChains) {
  const std::string check = "123456789";
  const std::span<const std::uint8_t> s(reinterpret_cast<const std::uint8_t*>(check.data()), check.size());
  EXPECT_EQ(crc32(s), 0xCBF43926u);
  EXPECT_EQ(crc32(s.subspan(4), crc32(s.first(4))), 0xCBF43926u);
  EXPECT_EQ(crc32({}), 0u);
  std::vector<std::uint8_t> big(100000);
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<std::uint8_t>(i * 31);
  EXPECT_EQ(crc32(big), static_cast<std::uint32_t>(::crc32(0, big.data(), static_cast<uInt>(big.size()))));
}

}  // namespace
}  // namespace fovea::bytes
