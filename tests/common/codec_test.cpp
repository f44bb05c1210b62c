// Every codec through the registry: round trips on awkward clouds, precision, and corrupt,
// truncated, extended or hostile buffers (an error, never a crash).
#include "fovea/common/codec/codec.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "common/codec_test_util.hpp"
#include "fovea/common/error.hpp"

namespace fovea::codec {
namespace {

using test::max_nearest_distance;
using test::random_cloud;

std::unique_ptr<Codec> codec_of(const std::string& name, std::vector<std::pair<std::string, std::string>> params = {}) {
  return make_codec(CodecSpec{name, std::move(params)}, "test");
}

/// A codec under test and how close its decoded points must stay to the input.
struct Case {
  const char* label;
  const char* name;
  std::vector<std::pair<std::string, std::string>> params;
  double tolerance_m;  ///< every decoded point lies within this of some input point
  bool exact_colour;
};

std::vector<Case> cases() {
  return {
      {"raw", "raw", {}, 0, true},
      // PCL truncates to the 5 mm point resolution on every axis.
      {"pcl_octree", "pcl_octree", {{"profile", "MED_RES_ONLINE_COMPRESSION_WITH_COLOR"}}, 0.005 * std::sqrt(3.0) + 1e-4, false},
      {"draco", "draco", {{"step_m", "0.001"}}, 0.0005 * std::sqrt(3.0) + 1e-5, true},
      {"fovea", "fovea", {}, 0.0005 * std::sqrt(3.0) + 1e-5, true},
      {"fovea_5bit", "fovea", {{"step_m", "0.005"}, {"color_bits", "5"}}, 0.0025 * std::sqrt(3.0) + 1e-5, false},
  };
}

class EveryCodec : public ::testing::TestWithParam<Case> {};

void expect_round_trip(const Case& c, const Cloud& in, const std::string& what) {
  SCOPED_TRACE(std::string(c.label) + ": " + what + " (" + std::to_string(in.size()) + " points)");
  const auto codec = codec_of(c.name, c.params);
  const auto bytes = encode(*codec, in);
  const DecodeResult r = decode(bytes);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.codec, codec->id());
  ASSERT_EQ(r.points.size(), in.size());
  if (in.empty()) return;
  const double cell = std::max(c.tolerance_m, 1e-3);
  EXPECT_LE(max_nearest_distance(r.points, in, cell), c.tolerance_m + 1e-6) << "a decoded point is far from the input";
  EXPECT_LE(max_nearest_distance(in, r.points, cell), c.tolerance_m + 1e-6) << "an input point was lost";
  if (c.exact_colour && c.tolerance_m == 0) {
    for (std::size_t i = 0; i < in.size(); ++i) ASSERT_TRUE(r.points[i] == in[i]) << i;
  }
}

TEST_P(EveryCodec, EmptyCloud) {
  const DecodeResult r = decode(encode(*codec_of(GetParam().name, GetParam().params), {}));
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_TRUE(r.points.empty());
}

TEST_P(EveryCodec, OnePoint) { expect_round_trip(GetParam(), random_cloud(1, 7), "one point"); }

TEST_P(EveryCodec, PowersOfTwoMinusThree) {
  // 2^i - 3 points once crashed PCL's range coder.
  for (int i = 2; i <= 17; i += (i < 6 ? 1 : 3)) expect_round_trip(GetParam(), random_cloud((1u << i) - 3, i), "2^i-3");
}

TEST_P(EveryCodec, DuplicatePoints) {
  Cloud in;
  const Cloud base = random_cloud(5, 3);
  std::mt19937 rng(9);
  for (int copy = 0; copy < 400; ++copy)
    for (Point p : base) {
      p.r = static_cast<std::uint8_t>(rng());  // same position, different colours
      in.push_back(p);
    }
  expect_round_trip(GetParam(), in, "duplicates");
}

TEST_P(EveryCodec, PointsFarApart) {
  // Two clusters 800 m apart: at 1 mm that is 2^20 steps, the deepest octree fovea allows.
  Cloud in = random_cloud(3000, 4);
  for (std::size_t i = 0; i < in.size(); i += 2) in[i].x += 800.0f, in[i].y -= 400.0f;
  const Case& c = GetParam();

  // float spacing near 800 m is 6e-5 m: allow it on top of the codec's own error.
  Case loose = c;
  if (loose.tolerance_m > 0) loose.tolerance_m += 1.2e-4;
  expect_round_trip(loose, in, "far apart");
}

TEST_P(EveryCodec, MillionPoints) { expect_round_trip(GetParam(), random_cloud((1u << 20) - 3, 11), "a million points"); }

TEST_P(EveryCodec, CorruptTruncatedAndExtendedBuffersAreRejected) {
  const auto bytes = encode(*codec_of(GetParam().name, GetParam().params), random_cloud(3000));
  for (std::size_t n : {std::size_t{0}, std::size_t{3}, kEnvelopeSize - 1, kEnvelopeSize, bytes.size() / 2, bytes.size() - 1}) {
    const DecodeResult r = decode(std::span(bytes).first(n));
    EXPECT_FALSE(r.ok) << "truncated to " << n;
    EXPECT_FALSE(r.error.empty());
  }
  auto longer = bytes;
  longer.push_back(0);
  EXPECT_FALSE(decode(longer).ok);
  // A flipped bit anywhere (sampled) is caught by the checksum or a header check.
  for (std::size_t i = 0; i < bytes.size(); i += 1 + bytes.size() / 211) {
    auto bad = bytes;
    bad[i] ^= static_cast<std::uint8_t>(1u << (i % 8));
    const DecodeResult r = decode(bad);
    EXPECT_FALSE(r.ok) << "flip at " << i;
    EXPECT_FALSE(r.error.empty());
  }
}

INSTANTIATE_TEST_SUITE_P(Codecs, EveryCodec, ::testing::ValuesIn(cases()),
                         [](const auto& info) { return std::string(info.param.label); });

/// Payloads altered behind a valid checksum reach the payload decoder itself: it must return an
/// error (or a cloud no larger than declared), never crash, hang or read out of bounds. PCL's
/// decoder is not hardened against this (the checksum is its only protection), so it is not here.
struct Hostile {
  const char* label;
  const char* name;
  std::vector<std::pair<std::string, std::string>> params;
  std::size_t points;
  double min_flips_rejected;  ///< share of bit flips the payload decoder notices by itself
  double min_resized_rejected;  ///< share of truncations and extensions it notices
};

class HardenedCodec : public ::testing::TestWithParam<Hostile> {};

TEST_P(HardenedCodec, ResealedFlipsTruncationsAndExtensionsNeverCrash) {
  const Hostile& c = GetParam();
  const auto bytes = encode(*codec_of(c.name, c.params), random_cloud(c.points, 21));
  const std::size_t stride = std::max<std::size_t>(1, bytes.size() / 700);
  auto rejected = [&](std::vector<std::uint8_t> b) {
    test::reseal(b);
    const DecodeResult r = decode(b, DecodeLimits{100000});
    if (r.ok) {
      EXPECT_LE(r.points.size(), c.points);
    } else {
      EXPECT_FALSE(r.error.empty());
    }
    return !r.ok;
  };
  std::size_t flips = 0, flips_rejected = 0, resized = 0, resized_rejected = 0;
  for (std::size_t i = kEnvelopeSize; i < bytes.size(); i += stride)
    for (int bit : {0, 3, 7}) {
      auto b = bytes;
      b[i] ^= static_cast<std::uint8_t>(1u << bit);
      ++flips;
      flips_rejected += rejected(b);
    }
  for (std::size_t n = kEnvelopeSize; n < bytes.size(); n += stride) {
    ++resized;
    resized_rejected += rejected({bytes.begin(), bytes.begin() + static_cast<long>(n)});
  }
  for (std::size_t extra : {1u, 2u, 7u, 100u}) {
    auto b = bytes;
    b.resize(b.size() + extra, 0x5a);
    ++resized;
    resized_rejected += rejected(b);
  }
  EXPECT_GE(double(flips_rejected), c.min_flips_rejected * double(flips)) << flips_rejected << " of " << flips;
  EXPECT_GE(double(resized_rejected), c.min_resized_rejected * double(resized)) << resized_rejected << " of " << resized;
}

// raw: any 15-byte pattern is a valid point, so flips pass; sizes are exact. fovea accounts for
// every byte; its rANS blocks end in a state check, zstd blocks carry less redundancy.
INSTANTIATE_TEST_SUITE_P(
    Codecs, HardenedCodec,
    ::testing::Values(Hostile{"raw", "raw", {}, 700, 0.0, 1.0}, Hostile{"draco", "draco", {}, 200, 0.0, 0.9},
                      Hostile{"fovea", "fovea", {}, 700, 0.5, 1.0},
                      Hostile{"fovea_merge_4bit", "fovea", {{"merge", "true"}, {"merge_refine_bits", "1"}, {"color_bits", "4"}, {"step_m", "0.05"}}, 700, 0.5, 1.0},
                      Hostile{"fovea_zstd", "fovea", {{"entropy", "zstd"}}, 700, 0.1, 1.0}),
    [](const auto& info) { return std::string(info.param.label); });

TEST(CodecRegistry, UnknownCodecsAndSettingsAreInputErrors) {
  EXPECT_THROW(make_codec(CodecSpec{"zip", {}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"raw", {{"level", "3"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"pcl_octree", {{"profile", "ULTRA"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"pcl_octree", {{"color_bits", "12"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"draco", {{"quantization_bits", "31"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"draco", {{"speed", "fast"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"draco", {{"method", "mesh"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"step_m", "0"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"step_m", "1e-9"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"color_bits", "9"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"color_bits", "4.5"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"merge", "maybe"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"entropy", "huffman"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"chunk_points", "10"}}}, "p.yaml"), InputError);
  EXPECT_THROW(make_codec(CodecSpec{"fovea", {{"speed", "3"}}}, "p.yaml"), InputError);
  try {
    make_codec(CodecSpec{"zip", {}}, "p.yaml");
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("p.yaml: unknown codec 'zip'", 0), 0u) << e.what();
  }
  try {
    make_codec(CodecSpec{"fovea", {{"color_bits", "9"}}}, "--codec");
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("--codec: codec 'fovea' setting 'color_bits'"), std::string::npos) << e.what();
  }
}

TEST(CodecRegistry, SettingsAreReported) {
  EXPECT_EQ(codec_of("draco", {{"quantization_bits", "11"}, {"speed", "7"}})->settings(),
            "quantization_bits=11,color_bits=8,speed=7,method=kd_tree");
  const std::string s = codec_of("fovea", {{"step_m", "0.002"}, {"color_bits", "6"}})->settings();
  EXPECT_NE(s.find("step_m=0.002"), std::string::npos) << s;
  EXPECT_NE(s.find("color_bits=6"), std::string::npos) << s;
}

TEST(Envelope, PointCountAboveTheLimitIsRefusedBeforeDecoding) {
  for (const char* name : {"raw", "fovea"}) {
    const auto bytes = encode(*codec_of(name), random_cloud(100));
    const DecodeResult r = decode(bytes, DecodeLimits{50});
    EXPECT_FALSE(r.ok);
    EXPECT_NE(r.error.find("limit"), std::string::npos) << r.error;
  }
}

TEST(Envelope, GarbageIsRejectedWithAReason) {
  std::vector<std::uint8_t> junk(64, 0xAB);
  const DecodeResult r = decode(junk);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.error.find("magic"), std::string::npos);
}

TEST(Envelope, DecodeIntoReusesTheResultAndClearsItOnFailure) {
  const auto codec = codec_of("fovea");
  const Cloud a = random_cloud(5000, 1), b = random_cloud(3000, 2);
  DecodeResult r;
  decode_into(encode(*codec, a), r);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.points.size(), a.size());
  decode_into(encode(*codec, b), r);
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.points.size(), b.size());
  EXPECT_LE(max_nearest_distance(r.points, b, 1e-3), 0.0005 * std::sqrt(3.0) + 1e-6);
  decode_into(std::vector<std::uint8_t>(10, 0), r);
  EXPECT_FALSE(r.ok);
  EXPECT_TRUE(r.points.empty());
}

}  // namespace
}  // namespace fovea::codec
