// A region as independent pieces (codec::encode_parts, CodecId::parts): the pieces' points in
// order, the declared counts kept, and a hostile parts payload refused with a reason.
#include <gtest/gtest.h>

#include <cstring>

#include "common/codec_test_util.hpp"
#include "fovea/common/bytes.hpp"
#include "fovea/common/codec/codec.hpp"

namespace fovea::codec {
namespace {

using test::random_cloud;
using test::reseal;

std::unique_ptr<Codec> codec_of(const std::string& name) { return make_codec(CodecSpec{name, {}}, "test"); }

std::vector<std::uint8_t> parts_of(const std::vector<std::vector<std::uint8_t>>& envelopes) {
  std::vector<std::span<const std::uint8_t>> spans(envelopes.begin(), envelopes.end());
  return encode_parts(spans);
}

/// The payload of a parts envelope, rebuilt with `edit` applied and the envelope resealed (what a
/// hostile sender could send past the checksum).
std::vector<std::uint8_t> forged(std::vector<std::uint8_t> bytes, const std::function<void(std::vector<std::uint8_t>&)>& edit) {
  edit(bytes);
  reseal(bytes);
  return bytes;
}

TEST(Parts, PiecesOfAnyCodecDecodeToTheirPointsInOrder) {
  const Cloud a = random_cloud(3000, 1), b = random_cloud(1, 2), c = random_cloud(20000, 3);
  const auto raw = codec_of("raw"), fovea = codec_of("fovea");
  const auto bytes = parts_of({encode(*raw, a), encode(*fovea, b), encode(*raw, c), encode(*raw, {})});
  EXPECT_EQ(bytes[5], static_cast<std::uint8_t>(CodecId::parts));
  const DecodeResult r = decode(bytes);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.codec, CodecId::parts);
  EXPECT_STREQ(to_string(r.codec), "parts");
  ASSERT_EQ(r.points.size(), a.size() + b.size() + c.size());
  for (std::size_t i = 0; i < a.size(); ++i) ASSERT_TRUE(r.points[i] == a[i]) << i;  // raw: exact, in order
  for (std::size_t i = 0; i < c.size(); ++i) ASSERT_TRUE(r.points[a.size() + 1 + i] == c[i]) << i;
  const Point& p = r.points[a.size()];  // fovea: within half its 1 mm step
  EXPECT_NEAR(p.x, b[0].x, 0.0006);
  EXPECT_EQ(p.r, b[0].r);
  // The envelope's count is the pieces' (the client's limit check before decoding).
  const std::uint32_t count = bytes[8] | bytes[9] << 8 | bytes[10] << 16 | std::uint32_t(bytes[11]) << 24;
  EXPECT_EQ(count, r.points.size());
  EXPECT_FALSE(decode(bytes, DecodeLimits{static_cast<std::uint32_t>(count - 1)}).ok) << "the limit covers the pieces' sum";
}

TEST(Parts, ReusedPiecesAreSmallerAndDecodeToTheSamePoints) {
  // EncodeContext::reused: the codec may spend time for bytes (fovea: short blocks also tried as
  // zstd). The points decoded are those of the default encoding, in the same order.
  const auto fovea = codec_of("fovea");
  for (std::size_t n : {1024u, 4096u}) {
    const Cloud in = random_cloud(n, 11);
    EncodeContext reused;
    reused.reused = true;
    const auto plain = encode(*fovea, in), small = encode(*fovea, in, reused);
    EXPECT_LT(small.size(), plain.size()) << n << " points";
    const DecodeResult a = decode(plain), b = decode(small);
    ASSERT_TRUE(a.ok && b.ok) << a.error << b.error;
    ASSERT_EQ(a.points.size(), b.points.size());
    for (std::size_t i = 0; i < a.points.size(); ++i) ASSERT_TRUE(a.points[i] == b.points[i]) << i;
  }
  EncodeContext reused;
  reused.reused = true;
  const Cloud big = random_cloud(200000, 12);
  EXPECT_LE(encode(*fovea, big, reused).size(), encode(*fovea, big).size());
}

TEST(Parts, CodecsThatAgreeOnUnsampledSettingsEncodeAnUnsampledRegionAlike) {
  const Cloud in = random_cloud(5000, 13);
  const auto a = make_codec(CodecSpec{"fovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}}, "test");
  const auto b = make_codec(CodecSpec{"fovea", {{"voxel_divisor", "8"}, {"sampled_color_bits", "3"}, {"threads", "1"}}}, "test");
  const auto c = make_codec(CodecSpec{"fovea", {{"color_bits", "6"}}}, "test");
  EXPECT_EQ(a->unsampled_settings(), b->unsampled_settings());
  EXPECT_NE(a->settings(), b->settings());
  EXPECT_EQ(encode(*a, in), encode(*b, in)) << "an unsampled region: the same bytes";
  EncodeContext sampled;
  sampled.voxel_size_m = 0.01;
  EXPECT_NE(encode(*a, in, sampled), encode(*b, in, sampled));
  EXPECT_NE(a->unsampled_settings(), c->unsampled_settings());
  EXPECT_NE(encode(*a, in), encode(*c, in));
  const auto raw = codec_of("raw");
  EXPECT_EQ(raw->unsampled_settings(), raw->settings());
}

TEST(Parts, NoPiecesIsAnEmptyCloudAndDecodeIntoReusesTheResult) {
  const DecodeResult r = decode(encode_parts({}));
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_TRUE(r.points.empty());
  DecodeResult into;
  const auto raw = codec_of("raw");
  decode_into(parts_of({encode(*raw, random_cloud(500, 4))}), into);
  ASSERT_TRUE(into.ok) << into.error;
  EXPECT_EQ(into.points.size(), 500u);
  decode_into(parts_of({encode(*raw, random_cloud(7, 5))}), into);
  ASSERT_TRUE(into.ok) << into.error;
  EXPECT_EQ(into.points.size(), 7u) << "the previous points are not kept";
}

TEST(Parts, TheEncoderRefusesWhatIsNotAPieceEnvelope) {
  const auto raw = codec_of("raw");
  const auto ok = encode(*raw, random_cloud(10, 6));
  const std::vector<std::uint8_t> junk(40, 0xAB);
  EXPECT_THROW(parts_of({ok, junk}), std::invalid_argument);
  const auto nested = parts_of({ok});
  EXPECT_THROW(parts_of({ok, nested}), std::invalid_argument);
  std::vector<std::uint8_t> cut(ok.begin(), ok.end() - 1);
  EXPECT_THROW(parts_of({cut}), std::invalid_argument);
}

TEST(Parts, HostilePayloadsAreRefusedWithAReason) {
  const auto raw = codec_of("raw");
  const auto a = encode(*raw, random_cloud(100, 7)), b = encode(*raw, random_cloud(50, 8));
  const auto good = parts_of({a, b});
  ASSERT_TRUE(decode(good).ok);
  const std::size_t p = kEnvelopeSize;  // payload: varint n (1 byte here), varint size, envelope, ...
  auto expect_refused = [](const std::vector<std::uint8_t>& bytes, const char* reason, const char* what) {
    const DecodeResult r = decode(bytes);
    EXPECT_FALSE(r.ok) << what;
    EXPECT_NE(r.error.find(reason), std::string::npos) << what << ": " << r.error;
    EXPECT_TRUE(r.points.empty()) << what;
  };
  expect_refused(forged(good, [&](auto& v) { v[p] = 127; }), "pieces in", "more pieces than the bytes could hold");
  expect_refused(forged(good, [&](auto& v) { v[p] = 1; }), "after the last piece", "a piece left over");
  expect_refused(forged(good, [&](auto& v) { v.resize(v.size() - 3); }), "piece 1", "a truncated last piece");
  expect_refused(forged(good, [&](auto& v) { v[p + 2 + 30] ^= 0x10; }), "checksum", "a flipped bit inside a piece");
  expect_refused(forged(good, [&](auto& v) { v[8] += 1; }), "declares", "an outer count above the pieces'");
  expect_refused(forged(good, [&](auto& v) { v[8] -= 1; }), "past the", "an outer count below the pieces'");
  expect_refused(forged(good, [&](auto& v) { v[6] = 9; }), "format version", "an unknown parts version");
  // A parts envelope smuggled in as a piece.
  const auto inner = parts_of({a});
  auto nest = good;
  nest.resize(p);
  bytes::ByteWriter w(nest);
  w.varint(1);
  w.varint(inner.size());
  w.bytes(inner);
  nest[8] = static_cast<std::uint8_t>(100), nest[9] = nest[10] = nest[11] = 0;
  reseal(nest);
  expect_refused(nest, "inside parts", "nested parts");
}

TEST(Parts, FlippedBytesAndTruncationsNeverCrash) {
  const auto raw = codec_of("raw"), fovea = codec_of("fovea");
  const auto good = parts_of({encode(*fovea, random_cloud(2000, 9)), encode(*raw, random_cloud(30, 10))});
  std::size_t refused = 0;
  for (std::size_t i = kEnvelopeSize; i < good.size(); i += 37) {
    auto v = good;
    v[i] ^= 0x5A;
    reseal(v);
    const DecodeResult r = decode(v);
    refused += !r.ok;
    if (r.ok) {
      EXPECT_LE(r.points.size(), 2030u);
    }
  }
  EXPECT_GT(refused, 0u);
  for (std::size_t n = kEnvelopeSize; n < good.size(); n += 101) {
    std::vector<std::uint8_t> v(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(n));
    reseal(v);
    EXPECT_FALSE(decode(v).ok) << "truncated to " << n;
  }
}

}  // namespace
}  // namespace fovea::codec
