// The 7-Scenes `frames` reader: on fixtures the synthetic renderer writes, on the real redkitchen
// frames, and on broken directories (each error names the file and the frame).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "capture_test_util.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea_test_data.hpp"

namespace fovea::server::capture {
namespace {

namespace fs = std::filesystem;
using test::error_of;
using test::TempDir;

/// Writes `n` synthetic frames in the 7-Scenes layout and returns them as rendered.
std::vector<Frame> make_fixture(const std::string& dir, std::uint64_t n = 4, int w = 160, int h = 120) {
  synth::SyntheticSource src(test::small_synthetic("office", n, true, w, h));
  EXPECT_EQ(export_frames_dataset(src, dir, 0), n);
  src.rewind();
  std::vector<Frame> frames;
  while (auto f = src.next()) frames.push_back(std::move(*f));
  return frames;
}

std::string stem(const std::string& dir, int n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "/frame-%06d", n);
  return dir + buf;
}

TEST(FramesSource, ReadsBackWhatTheRendererWrote) {
  TempDir dir;
  const auto want = make_fixture(dir.str());
  FramesSource src(dir.str(), DatasetOptions{});
  const SourceInfo info = src.info();
  EXPECT_EQ(info.type, "frames");
  EXPECT_TRUE(info.has_ground_truth);
  ASSERT_TRUE(info.frame_count);
  EXPECT_EQ(*info.frame_count, want.size());
  EXPECT_EQ(info.intrinsics.width, 160);
  EXPECT_DOUBLE_EQ(info.intrinsics.fx, want[0].intrinsics.fx);
  EXPECT_DOUBLE_EQ(info.intrinsics.cy, want[0].intrinsics.cy);
  for (const Frame& w : want) {
    Frame f;
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.index, w.index);
    EXPECT_EQ(f.timestamp_ns, w.timestamp_ns) << "30 Hz timestamps, as rendered";
    EXPECT_EQ(f.rgb, w.rgb) << "PNG colour is lossless";
    for (std::size_t i = 0; i < f.pixels(); ++i)
      ASSERT_NEAR(f.depth_m[i], w.depth_m[i], 0.0005 + 1e-6) << "millimetre depth";
    ASSERT_TRUE(f.T_world_camera);
    EXPECT_LT((f.T_world_camera->matrix() - w.T_world_camera->matrix()).cwiseAbs().maxCoeff(), 1e-12);
  }
  Frame end;
  EXPECT_FALSE(src.read(end));
  src.rewind();
  ASSERT_TRUE(src.read(end));
  EXPECT_EQ(end.index, 0u);
}

/// The pose file of a 7-Scenes frame, parsed here independently of the reader.
Eigen::Matrix4d pose_file(const std::string& path) {
  std::ifstream in(path);
  Eigen::Matrix4d m;
  for (int i = 0; i < 16; ++i) in >> m(i / 4, i % 4);
  EXPECT_TRUE(in) << path;
  return m;
}

