// ElasticFusion .klg logs: write the synthetic source, read it back; broken logs fail cleanly.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>

#include "capture_test_util.hpp"
#include "fovea/server/capture/datasets.hpp"

namespace fovea::server::capture {
namespace {

namespace fs = std::filesystem;
using test::error_of;
using test::TempDir;

std::vector<Frame> write_log(const std::string& path, const KlgWriter::Options& o, std::uint64_t n = 5) {
  synth::SyntheticSource src(test::small_synthetic("living_room", n, true, 160, 120));
  KlgWriter w(path, 160, 120, o);
  std::vector<Frame> frames;
  while (auto f = src.next()) {
    w.write(*f);
    frames.push_back(std::move(*f));
  }
  EXPECT_EQ(w.frames_written(), n);
  w.close();
  return frames;
}

DatasetOptions klg_options(int w = 160, int h = 120) {
  DatasetOptions o;
  o.width = w;
  o.height = h;
  return o;
}

double colour_psnr(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b) {
  double se = 0;
  for (std::size_t i = 0; i < a.size(); ++i) se += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
  const double mse = se / static_cast<double>(a.size());
  return mse == 0 ? 99.0 : 10 * std::log10(255.0 * 255.0 / mse);
}

TEST(Klg, RoundTripCompressedAsLogger2WritesIt) {
  TempDir dir;
  const auto want = write_log(dir / "a.klg", {});
  KlgSource src(dir / "a.klg", klg_options());
  const SourceInfo info = src.info();
  EXPECT_EQ(info.type, "klg");
  EXPECT_FALSE(info.has_ground_truth);
  EXPECT_EQ(*info.frame_count, want.size());
  EXPECT_DOUBLE_EQ(info.intrinsics.fx, 528.0);  // ElasticFusion's defaults, the format has none
  EXPECT_NEAR(info.rate_hz, 30.0, 0.01);
  for (const Frame& w : want) {
    Frame f;
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.timestamp_ns, w.timestamp_ns) << "microsecond timestamps";
    for (std::size_t i = 0; i < f.pixels(); ++i) {
      const float mm = w.depth_m[i] > 0 ? std::nearbyint(w.depth_m[i] * 1000.f) / 1000.f : 0.f;
      ASSERT_NEAR(f.depth_m[i], mm, 1e-6) << "zlib depth is lossless at millimetres";
    }
    EXPECT_GT(colour_psnr(f.rgb, w.rgb), 30.0) << "JPEG colour, same channel order";
    EXPECT_FALSE(f.T_world_camera);
  }
  Frame f;
  EXPECT_FALSE(src.read(f));
  src.rewind();
  ASSERT_TRUE(src.read(f));
  EXPECT_EQ(f.timestamp_ns, want[0].timestamp_ns);
}

TEST(Klg, RoundTripRawIsExactAndTheLogIsLarger) {
  TempDir dir;
  KlgWriter::Options raw;
  raw.compress_depth = false;
  raw.jpeg_colour = false;
  const auto want = write_log(dir / "raw.klg", raw, 3);
  write_log(dir / "z.klg", {}, 3);
  EXPECT_EQ(fs::file_size(dir / "raw.klg"), 4 + 3 * (16 + 160 * 120 * 5));
  EXPECT_LT(fs::file_size(dir / "z.klg"), fs::file_size(dir / "raw.klg") / 2);
  KlgSource src(dir / "raw.klg", klg_options());
  for (const Frame& w : want) {
    Frame f;
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.rgb, w.rgb);
  }
}

/// Byte offset of frame k's header in a log of identical-size raw frames.
long raw_offset(int k) { return 4 + k * (16 + 160 * 120 * 5); }

void patch(const std::string& path, long offset, const void* bytes, std::size_t n) {
  std::string s = test::read_file(path);
  std::memcpy(s.data() + offset, bytes, n);
  test::write_file(path, s);
}

TEST(Klg, TruncatedLogNamesTheFrame) {
  TempDir dir;
  write_log(dir / "a.klg", {});
  const std::string s = test::read_file(dir / "a.klg");
  test::write_file(dir / "cut.klg", s.substr(0, s.size() - 100));
  const std::string e = error_of([&] { KlgSource k(dir / "cut.klg", klg_options()); });
  EXPECT_NE(e.find("cut.klg: truncated: frame 4"), std::string::npos) << e;
  test::write_file(dir / "tiny.klg", "ab");
  EXPECT_NE(error_of([&] { KlgSource k(dir / "tiny.klg", klg_options()); }).find("too short"), std::string::npos);
  test::write_file(dir / "extra.klg", s + "junk");
  EXPECT_NE(error_of([&] { KlgSource k(dir / "extra.klg", klg_options()); }).find("4 bytes after the 5 frames"),
            std::string::npos);
  EXPECT_NE(error_of([&] { KlgSource k(dir / "none.klg", klg_options()); }).find("none.klg: no such file"),
            std::string::npos);
}

