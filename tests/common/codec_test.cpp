#include "fovea/common/codec/codec.hpp"

#include <gtest/gtest.h>

#include <random>

#include "fovea/common/error.hpp"

namespace fovea::codec {
namespace {

Cloud random_cloud(std::size_t n, unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-2, 2);
  std::uniform_int_distribution<int> c(0, 255);
  Cloud out(n);
  for (auto& p : out) p = {u(rng), u(rng), u(rng) + 3, std::uint8_t(c(rng)), std::uint8_t(c(rng)), std::uint8_t(c(rng))};
  return out;
}

std::unique_ptr<Codec> codec_of(const std::string& name) {
  return make_codec(CodecSpec{name, {}}, "test");
}

TEST(RawCodec, RoundTripIsExact) {
  const auto codec = codec_of("raw");
  for (std::size_t n : {0u, 1u, 5u, 1021u, 100000u}) {
    const Cloud in = random_cloud(n);
    const auto bytes = encode(*codec, in);
    EXPECT_EQ(bytes.size(), kEnvelopeSize + 15 * n);
    const DecodeResult r = decode(bytes);
    ASSERT_TRUE(r.ok) << r.error;
    EXPECT_EQ(r.codec, CodecId::raw);
    ASSERT_EQ(r.points.size(), n);
    for (std::size_t i = 0; i < n; ++i) ASSERT_TRUE(r.points[i] == in[i]) << i;
  }
}

TEST(PclOctreeCodec, RoundTripWithinTheProfilesResolution) {
  const auto codec = make_codec(CodecSpec{"pcl_octree", {{"profile", "MED_RES_ONLINE_COMPRESSION_WITH_COLOR"}}}, "t");
  const Cloud in = random_cloud(20000);
  const auto bytes = encode(*codec, in);
  EXPECT_LT(bytes.size(), 15 * in.size());
  const DecodeResult r = decode(bytes);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.codec, CodecId::pcl_octree);
  ASSERT_EQ(r.points.size(), in.size());
  // PCL reorders points (octree traversal); every decoded point lies within the point resolution
  // (5 mm) of the bounding box of the input.
  for (const Point& p : r.points) {
    EXPECT_GT(p.z, 0.99f - 0.005f);
    EXPECT_LT(p.z, 5.0f + 0.005f);
  }
}

TEST(PclOctreeCodec, EmptyCloudRoundTrips) {
  const auto codec = codec_of("pcl_octree");
  const DecodeResult r = decode(encode(*codec, {}));
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_TRUE(r.points.empty());
}

TEST(CodecRegistry, UnknownCodecsAndSettingsAreInputErrors) {
  EXPECT_THROW(make_codec(CodecSpec{"zip", {}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"raw", {{"level", "3"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"pcl_octree", {{"profile", "ULTRA"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"pcl_octree", {{"color_bits", "12"}}}, "p.yaml"), InputError);
  try {
    make_codec(CodecSpec{"zip", {}}, "p.yaml");
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("p.yaml: unknown codec 'zip'", 0), 0u) << e.what();
  }
}

TEST(Envelope, CorruptTruncatedAndHostileInputIsRejected) {
  for (const char* name : {"raw", "pcl_octree"}) {
    SCOPED_TRACE(name);
    const auto bytes = encode(*codec_of(name), random_cloud(3000));
    // Truncation at every header byte and in the payload.
    for (std::size_t n : {std::size_t{0}, std::size_t{3}, kEnvelopeSize - 1, kEnvelopeSize, bytes.size() / 2, bytes.size() - 1})
      EXPECT_FALSE(decode(std::span(bytes).first(n)).ok) << "truncated to " << n;
    // Extension.
    auto longer = bytes;
    longer.push_back(0);
    EXPECT_FALSE(decode(longer).ok);
    // A flipped bit anywhere (sampled) is caught by the checksum or a header check.
    for (std::size_t i = 0; i < bytes.size(); i += 1 + bytes.size() / 97) {
      auto bad = bytes;
      bad[i] ^= 0x10;
      const DecodeResult r = decode(bad);
      EXPECT_FALSE(r.ok) << "flip at " << i;
      EXPECT_FALSE(r.error.empty());
    }
  }
}

TEST(Envelope, PointCountAboveTheLimitIsRefusedBeforeDecoding) {
  const auto bytes = encode(*codec_of("raw"), random_cloud(100));
  const DecodeResult r = decode(bytes, DecodeLimits{50});
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.error.find("limit"), std::string::npos) << r.error;
}

TEST(Envelope, GarbageIsRejectedWithAReason) {
  std::vector<std::uint8_t> junk(64, 0xAB);
  const DecodeResult r = decode(junk);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.error.find("magic"), std::string::npos);
}

}  // namespace
}  // namespace fovea::codec