TEST(FramesSource, RedKitchenHundredFramesWithTheirPoses) {
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.color.jpg");
  const std::string root = fs::path(dir).parent_path().string();
  FramesSource src(root, DatasetOptions{});
  const SourceInfo info = src.info();
  ASSERT_TRUE(info.frame_count);
  EXPECT_EQ(*info.frame_count, 100u);
  EXPECT_TRUE(info.has_ground_truth);
  EXPECT_EQ(info.intrinsics.width, 640);
  EXPECT_EQ(info.intrinsics.height, 480);
  EXPECT_DOUBLE_EQ(info.intrinsics.fx, 585.0);
  EXPECT_DOUBLE_EQ(info.intrinsics.fy, 585.0);
  EXPECT_DOUBLE_EQ(info.intrinsics.cx, 320.0);
  EXPECT_DOUBLE_EQ(info.intrinsics.cy, 240.0);
  Frame f;
  int n = 0;
  while (src.read(f)) {
    ASSERT_EQ(f.index, static_cast<std::uint64_t>(n));
    ASSERT_EQ(f.width(), 640);
    ASSERT_EQ(f.rgb.size(), 640u * 480 * 3);
    const Eigen::Matrix4d want = pose_file(stem(root, n) + ".pose.txt");
    ASSERT_TRUE(f.T_world_camera);
    // Equal up to the re-orthonormalization (the files' rotations are orthonormal to ~1e-4).
    EXPECT_LT((f.T_world_camera->matrix() - want).cwiseAbs().maxCoeff(), 2e-4) << "frame " << n;
    const Eigen::Vector3d want_t = want.topRightCorner<3, 1>();
    EXPECT_TRUE(f.T_world_camera->translation() == want_t) << "translations are taken as written";
    std::size_t valid = 0;
    for (float d : f.depth_m) {
      if (d == 0) continue;
      ++valid;
      ASSERT_GT(d, 0.2f);
      ASSERT_LT(d, 10.f);
    }
    EXPECT_GT(valid, f.pixels() / 2) << "frame " << n;
    ++n;
  }
  EXPECT_EQ(n, 100);
  // Consecutive Kinect frames at 30 Hz: the camera moves by centimetres, not metres.
  src.rewind();
  Frame a, b;
  ASSERT_TRUE(src.read(a));
  ASSERT_TRUE(src.read(b));
  EXPECT_LT((a.T_world_camera->translation() - b.T_world_camera->translation()).norm(), 0.05);
}

TEST(FramesSource, RedKitchenUpAxisRotatesThePoses) {
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen/frame-000000.color.jpg");
  const std::string root = fs::path(dir).parent_path().string();
  DatasetOptions flipped;
  flipped.up_axis = "-y";
  FramesSource a(root, DatasetOptions{}), b(root, flipped);
  Frame fa, fb;
  ASSERT_TRUE(a.read(fa));
  ASSERT_TRUE(b.read(fb));
  const Eigen::Vector3d ta = fa.T_world_camera->translation(), tb = fb.T_world_camera->translation();
  EXPECT_NEAR(tb.x(), ta.x(), 1e-12);
  EXPECT_NEAR(tb.y(), -ta.y(), 1e-12);
  EXPECT_NEAR(tb.z(), -ta.z(), 1e-12);
  EXPECT_EQ(fa.depth_m, fb.depth_m);
}

TEST(FramesSource, MissingFrameIsNamed) {
  TempDir dir;
  make_fixture(dir.str());
  for (const char* ext : {".color.png", ".depth.png", ".pose.txt"}) fs::remove(stem(dir.str(), 2) + ext);
  const std::string e = error_of([&] { FramesSource s(dir.str(), {}); });
  EXPECT_NE(e.find("frame-000002"), std::string::npos) << e;
  EXPECT_NE(e.find("frame 2 is missing"), std::string::npos) << e;
}

TEST(FramesSource, MissingDepthOrPoseIsNamed) {
  TempDir dir;
  make_fixture(dir.str());
  fs::remove(stem(dir.str(), 1) + ".depth.png");
  std::string e = error_of([&] { FramesSource s(dir.str(), {}); });
  EXPECT_NE(e.find("frame-000001.depth.png"), std::string::npos) << e;
  EXPECT_NE(e.find("missing depth image of frame 1"), std::string::npos) << e;

  TempDir dir2;
  make_fixture(dir2.str());
  fs::remove(stem(dir2.str(), 3) + ".pose.txt");
  e = error_of([&] { FramesSource s(dir2.str(), {}); });
  EXPECT_NE(e.find("frame-000003.pose.txt"), std::string::npos) << e;
}

TEST(FramesSource, ColourDepthSizeMismatchNamesFileAndFrame) {
  TempDir dir, other;
  make_fixture(dir.str());
  make_fixture(other.str(), 1, 80, 60);
  fs::copy_file(stem(other.str(), 0) + ".color.png", stem(dir.str(), 1) + ".color.png",
                fs::copy_options::overwrite_existing);
  FramesSource src(dir.str(), {});
  Frame f;
  ASSERT_TRUE(src.read(f));
  try {
    src.read(f);
    FAIL() << "no error";
  } catch (const FrameError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("frame-000001.color.png: frame 1: colour image is 80x60"), std::string::npos) << m;
    EXPECT_NE(m.find("160x120"), std::string::npos) << m;
  }
  ASSERT_TRUE(src.read(f)) << "the reader moved past the bad frame";
  EXPECT_EQ(f.index, 2u);
}