TEST(Klg, ImpossibleSizesAreRejectedBeforeAllocating) {
  TempDir dir;
  KlgWriter::Options raw;
  raw.compress_depth = false;
  raw.jpeg_colour = false;
  write_log(dir / "a.klg", raw, 3);
  const std::int32_t huge = 0x7fffffff;
  patch(dir / "a.klg", raw_offset(1) + 8, &huge, 4);
  const std::string e = error_of([&] { KlgSource k(dir / "a.klg", klg_options()); });
  EXPECT_NE(e.find("frame 1 (byte"), std::string::npos) << e;
  EXPECT_NE(e.find("depth size 2147483647 bytes is impossible"), std::string::npos) << e;
  const std::int32_t negative = -5;
  write_log(dir / "b.klg", raw, 3);
  patch(dir / "b.klg", 0, &negative, 4);
  EXPECT_NE(error_of([&] { KlgSource k(dir / "b.klg", klg_options()); }).find("negative frame count"),
            std::string::npos);
}

TEST(Klg, WrongImageSizeIsExplained) {
  TempDir dir;
  write_log(dir / "a.klg", {});
  // A 160×120 log read as 640×480: the compressed depth inflates to too few bytes.
  KlgSource k(dir / "a.klg", klg_options(640, 480));
  Frame f;
  try {
    k.read(f);
    FAIL();
  } catch (const FrameError& e) {
    EXPECT_NE(std::string(e.what()).find("a.klg: frame 0: depth decompresses to 38400 bytes, 640x480 needs 614400"),
              std::string::npos)
        << e.what();
  }
}

TEST(Klg, CorruptPayloadsAndBackwardTimeAreFrameErrors) {
  TempDir dir;
  write_log(dir / "a.klg", {}, 4);
  // Corrupt frame 1's zlib stream: locate it by walking the headers.
  std::string s = test::read_file(dir / "a.klg");
  long pos = 4;
  std::vector<long> hdr;
  for (int i = 0; i < 4; ++i) {
    hdr.push_back(pos);
    std::int32_t db, cb;
    std::memcpy(&db, s.data() + pos + 8, 4);
    std::memcpy(&cb, s.data() + pos + 12, 4);
    pos += 16 + db + cb;
  }
  s[hdr[1] + 16] ^= 0x55;
  s[hdr[1] + 17] ^= 0x55;
  // Frame 2's colour: not a JPEG.
  std::int32_t db2;
  std::memcpy(&db2, s.data() + hdr[2] + 8, 4);
  std::memset(s.data() + hdr[2] + 16 + db2, 0, 64);
  // Frame 3 goes back in time.
  const std::int64_t early = 5;
  std::memcpy(s.data() + hdr[3], &early, 8);
  test::write_file(dir / "bad.klg", s);
  KlgSource k(dir / "bad.klg", klg_options());
  Frame f;
  ASSERT_TRUE(k.read(f));
  const char* want[] = {"bad.klg: frame 1: depth is not valid zlib data", "bad.klg: frame 2: cannot decode JPEG",
                        "bad.klg: frame 3: timestamp 5 us goes backwards"};
  for (const char* w : want) {
    try {
      k.read(f);
      ADD_FAILURE() << "no error for " << w;
    } catch (const FrameError& e) {
      EXPECT_NE(std::string(e.what()).find(w), std::string::npos) << e.what();
    }
  }
  EXPECT_FALSE(k.read(f));
}

TEST(Klg, WriterRejectsFramesOfAnotherSize) {
  TempDir dir;
  KlgWriter w(dir / "a.klg", 320, 240);
  synth::SyntheticSource src(test::small_synthetic("office", 1, false, 160, 120));
  auto f = src.next();
  ASSERT_TRUE(f);
  EXPECT_THROW(w.write(*f), std::invalid_argument);
  EXPECT_NE(error_of([&] { KlgWriter bad("/nonexistent/dir/a.klg", 640, 480); }).find("cannot create file"),
            std::string::npos);
}

}  // namespace
}  // namespace fovea::server::capture
