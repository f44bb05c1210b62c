// TUM RGB-D layout: export of the synthetic source and read back (identical depth, poses, colour and
// timestamps), association and ground-truth interpolation, and broken datasets.
#include <gtest/gtest.h>

#include <filesystem>

#include "capture_test_util.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "fovea/server/capture/source_config.hpp"

namespace fovea::server::capture {
namespace {

namespace fs = std::filesystem;
using test::error_of;
using test::TempDir;

std::vector<Frame> render(synth::SyntheticSource& src) {
  src.rewind();
  std::vector<Frame> out;
  while (auto f = src.next()) out.push_back(std::move(*f));
  src.rewind();
  return out;
}

TEST(Tum, RoundTripOfTheSyntheticSourceIsIdentical) {
  TempDir dir;
  synth::SyntheticSource src(test::small_synthetic("balloon", 12, /*noise=*/true, 320, 240));
  const auto want = render(src);
  ASSERT_EQ(export_tum_dataset(src, dir / "ds", 0), 12u);
  for (const char* f : {"rgb.txt", "depth.txt", "groundtruth.txt", "intrinsics.txt"})
    EXPECT_TRUE(fs::exists(dir / ("ds/" + std::string(f)))) << f;

  TumSource back(dir / "ds", DatasetOptions{});
  const SourceInfo info = back.info();
  EXPECT_TRUE(info.has_ground_truth);
  ASSERT_TRUE(info.frame_count);
  EXPECT_EQ(*info.frame_count, 12u);
  EXPECT_NEAR(info.rate_hz, 30.0, 0.01);
  for (const Frame& w : want) {
    Frame f;
    ASSERT_TRUE(back.read(f));
    EXPECT_EQ(f.timestamp_ns, w.timestamp_ns);
    EXPECT_EQ(f.intrinsics.fx, w.intrinsics.fx);
    EXPECT_EQ(f.intrinsics.cx, w.intrinsics.cx);
    EXPECT_EQ(f.intrinsics.width, w.intrinsics.width);
    EXPECT_EQ(f.rgb, w.rgb);
    std::size_t valid = 0;
    for (std::size_t i = 0; i < f.pixels(); ++i) {
      // Identical 16-bit depth (the format's 1/5000 m resolution), and the metres are raw / 5000.
      ASSERT_EQ(tum_depth_raw(f.depth_m[i]), tum_depth_raw(w.depth_m[i])) << "pixel " << i;
      ASSERT_EQ(f.depth_m[i], static_cast<float>(tum_depth_raw(w.depth_m[i])) * static_cast<float>(1.0 / 5000.0));
      valid += f.depth_m[i] > 0;
    }
    EXPECT_GT(valid, f.pixels() / 2);
    ASSERT_TRUE(f.T_world_camera);
    EXPECT_LT((f.T_world_camera->matrix() - w.T_world_camera->matrix()).cwiseAbs().maxCoeff(), 1e-8);
  }
  Frame f;
  EXPECT_FALSE(back.read(f));
  // Exporting into a dataset again is refused (nothing is overwritten).
  EXPECT_NE(error_of([&] { export_tum_dataset(src, dir / "ds", 1); }).find("already holds a dataset"),
            std::string::npos);
}

TEST(Tum, ExportOfTheRealFramesLayoutReadsBack) {
  // Any source exports: here a 7-Scenes fixture (written by the renderer) through the frames reader.
  TempDir dir;
  synth::SyntheticSource src(test::small_synthetic("office", 3, true));
  ASSERT_EQ(export_frames_dataset(src, dir / "frames", 0), 3u);
  FramesSource frames(dir / "frames", DatasetOptions{});
  ASSERT_EQ(export_tum_dataset(frames, dir / "tum", 0), 3u);
  frames.rewind();
  TumSource tum(dir / "tum", DatasetOptions{});
  for (int i = 0; i < 3; ++i) {
    Frame a, b;
    ASSERT_TRUE(frames.read(a));
    ASSERT_TRUE(tum.read(b));
    EXPECT_EQ(a.rgb, b.rgb);
    EXPECT_EQ(a.timestamp_ns, b.timestamp_ns);
    for (std::size_t k = 0; k < a.pixels(); ++k) ASSERT_NEAR(a.depth_m[k], b.depth_m[k], 1e-4);
    EXPECT_LT((a.T_world_camera->matrix() - b.T_world_camera->matrix()).cwiseAbs().maxCoeff(), 1e-8);
  }
}

/// A TUM directory with the images of a small export, and list files written by the test.
struct HandMade {
  TempDir dir;
  std::vector<std::string> rgb, depth;  ///< relative paths of the exported images
  HandMade() {
    synth::SyntheticSource src(test::small_synthetic("living_room", 4, false, 80, 60));
    export_tum_dataset(src, dir / "src", 0);
    for (const auto& e : fs::directory_iterator(dir / "src/rgb"))
      rgb.push_back("src/rgb/" + e.path().filename().string());
    for (const auto& e : fs::directory_iterator(dir / "src/depth"))
      depth.push_back("src/depth/" + e.path().filename().string());
    std::sort(rgb.begin(), rgb.end());
    std::sort(depth.begin(), depth.end());
  }
  void lists(const std::string& rgb_txt, const std::string& depth_txt) const {
    test::write_file(dir / "rgb.txt", rgb_txt);
    test::write_file(dir / "depth.txt", depth_txt);
  }
};

TEST(Tum, AssociatesNearestTimestampsAndInterpolatesGroundTruth) {
  HandMade h;
  // Colour 10 ms after depth, one extra colour image far away, a comment and a blank line.
  h.lists("# rgb\n1.010 " + h.rgb[0] + "\n1.510 " + h.rgb[1] + "\n\n2.010 " + h.rgb[2] + "\n9.0 " + h.rgb[3] + "\n",
          "1.000 " + h.depth[0] + "\n1.500 " + h.depth[1] + "\n2.000 " + h.depth[2] + "\n");
  // Ground truth: from the origin to x = 1 while turning 90° about z, between t = 1 and t = 2.
  const double s = std::sqrt(0.5);
  test::write_file(h.dir / "groundtruth.txt",
                   "# gt\n1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 " + std::to_string(s) + " " + std::to_string(s) + "\n");
  TumSource src(h.dir.str(), DatasetOptions{});
  ASSERT_EQ(*src.info().frame_count, 3u);
  Frame f;
  ASSERT_TRUE(src.read(f));
  EXPECT_EQ(f.timestamp_ns, 1000000000);
  EXPECT_NE(f.origin.find(h.depth[0]), std::string::npos);
  ASSERT_TRUE(f.T_world_camera);
  EXPECT_TRUE(f.T_world_camera->isApprox(Eigen::Isometry3d::Identity(), 1e-9));
  ASSERT_TRUE(src.read(f));
  EXPECT_EQ(f.timestamp_ns, 1500000000);
  ASSERT_TRUE(f.T_world_camera);
  EXPECT_NEAR(f.T_world_camera->translation().x(), 0.5, 1e-9);
  EXPECT_NEAR(Eigen::AngleAxisd(f.T_world_camera->linear()).angle(), M_PI / 4, 1e-6);
  EXPECT_NEAR(Eigen::AngleAxisd(f.T_world_camera->linear()).axis().z(), 1.0, 1e-6);
  ASSERT_TRUE(src.read(f));
  EXPECT_NEAR(f.T_world_camera->translation().x(), 1.0, 1e-9);
  EXPECT_FALSE(src.read(f));

  // A tighter tolerance than the 10 ms offset pairs nothing: a clear error.
  DatasetOptions tight;
  tight.max_time_difference_s = 0.005;
  EXPECT_NE(error_of([&] { TumSource t(h.dir.str(), tight); }).find("no colour/depth pairs"), std::string::npos);
}

TEST(Tum, FramesOutsideTheGroundTruthHaveNoPose) {
  HandMade h;
  h.lists("1.0 " + h.rgb[0] + "\n5.0 " + h.rgb[1] + "\n", "1.0 " + h.depth[0] + "\n5.0 " + h.depth[1] + "\n");
  test::write_file(h.dir / "groundtruth.txt", "0.5 0 0 0 0 0 0 1\n1.5 0 0 0 0 0 0 1\n");
  TumSource src(h.dir.str(), DatasetOptions{});
  Frame f;
  ASSERT_TRUE(src.read(f));
  EXPECT_TRUE(f.T_world_camera);
  ASSERT_TRUE(src.read(f));
  EXPECT_FALSE(f.T_world_camera);
}

TEST(Tum, TimestampsGoingBackwardsNameFileAndLine) {
  HandMade h;
  h.lists("1.0 " + h.rgb[0] + "\n2.0 " + h.rgb[1] + "\n", "1.0 " + h.depth[0] + "\n0.5 " + h.depth[1] + "\n");
  const std::string e = error_of([&] { TumSource s(h.dir.str(), {}); });
  EXPECT_NE(e.find("depth.txt: line 2: timestamp 0.5 goes backwards"), std::string::npos) << e;

  h.lists("1.0 " + h.rgb[0] + "\n", "1.0 " + h.depth[0] + "\n");
  test::write_file(h.dir / "groundtruth.txt", "2.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n");
  const std::string g = error_of([&] { TumSource s(h.dir.str(), {}); });
  EXPECT_NE(g.find("groundtruth.txt: line 2: timestamp 1.0 goes backwards"), std::string::npos) << g;
}

TEST(Tum, NonRigidGroundTruthAndBadLinesAreNamed) {
  HandMade h;
  h.lists("1.0 " + h.rgb[0] + "\n", "1.0 " + h.depth[0] + "\n");
  test::write_file(h.dir / "groundtruth.txt", "# header\n1.0 0 0 0 0 0 0 2\n");
  std::string e = error_of([&] { TumSource s(h.dir.str(), {}); });
  EXPECT_NE(e.find("groundtruth.txt: line 2: pose is not a rigid transform: quaternion norm"), std::string::npos) << e;
  test::write_file(h.dir / "groundtruth.txt", "1.0 0 0 0 0 0 1\n");
  e = error_of([&] { TumSource s(h.dir.str(), {}); });
  EXPECT_NE(e.find("groundtruth.txt: line 1: expected 'timestamp tx ty tz qx qy qz qw'"), std::string::npos) << e;
  fs::remove(h.dir / "groundtruth.txt");
  h.lists("one " + h.rgb[0] + "\n", "1.0 " + h.depth[0] + "\n");
  e = error_of([&] { TumSource s(h.dir.str(), {}); });
  EXPECT_NE(e.find("rgb.txt: line 1: 'one' is not a timestamp"), std::string::npos) << e;
  fs::remove(h.dir / "rgb.txt");
  e = error_of([&] { TumSource s(h.dir.str(), {}); });
  EXPECT_NE(e.find("rgb.txt: missing"), std::string::npos) << e;
}

TEST(Tum, MissingAndMismatchedImagesNameFileAndFrame) {
  HandMade h;
  h.lists("1.0 " + h.rgb[0] + "\n2.0 src/rgb/nope.png\n3.0 " + h.rgb[2] + "\n",
          "1.0 " + h.depth[0] + "\n2.0 " + h.depth[1] + "\n3.0 " + h.depth[2] + "\n");
  // Frame 2's colour is replaced by one of another size.
  synth::SyntheticSource big(test::small_synthetic("office", 1, false, 100, 50));
  export_tum_dataset(big, h.dir / "big", 0);
  for (const auto& e : fs::directory_iterator(h.dir / "big/rgb"))
    fs::copy_file(e.path(), h.dir / h.rgb[2], fs::copy_options::overwrite_existing);
  TumSource src(h.dir.str(), {});
  Frame f;
  ASSERT_TRUE(src.read(f));
  try {
    src.read(f);
    FAIL();
  } catch (const FrameError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.png: frame 1: no such file"), std::string::npos) << e.what();
  }
  try {
    src.read(f);
    FAIL();
  } catch (const FrameError& e) {
    EXPECT_NE(std::string(e.what()).find(": frame 2: colour image is 100x50 but depth image"), std::string::npos)
        << e.what();
  }
}

TEST(Tum, ExportRefusesTimestampsThatDoNotIncrease) {
  // 30 MHz frames collide at microsecond resolution: the export says so instead of overwriting.
  TempDir dir;
  auto o = test::small_synthetic("office", 3, false, 40, 30);
  o.rate_hz = 3e6;
  synth::SyntheticSource src(o);
  const std::string e = error_of([&] { export_tum_dataset(src, dir / "ds", 0); });
  EXPECT_NE(e.find("does not increase"), std::string::npos) << e;
  EXPECT_FALSE(fs::exists(dir / "ds/rgb.txt")) << "a failed export leaves no dataset behind";
}

}  // namespace
}  // namespace fovea::server::capture