TEST(FramesSource, UnreadableImageNamesFileAndFrame) {
  TempDir dir;
  make_fixture(dir.str());
  test::write_file(stem(dir.str(), 2) + ".depth.png", "\x89PNG but not really");
  // An 8-bit image where 16-bit depth belongs.
  fs::copy_file(stem(dir.str(), 0) + ".color.png", stem(dir.str(), 3) + ".depth.png",
                fs::copy_options::overwrite_existing);
  FramesSource src(dir.str(), {});
  Frame f;
  ASSERT_TRUE(src.read(f));
  ASSERT_TRUE(src.read(f));
  try {
    src.read(f);
    FAIL() << "no error";
  } catch (const FrameError& e) {
    EXPECT_NE(std::string(e.what()).find("frame-000002.depth.png: frame 2: cannot decode"), std::string::npos)
        << e.what();
  }
  try {
    src.read(f);
    FAIL() << "no error";
  } catch (const FrameError& e) {
    EXPECT_NE(std::string(e.what()).find("frame-000003.depth.png: frame 3: depth image is not 16-bit"),
              std::string::npos)
        << e.what();
  }
  EXPECT_FALSE(src.read(f));
}

TEST(FramesSource, NonRigidPoseNamesFileAndFrame) {
  TempDir dir;
  make_fixture(dir.str());
  test::write_file(stem(dir.str(), 1) + ".pose.txt", "1.1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  test::write_file(stem(dir.str(), 2) + ".pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n");
  test::write_file(stem(dir.str(), 3) + ".pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 zero\n0 0 0 1\n");
  FramesSource src(dir.str(), {});
  Frame f;
  ASSERT_TRUE(src.read(f));
  const char* want[] = {"frame-000001.pose.txt: frame 1: pose is not a rigid transform: rotation is not orthonormal",
                        "frame-000002.pose.txt: frame 2: pose is not a rigid transform: last row",
                        "frame-000003.pose.txt: frame 3: 'zero' is not a number"};
  for (const char* w : want) {
    try {
      src.read(f);
      ADD_FAILURE() << "no error for " << w;
    } catch (const FrameError& e) {
      EXPECT_NE(std::string(e.what()).find(w), std::string::npos) << e.what();
    }
  }
}

TEST(FramesSource, ReadAheadThreadsChangeNothingButSpeed) {
  TempDir dir;
  make_fixture(dir.str(), 6);
  test::write_file(stem(dir.str(), 2) + ".depth.png", "not a png");
  for (int threads : {1, 2, 3}) {
    DatasetOptions o;
    o.decode_threads = threads;
    FramesSource src(dir.str(), o);
    DatasetOptions one;
    one.decode_threads = 1;
    FramesSource ref(dir.str(), one);
    for (int pass = 0; pass < 2; ++pass) {
      for (int i = 0; i < 6; ++i) {
        Frame a, b;
        if (i == 2) {
          EXPECT_THROW(src.read(a), FrameError) << threads << " threads";
          EXPECT_THROW(ref.read(b), FrameError);
          continue;
        }
        ASSERT_TRUE(src.read(a)) << threads << " threads, frame " << i;
        ASSERT_TRUE(ref.read(b));
        EXPECT_EQ(a.index, static_cast<std::uint64_t>(i));
        EXPECT_EQ(a.rgb, b.rgb);
        EXPECT_EQ(a.depth_m, b.depth_m);
      }
      Frame end;
      EXPECT_FALSE(src.read(end));
      src.rewind();
      ref.rewind();
    }
    // A rewind in the middle, with frames already decoded ahead.
    Frame f;
    ASSERT_TRUE(src.read(f));
    ASSERT_TRUE(src.read(f));
    src.rewind();
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.index, 0u);
  }
}

