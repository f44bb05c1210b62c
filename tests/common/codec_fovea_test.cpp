// The `fovea` codec in detail: exact reconstruction rule (every point at the centre of its grid
// cell, so within half a step of its source; colours at their bin centres), the step rule for
// sampled regions, merging, determinism across threads and chunks, refusals, hostile payloads and
// a real Kinect cloud against PCL's octree compression.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <functional>
#include <map>
#include <mutex>
#include <thread>
#include <tuple>

#include "common/codec_test_util.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/metrics.hpp"
#include "fovea_test_data.hpp"

namespace fovea::codec {
namespace {

using test::random_cloud;
using Params = std::vector<std::pair<std::string, std::string>>;

std::unique_ptr<Codec> fovea(Params p = {}) { return make_codec(CodecSpec{"fovea", std::move(p)}, "test"); }

std::string num(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

auto key(const Point& p) { return std::make_tuple(p.x, p.y, p.z, p.r, p.g, p.b); }

/// What the decoder must return for `in`: every point at round(p / step) * step, every channel at
/// the centre of its color_bits bin; as a sorted list (the codec reorders along the Morton curve).
std::vector<Point> expected(const Cloud& in, double step, int bits) {
  std::vector<Point> out;
  const int shift = 8 - bits;
  const int half = shift ? 1 << (shift - 1) : 0;
  auto q = [&](float v) { return static_cast<float>(std::nearbyint(double(v) * (1.0 / step)) * step); };
  auto c = [&](std::uint8_t v) { return static_cast<std::uint8_t>(((v >> shift) << shift) | half); };
  for (const Point& p : in) out.push_back({q(p.x), q(p.y), q(p.z), c(p.r), c(p.g), c(p.b)});
  std::sort(out.begin(), out.end(), [](const Point& a, const Point& b) { return key(a) < key(b); });
  return out;
}

std::vector<Point> sorted(Cloud c) {
  std::sort(c.begin(), c.end(), [](const Point& a, const Point& b) { return key(a) < key(b); });
  return c;
}

DecodeResult round_trip(const Codec& codec, const Cloud& in, const EncodeContext& ctx = {}, unsigned threads = 1) {
  DecodeLimits limits;
  limits.threads = threads;
  return decode(encode(codec, in, ctx), limits);
}

TEST(FoveaCodec, EveryPointIsItsCellCentreWithinHalfAStep) {
  for (double step : {0.0001, 0.001, 0.005, 0.01, 0.3}) {
    for (int bits : {1, 4, 5, 7, 8}) {
      SCOPED_TRACE("step " + num(step) + " m, " + std::to_string(bits) + " colour bits");
      const Cloud in = random_cloud(20000, static_cast<unsigned>(bits * 1000 + step * 1e4));
      const DecodeResult r = round_trip(*fovea({{"step_m", num(step)}, {"color_bits", std::to_string(bits)}}), in);
      ASSERT_TRUE(r.ok) << r.error;
      ASSERT_EQ(r.points.size(), in.size());
      const auto want = expected(in, step, bits);
      const auto got = sorted(r.points);
      for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << i;
      // The reconstruction rule is within half a step (plus float rounding) of every source.
      for (const Point& p : in) {
        const double tol = step / 2 + 4 * std::numeric_limits<float>::epsilon() * std::max({1.f, std::abs(p.x), std::abs(p.y), std::abs(p.z)});
        for (float v : {p.x, p.y, p.z}) {
          const double d = static_cast<float>(std::nearbyint(double(v) / step) * step);
          ASSERT_LE(std::abs(d - v), tol);
        }
      }
      // And every channel's bin centre within half a bin of its source.
      const int shift = 8 - bits, half = shift ? 1 << (shift - 1) : 0;
      for (const Point& p : in)
        for (int v : {p.r, p.g, p.b}) ASSERT_LE(std::abs((((v >> shift) << shift) | half) - v), half);
    }
  }
}

TEST(FoveaCodec, LosslessColourAtOneMillimetreIsExact) {
  const Cloud in = random_cloud(50000, 3);
  const DecodeResult r = round_trip(*fovea(), in);
  ASSERT_TRUE(r.ok) << r.error;
  const auto want = expected(in, 0.001, 8);
  const auto got = sorted(r.points);
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << i;
}

TEST(FoveaCodec, SampledRegionsUseAStepFromTheirVoxelSize) {
  // step = max(step_m, voxel_size / voxel_divisor): 0.08 / 8 = 1 cm; 0.004 / 8 < 1 mm → 1 mm.
  const Cloud in = random_cloud(5000, 5);
  struct Row {
    double voxel, divisor, step;
  };
  for (const Row& row : {Row{0.08, 8, 0.01}, Row{0.004, 8, 0.001}, Row{0.08, 2, 0.04}, Row{0, 8, 0.001}}) {
    SCOPED_TRACE("voxel " + num(row.voxel) + ", divisor " + num(row.divisor));
    const DecodeResult r = round_trip(*fovea({{"voxel_divisor", num(row.divisor)}}), in, EncodeContext{row.voxel});
    ASSERT_TRUE(r.ok) << r.error;
    const auto want = expected(in, row.step, 8);
    const auto got = sorted(r.points);
    for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << i;
  }
}

TEST(FoveaCodec, SampledRegionsUseSampledColourBitsAndTheFoveaKeepsColorBits) {
  // sampled_color_bits applies where voxel_size_m > 0 only; an unsampled region keeps color_bits.
  const Cloud in = random_cloud(5000, 6);
  const auto codec = fovea({{"sampled_color_bits", "5"}});
  const DecodeResult fovea_region = round_trip(*codec, in, EncodeContext{0});
  const DecodeResult sampled_region = round_trip(*codec, in, EncodeContext{0.004});  // 1 mm step
  ASSERT_TRUE(fovea_region.ok) << fovea_region.error;
  ASSERT_TRUE(sampled_region.ok) << sampled_region.error;
  for (const auto& [r, bits] : {std::pair{&fovea_region, 8}, std::pair{&sampled_region, 5}}) {
    const auto want = expected(in, 0.001, bits);
    const auto got = sorted(r->points);
    ASSERT_EQ(got.size(), want.size());
    for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << bits << " bits, point " << i;
  }
  EXPECT_THROW(fovea({{"sampled_color_bits", "9"}}), ::fovea::InputError);
}

TEST(FoveaCodec, MergeKeepsOnePointPerCellWithTheMeanColour) {
  // Three points in one 1 cm cell, one alone in another.
  const Cloud in = {{0.101f, 0.2f, 0.3f, 10, 20, 30}, {0.102f, 0.2f, 0.3f, 11, 20, 40}, {0.103f, 0.201f, 0.299f, 12, 23, 50},
                    {0.5f, 0.5f, 0.5f, 200, 100, 0}};
  const auto codec = fovea({{"step_m", "0.01"}, {"merge", "true"}});
  EXPECT_FALSE(codec->preserves_count());
  const DecodeResult r = round_trip(*codec, in);
  ASSERT_TRUE(r.ok) << r.error;
  ASSERT_EQ(r.points.size(), 2u);
  const auto got = sorted(r.points);
  EXPECT_FLOAT_EQ(got[0].x, 0.1f);
  EXPECT_FLOAT_EQ(got[0].y, 0.2f);
  EXPECT_FLOAT_EQ(got[0].z, 0.3f);
  EXPECT_EQ(got[0].r, 11);
  EXPECT_EQ(got[0].g, 21);  // (20 + 20 + 23 + 1) / 3
  EXPECT_EQ(got[0].b, 40);
  EXPECT_EQ(got[1].r, 200);
}

TEST(FoveaCodec, RefinedMergePutsEachCellsPointAtItsCentroid) {
  // 1 cm cells, centroids on a 2.5 mm grid (2 bits). The first cell's points fall on fine cells
  // x = 40, 42, 42 and y = 84, 86, 86: centroid (41, 85) → (0.1025, 0.2125); a lone point stays
  // on its own fine cell.
  const Cloud in = {{0.101f, 0.210f, 0.3f, 10, 20, 30}, {0.104f, 0.214f, 0.3f, 11, 20, 40}, {0.105f, 0.216f, 0.3f, 12, 23, 50},
                    {0.5071f, 0.5f, 0.5f, 200, 100, 0}};
  const DecodeResult r =
      round_trip(*fovea({{"step_m", "0.01"}, {"merge", "true"}, {"merge_refine_bits", "2"}}), in);
  ASSERT_TRUE(r.ok) << r.error;
  ASSERT_EQ(r.points.size(), 2u);
  const auto got = sorted(r.points);
  EXPECT_NEAR(got[0].x, 0.1025, 1e-6);
  EXPECT_NEAR(got[0].y, 0.2125, 1e-6);
  EXPECT_NEAR(got[0].z, 0.3, 1e-6);
  EXPECT_EQ(got[0].g, 21);
  EXPECT_NEAR(got[1].x, 0.5075, 1e-6);
  EXPECT_NEAR(got[1].y, 0.5, 1e-6);
  // A cell is 2^k fine cells of the origin's grid: with k = 1 and a 5 mm fine grid, fine cells
  // 0 and 1 (x in [-2.5, 7.5) mm) make one 1 cm cell, fine cell 2 starts the next.
  const auto codec = fovea({{"step_m", "0.01"}, {"merge", "true"}, {"merge_refine_bits", "1"}});
  EXPECT_EQ(round_trip(*codec, Cloud{{0.0001f, 0.f, 0.f}, {0.0074f, 0.f, 0.f}}).points.size(), 1u);
  EXPECT_EQ(round_trip(*codec, Cloud{{0.0074f, 0.f, 0.f}, {0.0076f, 0.f, 0.f}}).points.size(), 2u);
}

TEST(FoveaCodec, OutputIsTheSameWhateverTheThreadCount) {
  const Cloud in = random_cloud(300000, 8);
  const auto ref = encode(*fovea({{"threads", "1"}}), in);
  for (const char* t : {"2", "3", "0"}) EXPECT_EQ(encode(*fovea({{"threads", t}}), in), ref) << t << " threads";
  const DecodeResult one = decode(ref, DecodeLimits{20'000'000, 1});
  const DecodeResult many = decode(ref, DecodeLimits{20'000'000, 4});
  ASSERT_TRUE(one.ok && many.ok);
  ASSERT_EQ(one.points.size(), many.points.size());
  for (std::size_t i = 0; i < one.points.size(); ++i) ASSERT_TRUE(one.points[i] == many.points[i]) << i;
}

TEST(FoveaCodec, OutputIsTheSameOnEveryExecutor) {
  // The caller's executor decides where the tasks run, never what is coded: serial, a pool, a pool
  // whose callers are themselves its tasks (as regions encoded on the server's pool), and posts.
  const Cloud in = random_cloud(200000, 9);
  const auto codec = fovea({{"threads", "4"}, {"chunk_points", "16384"}});
  const auto ref = encode(*codec, in, {0, serial_for()});
  WorkerPool pool(2);
  EXPECT_EQ(encode(*codec, in, {0, pool.executor()}), ref) << "pool";
  EXPECT_EQ(encode(*codec, in), ref) << "shared pool";
  std::vector<std::vector<std::uint8_t>> nested(3);
  pool.parallel_for(3, [&](std::size_t k) { nested[k] = encode(*codec, in, {0, pool.executor()}); });
  for (const auto& b : nested) EXPECT_EQ(b, ref) << "nested on the same pool";
  std::mutex m;
  std::vector<std::thread> posted;
  const ParallelFor on_threads = parallel_for_on(
      [&](std::function<void()> task) {
        std::lock_guard lk(m);
        posted.emplace_back(std::move(task));
      },
      2);
  EXPECT_EQ(encode(*codec, in, {0, on_threads}), ref) << "posted";
  for (auto& t : posted) t.join();
  EXPECT_FALSE(posted.empty());
  DecodeLimits limits{20'000'000, 4, serial_for()};
  const DecodeResult serial = decode(ref, limits);
  limits.parallel = pool.executor();
  const DecodeResult pooled = decode(ref, limits);
  ASSERT_TRUE(serial.ok && pooled.ok) << serial.error << pooled.error;
  ASSERT_EQ(serial.points.size(), pooled.points.size());
  for (std::size_t i = 0; i < serial.points.size(); ++i) ASSERT_TRUE(serial.points[i] == pooled.points[i]) << i;
}

TEST(FoveaCodec, ManySmallChunksRoundTrip) {
  // Duplicates straddle the nominal chunk boundaries, which must move to a cell boundary.
  Cloud in = random_cloud(40000, 12);
  for (std::size_t i = 1; i < in.size(); i += 3) in[i] = {in[i - 1].x, in[i - 1].y, in[i - 1].z, 1, 2, 3};
  for (const char* merge : {"false", "true"}) {
    const auto codec = fovea({{"chunk_points", "1024"}, {"merge", merge}, {"step_m", "0.002"}});
    const auto bytes = encode(*codec, in);
    const DecodeResult r = decode(bytes, DecodeLimits{20'000'000, 2});
    ASSERT_TRUE(r.ok) << r.error;
    if (std::string(merge) == "false") {
      const auto want = expected(in, 0.002, 8);
      const auto got = sorted(r.points);
      ASSERT_EQ(got.size(), want.size());
      for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << i;
    } else {
      std::map<std::tuple<float, float, float>, int> cells;
      for (const Point& p : expected(in, 0.002, 8)) ++cells[{p.x, p.y, p.z}];
      EXPECT_EQ(r.points.size(), cells.size());
    }
  }
}

TEST(FoveaCodec, EveryEntropyModeRoundTrips) {
  const Cloud in = random_cloud(30000, 14);
  const auto want = expected(in, 0.001, 8);
  std::size_t stored = 0;
  for (const char* mode : {"rans", "zstd", "stored"}) {
    const auto bytes = encode(*fovea({{"entropy", mode}}), in);
    if (std::string(mode) == "stored") stored = bytes.size();
    const DecodeResult r = decode(bytes);
    ASSERT_TRUE(r.ok) << mode << ": " << r.error;
    const auto got = sorted(r.points);
    for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << mode << " " << i;
  }
  EXPECT_LT(encode(*fovea(), in).size(), stored);
}

TEST(FoveaCodec, CloudsItCannotRepresentAreRefused) {
  Cloud in = random_cloud(10, 1);
  in[3].y = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(encode(*fovea(), in), std::invalid_argument);
  in[3].y = std::numeric_limits<float>::infinity();
  EXPECT_THROW(encode(*fovea(), in), std::invalid_argument);
  in[3].y = 3000.0f;  // 3 km at 1 mm: more than 2^21 steps
  EXPECT_THROW(encode(*fovea(), in), std::invalid_argument);
  EXPECT_NO_THROW(encode(*fovea({{"step_m", "0.01"}}), in));
}

TEST(FoveaCodec, CompressesBelowRaw) {
  const Cloud in = random_cloud(100000, 2);
  const auto raw = encode(*make_codec(CodecSpec{"raw", {}}, "t"), in);
  EXPECT_LT(encode(*fovea(), in).size(), raw.size() * 2 / 3);
  EXPECT_LT(encode(*fovea({{"step_m", "0.01"}, {"color_bits", "4"}}), in).size(), raw.size() / 3);
}

// ---- hostile payloads (valid checksum, forged contents) ------------------------------------

std::vector<std::uint8_t> forged(const std::vector<std::uint8_t>& payload, std::uint32_t count) {
  std::vector<std::uint8_t> b = {'F', 'V', 'C', 'D', kEnvelopeVersion, static_cast<std::uint8_t>(CodecId::fovea), 1, 0};
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<std::uint8_t>(count >> (8 * i)));
  for (int i = 0; i < 8; ++i) b.push_back(0);  // size and checksum, filled by reseal
  for (std::uint8_t v : payload) b.push_back(v);
  test::reseal(b);
  return b;
}

std::vector<std::uint8_t> header(std::uint8_t flags, std::uint8_t bits, std::uint8_t depth, double step) {
  std::vector<std::uint8_t> p = {flags, bits, depth, 0};
  std::uint64_t s;
  std::memcpy(&s, &step, 8);
  for (int i = 0; i < 8; ++i) p.push_back(static_cast<std::uint8_t>(s >> (8 * i)));
  for (int i = 0; i < 12; ++i) p.push_back(0);  // qmin
  return p;
}

TEST(FoveaCodec, ForgedHeadersAreRejected) {
  struct Bad {
    const char* what;
    std::vector<std::uint8_t> payload;
    std::uint32_t count;
  };
  auto with = [](std::vector<std::uint8_t> p, std::initializer_list<std::uint8_t> more) {
    for (std::uint8_t v : more) p.push_back(v);
    return p;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Bad> cases = {
      {"truncated header", {1, 8, 3}, 10},
      {"unknown flags", with(header(0x80, 8, 3, 0.001), {1, 1, 1, 0}), 10},
      {"colour bits 0", with(header(0, 0, 3, 0.001), {1, 1, 1, 0}), 10},
      {"colour bits 9", with(header(0, 9, 3, 0.001), {1, 1, 1, 0}), 10},
      {"depth 22", with(header(0, 8, 22, 0.001), {1, 1, 1, 0}), 10},
      {"NaN step", with(header(0, 8, 3, nan), {1, 1, 1, 0}), 10},
      {"huge step", with(header(0, 8, 3, 1e30), {1, 1, 1, 0}), 10},
      {"no chunks", with(header(0, 8, 3, 0.001), {0}), 10},
      {"more chunks than points", with(header(0, 8, 3, 0.001), {11}), 10},
      {"chunk of 2^60 cells", with(header(0, 8, 3, 0.001), {1, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x10, 1, 0}), 10},
      {"more cells than the octree holds", with(header(0, 8, 1, 0.001), {1, 9, 10, 0}), 10},
      {"points beyond the envelope count", with(header(0, 8, 3, 0.001), {1, 5, 50, 0}), 10},
      {"chunk bytes beyond the payload", with(header(0, 8, 3, 0.001), {1, 5, 10, 0x7f}), 10},
      {"merged chunk with duplicates", with(header(1, 8, 3, 0.001), {1, 5, 10, 0}), 10},
      {"prefix deeper than the tree", with(header(0, 8, 3, 0.001), {1, 1, 1, 2, 4, 0}), 1},
      {"prefix code out of range", with(header(0, 8, 1, 0.001), {1, 1, 1, 2, 1, 9}), 1},
  };
  for (const Bad& c : cases) {
    const DecodeResult r = decode(forged(c.payload, c.count));
    EXPECT_FALSE(r.ok) << c.what;
    EXPECT_NE(r.error.find("fovea payload:"), std::string::npos) << c.what << ": " << r.error;
  }
}

TEST(FoveaCodec, AClaimOfManyPointsInATinyPayloadFailsWithoutAllocatingThem) {
  // One chunk claiming 10 million cells, and a constant occupancy block "every node full": the
  // node counts outgrow the cells only after the tree has been checked level by level.
  std::vector<std::uint8_t> p = header(0, 8, 21, 0.001);
  for (std::uint8_t v : {1, 0x80, 0xad, 0xe2, 0x04, 0x80, 0xad, 0xe2, 0x04, 44, 0, 0}) p.push_back(v);
  for (int d = 0; d < 21; ++d) p.push_back(1), p.push_back(0xff);  // constant blocks of 0xff
  const DecodeResult r = decode(forged(p, 10'000'000));
  EXPECT_FALSE(r.ok);
  EXPECT_FALSE(r.error.empty());
}

// ---- real data -----------------------------------------------------------------------------

TEST(FoveaCodec, Office1LosslessColourAtOneMillimetre) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud in = load_cloud(path);
  const auto bytes = encode(*fovea(), in);
  const DecodeResult r = decode(bytes);
  ASSERT_TRUE(r.ok) << r.error;
  const auto want = expected(in, 0.001, 8);
  const auto got = sorted(r.points);
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) ASSERT_TRUE(key(want[i]) == key(got[i])) << i;
  // Kinect geometry and colour compress: well under a third of raw's 120 bits a point.
  EXPECT_LT(8.0 * bytes.size() / in.size(), 40.0);
}

TEST(FoveaCodec, Office1BeatsPclAtEachOnlineProfilesPrecision) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud in = load_cloud(path);
  struct Level {
    const char* profile;
    Params fovea;
  };
  const Level levels[] = {
      {"LOW_RES_ONLINE_COMPRESSION_WITH_COLOR",
       {{"step_m", "0.01"}, {"color_bits", "4"}, {"merge", "true"}, {"merge_refine_bits", "1"}}},
      {"MED_RES_ONLINE_COMPRESSION_WITH_COLOR", {{"step_m", "0.005"}, {"color_bits", "5"}}},
      {"HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR", {{"step_m", "0.0001"}, {"color_bits", "7"}}},
  };
  for (const Level& l : levels) {
    SCOPED_TRACE(l.profile);
    const auto pcl = encode(*make_codec(CodecSpec{"pcl_octree", {{"profile", l.profile}}}, "t"), in);
    const auto ours = encode(*fovea(l.fovea), in);
    const DecodeResult dp = decode(pcl), df = decode(ours);
    ASSERT_TRUE(dp.ok && df.ok);
    EXPECT_LE(ours.size(), pcl.size());
    EXPECT_GE(psnr_d1(in, df.points).psnr_db, psnr_d1(in, dp.points).psnr_db);
    EXPECT_GE(psnr_y(in, df.points).psnr_db, psnr_y(in, dp.points).psnr_db - 0.5);
  }
}

}  // namespace
}  // namespace fovea::codec
