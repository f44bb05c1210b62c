// The `fovea` wire format is frozen: the exact bytes the encoder writes for a set of clouds and
// settings, pinned as 64-bit FNV-1a digests and sizes of the whole stream (envelope included), so
// that a faster encoder that changes a single byte fails here. The digests were produced by the
// encoder as it was before its speed work (main at f9f8f5d), on the real Kinect clouds (office1,
// five_people) and on synthetic clouds built here from a fixed integer generator. Every stream must
// also decode: unmerged, to exactly the cell centres and colour bin centres of the input points.
#include <gtest/gtest.h>

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <tuple>
#include <string>
#include <vector>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "common/digest.hpp"
#include "fovea_test_data.hpp"

namespace fovea::codec {
namespace {

using Params = std::vector<std::pair<std::string, std::string>>;

using fovea::test::fnv1a;

struct Case {
  const char* name;
  Params params;
  double voxel_m;  ///< EncodeContext::voxel_size_m (0: an unsampled region)
};

/// The settings the digests cover: the F0-F3 profiles' fovea region (1 mm, lossless) and sampled
/// regions (voxel_divisor 4, 6-bit colour) at the voxel sizes F2 gives at 2 m, PCL's three
/// precisions (merge, and 0.1 mm: the key that does not fit 64 bits), 0.3 mm (the index key),
/// zstd, stored and small chunks.
const std::vector<Case>& cases() {
  static const std::vector<Case> c = {
      {"lossless_1mm", {{"threads", "1"}}, 0},
      {"lossless_1mm_threads2", {{"threads", "2"}}, 0},
      {"f2_fovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}, 0},
      {"f2_parafovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}, 0.0044},
      {"f2_perifovea", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}, 0.0068},
      {"f2_near_peripheral", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}, 0.014},
      {"f2_remainder", {{"voxel_divisor", "4"}, {"sampled_color_bits", "6"}}, 0.047},
      {"low_merge", {{"step_m", "0.01"}, {"color_bits", "4"}, {"merge", "true"}, {"merge_refine_bits", "1"}}, 0},
      {"merge_plain", {{"step_m", "0.004"}, {"color_bits", "8"}, {"merge", "true"}}, 0},
      {"med", {{"step_m", "0.005"}, {"color_bits", "5"}}, 0},
      {"high_pair_key", {{"step_m", "0.0001"}, {"color_bits", "7"}}, 0},
      {"index_key", {{"step_m", "0.0003"}, {"color_bits", "8"}}, 0},
      {"zstd", {{"entropy", "zstd"}}, 0},
      {"stored", {{"entropy", "stored"}}, 0},
      {"small_chunks", {{"chunk_points", "5000"}, {"color_bits", "3"}}, 0},
  };
  return c;
}

struct Golden {
  const char* cloud;
  const char* name;
  std::size_t size;
  std::uint64_t digest;
};

// clang-format off
const Golden kGolden[] = {
    {"five_people", "f2_fovea", 630933, 0x5b3a772d8d9d5e18ull},
    {"five_people", "f2_near_peripheral", 369315, 0xbbdb85bb69a2c7d2ull},
    {"five_people", "f2_parafovea", 466199, 0xe9e57d3a77e88652ull},
    {"five_people", "f2_perifovea", 432566, 0x780b60cd93b45dcdull},
    {"five_people", "f2_remainder", 291031, 0xdb87cbd0bda61ec7ull},
    {"five_people", "high_pair_key", 754364, 0x60455003fc7d7ed6ull},
    {"five_people", "index_key", 732220, 0x54bf889f71d91460ull},
    {"five_people", "lossless_1mm", 630933, 0x5b3a772d8d9d5e18ull},
    {"five_people", "lossless_1mm_threads2", 630933, 0x5b3a772d8d9d5e18ull},
    {"five_people", "low_merge", 143044, 0xa78cb2d70c10a33cull},
    {"five_people", "med", 278125, 0xbca4f552dbdf6c6eull},
    {"five_people", "merge_plain", 496032, 0x80f34568a52b2482ull},
    {"five_people", "small_chunks", 374145, 0xb7f1bb4755472eb8ull},
    {"five_people", "stored", 1428178, 0xf5d88b24a4fe12cbull},
    {"five_people", "zstd", 675558, 0xfc7342aad48fbde9ull},
    {"office1", "f2_fovea", 650972, 0xad52249180976f2dull},
    {"office1", "f2_near_peripheral", 387573, 0x21e6463bb69667f1ull},
    {"office1", "f2_parafovea", 471388, 0x070d32d176f89e6full},
    {"office1", "f2_perifovea", 454434, 0x1c57b7c2ef736238ull},
    {"office1", "f2_remainder", 290102, 0x1090e9af13bb9bd0ull},
    {"office1", "high_pair_key", 761319, 0xb5e18ea23494f16aull},
    {"office1", "index_key", 712331, 0x004acb9db4510029ull},
    {"office1", "lossless_1mm", 650972, 0xad52249180976f2dull},
    {"office1", "lossless_1mm_threads2", 650972, 0xad52249180976f2dull},
    {"office1", "low_merge", 166209, 0x55d4f4de351d7482ull},
    {"office1", "med", 271963, 0x2803c3239f416dd4ull},
    {"office1", "merge_plain", 522148, 0x9a457ebdea07d10full},
    {"office1", "small_chunks", 395748, 0xa8ed1c4abe7faf18ull},
    {"office1", "stored", 1624384, 0xa9ec2cf52cf0148aull},
    {"office1", "zstd", 721467, 0x14b0040839a206ffull},
    {"synthetic_room", "f2_fovea", 1020307, 0xea485dddd0207f47ull},
    {"synthetic_room", "f2_near_peripheral", 643417, 0xff0b85cfa3f75662ull},
    {"synthetic_room", "f2_parafovea", 817644, 0x20134cb69a793681ull},
    {"synthetic_room", "f2_perifovea", 746954, 0x2d7ff8a8318ea242ull},
    {"synthetic_room", "f2_remainder", 496906, 0xcfb23995b6e5dbfdull},
    {"synthetic_room", "high_pair_key", 1243074, 0xf6b868b371755ed1ull},
    {"synthetic_room", "index_key", 1201106, 0x8528a652e1de4451ull},
    {"synthetic_room", "lossless_1mm", 1020307, 0xea485dddd0207f47ull},
    {"synthetic_room", "lossless_1mm_threads2", 1020307, 0xea485dddd0207f47ull},
    {"synthetic_room", "low_merge", 332092, 0x8472119ce180eec9ull},
    {"synthetic_room", "med", 512553, 0x0ee1ee1ef9b8a74eull},
    {"synthetic_room", "merge_plain", 736929, 0x6f08b00278db24f1ull},
    {"synthetic_room", "small_chunks", 659910, 0x55a85de6363a8a12ull},
    {"synthetic_room", "stored", 2293910, 0xef0a9df3c208cfd2ull},
    {"synthetic_room", "zstd", 1123891, 0xb9697bf4b4083a34ull},
    {"synthetic_tiny", "f2_fovea", 636, 0x9ded9ed5d49695ebull},
    {"synthetic_tiny", "f2_near_peripheral", 553, 0xe9fa4344a605ef5eull},
    {"synthetic_tiny", "f2_parafovea", 636, 0xb394af87587b1371ull},
    {"synthetic_tiny", "f2_perifovea", 613, 0xa217ff31311ff5f2ull},
    {"synthetic_tiny", "f2_remainder", 458, 0xe47b29ff2e106b3dull},
    {"synthetic_tiny", "high_pair_key", 831, 0x884ba244f0a1ecedull},
    {"synthetic_tiny", "index_key", 744, 0xed97192b4bfc33c6ull},
    {"synthetic_tiny", "lossless_1mm", 636, 0x9ded9ed5d49695ebull},
    {"synthetic_tiny", "lossless_1mm_threads2", 636, 0x9ded9ed5d49695ebull},
    {"synthetic_tiny", "low_merge", 516, 0x875e1ac86e48aa7eull},
    {"synthetic_tiny", "med", 515, 0x7e44e83a02cf15fdull},
    {"synthetic_tiny", "merge_plain", 526, 0x16c83e31fc25bd9eull},
    {"synthetic_tiny", "small_chunks", 636, 0xc7526265ca602b73ull},
    {"synthetic_tiny", "stored", 636, 0x9ded9ed5d49695ebull},
    {"synthetic_tiny", "zstd", 636, 0x9ded9ed5d49695ebull},
};
// clang-format on

/// Deterministic synthetic clouds (no std distributions: their output is implementation-defined).
struct Lcg {
  std::uint64_t s;
  std::uint32_t next() {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<std::uint32_t>(s >> 33);
  }
  double unit() { return next() / 2147483648.0; }
};

/// A 2 m room-like cloud: surfaces with smooth colour, some exact duplicates, one cell with 700
/// points (the count escape), and sparse outliers.
Cloud synthetic_room(std::size_t n) {
  Lcg g{12345};
  Cloud c;
  c.reserve(n + 700);
  for (std::size_t i = 0; i < n; ++i) {
    const double u = g.unit() * 2, v = g.unit() * 2;
    float x, y, z;
    switch (g.next() % 4) {
      case 0: x = float(u), y = float(v), z = 0.0f; break;
      case 1: x = float(u), y = 0.0f, z = float(v * 0.8); break;
      case 2: x = 0.0f, y = float(u), z = float(v * 0.8); break;
      default: x = float(g.unit() * 4 - 1), y = float(g.unit() * 4 - 1), z = float(g.unit() * 3); break;
    }
    const auto r = static_cast<std::uint8_t>(u * 100 + v * 27), gg = static_cast<std::uint8_t>(v * 120),
               b = static_cast<std::uint8_t>(g.next() & 0x1f);
    c.push_back({x, y, z, r, gg, b});
    if (g.next() % 16 == 0) c.push_back(c.back());
  }
  for (int k = 0; k < 700; ++k) c.push_back({0.5f, 0.5f, 0.5f, std::uint8_t(k), std::uint8_t(k * 3), std::uint8_t(k * 7)});
  return c;
}

Cloud synthetic_tiny() {
  Lcg g{7};
  Cloud c;
  for (int i = 0; i < 53; ++i)
    c.push_back({float(g.unit()), float(g.unit()), float(g.unit()), std::uint8_t(g.next()), std::uint8_t(g.next()),
                 std::uint8_t(g.next())});
  return c;
}

auto key(const Point& p) { return std::make_tuple(p.x, p.y, p.z, p.r, p.g, p.b); }

/// Decodes `bytes`; unmerged, the decoded points must be exactly the input points moved to the
/// centres of their cells (the step rule of fovea_format.hpp) and colour bins, as a multiset.
void check_decode(const Cloud& in, const std::vector<std::uint8_t>& bytes, const Case& c) {
  const DecodeResult r = decode(bytes);
  ASSERT_TRUE(r.ok) << r.error;
  double step = 0.001, divisor = 8;
  int bits = 8, sampled_bits = 0;
  bool merged = false;
  for (const auto& [k, v] : c.params) {
    if (k == "merge") merged = v == "true";
    if (k == "step_m") step = std::stod(v);
    if (k == "voxel_divisor") divisor = std::stod(v);
    if (k == "color_bits") bits = std::stoi(v);
    if (k == "sampled_color_bits") sampled_bits = std::stoi(v);
  }
  if (merged) {
    EXPECT_GT(r.points.size(), 0u);
    EXPECT_LE(r.points.size(), in.size());
    return;
  }
  if (c.voxel_m > 0) {
    step = std::max(step, c.voxel_m / divisor);
    if (sampled_bits) bits = sampled_bits;
  }
  const int shift = 8 - bits;
  const int half = shift ? 1 << (shift - 1) : 0;
  auto q = [&](float v) { return static_cast<float>(std::nearbyint(double(v) * (1.0 / step)) * step); };
  auto bin = [&](std::uint8_t v) { return static_cast<std::uint8_t>(((v >> shift) << shift) | half); };
  std::vector<Point> want;
  want.reserve(in.size());
  for (const Point& p : in) want.push_back({q(p.x), q(p.y), q(p.z), bin(p.r), bin(p.g), bin(p.b)});
  std::vector<Point> got(r.points.begin(), r.points.end());
  auto less = [](const Point& a, const Point& b) { return key(a) < key(b); };
  std::sort(want.begin(), want.end(), less);
  std::sort(got.begin(), got.end(), less);
  ASSERT_EQ(got.size(), want.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < want.size(); ++i) differ += key(want[i]) != key(got[i]);
  EXPECT_EQ(differ, 0u);
}

void check_cloud(const char* cloud_name, const Cloud& in) {
  for (const Case& c : cases()) {
    const std::string where = std::string(cloud_name) + "/" + c.name;
    SCOPED_TRACE(where);
    EncodeContext ctx;
    ctx.voxel_size_m = c.voxel_m;
    const auto codec = make_codec(CodecSpec{"fovea", c.params}, "test");
    const std::vector<std::uint8_t> bytes = encode(*codec, in, ctx);
    const Golden* g = nullptr;
    for (const Golden& k : kGolden)
      if (std::string(k.cloud) == cloud_name && std::string(k.name) == c.name) g = &k;
    char line[160];
    std::snprintf(line, sizeof line, "{\"%s\", \"%s\", %zu, 0x%016" PRIx64 "ull},", cloud_name, c.name, bytes.size(),
                  fnv1a(bytes));
    if (!g) {
      ADD_FAILURE() << "no golden digest; this encoder gives " << line;
    } else {
      EXPECT_EQ(bytes.size(), g->size) << line;
      EXPECT_EQ(fnv1a(bytes), g->digest) << line;
    }
    // The same bytes a second time (scratch memory reused from the first call).
    EXPECT_TRUE(encode(*codec, in, ctx) == bytes);
    check_decode(in, bytes, c);
  }
}

TEST(FoveaCodecGolden, SyntheticCloudsEncodeToThePinnedBytes) {
  check_cloud("synthetic_room", synthetic_room(300000));
  check_cloud("synthetic_tiny", synthetic_tiny());
}

TEST(FoveaCodecGolden, Office1EncodesToThePinnedBytes) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  check_cloud("office1", load_cloud(path));
}

TEST(FoveaCodecGolden, FivePeopleEncodesToThePinnedBytes) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/five_people.pcd");
  check_cloud("five_people", load_cloud(path));
}

}  // namespace
}  // namespace fovea::codec