TEST(FramesSource, SkipPassesOverFramesInOrderWithAndWithoutReadAhead) {
  TempDir dir;
  make_fixture(dir.str(), 8);
  std::vector<Frame> want;  // as read back (depth in whole millimetres)
  {
    FramesSource ref(dir.str(), DatasetOptions{});
    while (auto f = ref.next()) want.push_back(std::move(*f));
  }
  ASSERT_EQ(want.size(), 8u);
  for (int threads : {1, 2}) {
    DatasetOptions o;
    o.decode_threads = threads;
    FramesSource src(dir.str(), o);
    Frame f;
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.index, 0u);
    // Frames 1-3 are decoded ahead (read-ahead) or not at all: either way they are passed over.
    EXPECT_EQ(src.skip(3), 3u) << threads << " threads";
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.index, 4u) << threads << " threads";
    EXPECT_EQ(f.depth_m, want[4].depth_m);
    EXPECT_EQ(f.rgb, want[4].rgb);
    EXPECT_EQ(src.skip(0), 0u);
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.index, 5u);
    EXPECT_EQ(f.depth_m, want[5].depth_m);
    EXPECT_EQ(src.skip(10), 2u) << "only frames 6 and 7 are left";
    EXPECT_FALSE(src.read(f));
    src.rewind();
    ASSERT_TRUE(src.read(f));
    EXPECT_EQ(f.index, 0u);
    EXPECT_EQ(f.depth_m, want[0].depth_m);
  }
}

TEST(FramesSource, SkipBadFramesLogsAndGoesOn) {
  TempDir dir;
  make_fixture(dir.str());
  test::write_file(stem(dir.str(), 1) + ".color.png", "garbage");
  SourceConfig c;
  c.type = "frames";
  c.path = dir.str();
  c.realtime = false;
  c.skip_bad_frames = true;
  std::vector<std::string> warnings;
  auto src = make_source(c, [&](std::string_view w) { warnings.emplace_back(w); });
  std::vector<std::uint64_t> got;
  while (auto f = src->next()) got.push_back(f->index);
  EXPECT_EQ(got, (std::vector<std::uint64_t>{0, 2, 3}));
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("frame-000001.color.png: frame 1"), std::string::npos) << warnings[0];

  c.skip_bad_frames = false;
  auto strict = make_source(c);
  ASSERT_TRUE(strict->next());
  EXPECT_THROW(strict->next(), FrameError);
}

TEST(FramesSource, BadDirectoriesAndIntrinsics) {
  EXPECT_NE(error_of([] { FramesSource s("/nonexistent/frames", {}); }).find("/nonexistent/frames: no such directory"),
            std::string::npos);
  TempDir empty;
  EXPECT_NE(error_of([&] { FramesSource s(empty.str(), {}); }).find("no frame-NNNNNN"), std::string::npos);
  TempDir dir;
  make_fixture(dir.str());
  test::write_file(dir / "camera-intrinsics.txt", "585 0 320\n0 585 240\n");
  EXPECT_NE(error_of([&] { FramesSource s(dir.str(), {}); }).find("camera-intrinsics.txt: expected a 3x3 matrix"),
            std::string::npos);
  test::write_file(dir / "camera-intrinsics.txt", "-5 0 320\n0 585 240\n0 0 1\n");
  EXPECT_NE(error_of([&] { FramesSource s(dir.str(), {}); }).find("focal lengths"), std::string::npos);
  // The config's intrinsics replace the file's.
  test::write_file(dir / "camera-intrinsics.txt", "585 0 320\n0 585 240\n0 0 1\n");
  DatasetOptions o;
  o.intrinsics.fx = 600.0;
  FramesSource s(dir.str(), o);
  EXPECT_DOUBLE_EQ(s.info().intrinsics.fx, 600.0);
  EXPECT_DOUBLE_EQ(s.info().intrinsics.fy, 585.0);
}

}  // namespace
}  // namespace fovea::server::capture
