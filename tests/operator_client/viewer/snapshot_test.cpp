// The offscreen renderer (EGL on Mesa's software rasterizer) on a real foveated frame: office1.pcd
// cut by the F2 profile around the camera's centre ray, drawn as the viewer draws it, written as
// PNG and read back. The picture must show the points, the regions where the partition put them,
// and a fovea far denser than the periphery.
#include <gtest/gtest.h>
#include <png.h>
#include <unistd.h>

#include <filesystem>

#include "fovea/client/viewer/renderer.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client::viewer {
namespace {

namespace fs = std::filesystem;

struct Image {
  int w = 0, h = 0;
  std::vector<std::uint8_t> rgba;
  const std::uint8_t* at(int x, int y) const { return &rgba[(static_cast<std::size_t>(y) * w + x) * 4]; }
};

Image read_png(const std::string& path) {
  png_image img{};
  img.version = PNG_IMAGE_VERSION;
  Image out;
  if (!png_image_begin_read_from_file(&img, path.c_str())) return out;
  img.format = PNG_FORMAT_RGBA;
  out.w = static_cast<int>(img.width);
  out.h = static_cast<int>(img.height);
  out.rgba.resize(PNG_IMAGE_SIZE(img));
  if (!png_image_finish_read(&img, nullptr, out.rgba.data(), 0, nullptr)) out = {};
  return out;
}

bool is_background(const std::uint8_t* p) { return p[0] < 30 && p[1] < 30 && p[2] < 35; }

bool is_region_colour(const std::uint8_t* p, std::size_t k) {
  const Eigen::Vector3f c = region_color(k) * 255.f;
  return std::abs(p[0] - c.x()) < 3 && std::abs(p[1] - c.y()) < 3 && std::abs(p[2] - c.z()) < 3;
}

class Snapshot : public ::testing::Test {
 protected:
  void SetUp() override {
    FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
    cam_.width_px = 640;
    cam_.height_px = 480;
    cam_.fov_y_deg = 50;
    const Cloud map = load_cloud(path);
    profile_ = load_profile(test::source_dir() + "/config/profiles/F2.yaml");
    const GazeRay ray{cam_.eye_m, cam_.ray_O(320, 240)};
    const FoveatedFrame ff = foveate(map, ray, profile_, nullptr);
    for (std::size_t k = 0; k < ff.regions.size(); ++k) {
      auto r = std::make_shared<DecodedRegion>();
      r->index = static_cast<std::uint8_t>(k);
      r->count = static_cast<std::uint8_t>(ff.regions.size());
      r->voxel_size_m = static_cast<float>(ff.regions[k].voxel_size_m);
      r->points = ff.regions[k].points;
      frame_.points += r->points.size();
      frame_.frame.regions.push_back(r);
    }
    frame_.profile = "F2";
    frame_.serial = 1;
    dir_ = fs::temp_directory_path() / ("fovea_snapshot_" + std::to_string(getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }

  /// Renders offscreen; skips the test when this machine has no EGL/OpenGL 3.3 at all.
  Image render(const std::string& name, const RenderOptions& opt) {
    const std::string path = (dir_ / name).string();
    try {
      write_snapshot_png(path, frame_, cam_, opt);
    } catch (const std::runtime_error& e) {
      if (std::string(e.what()).find("EGL") != std::string::npos) {
        skipped_ = true;
        return {};
      }
      throw;
    }
    return read_png(path);
  }

  ViewCamera cam_;
  Profile profile_;
  ViewFrame frame_;
  fs::path dir_;
  bool skipped_ = false;
};

TEST_F(Snapshot, ShowsThePointsTheRegionsAndADenseFovea) {
  Image natural = render("natural.png", RenderOptions{});
  if (skipped_) GTEST_SKIP() << "no EGL / OpenGL 3.3 context on this machine (install libegl-mesa0)";
  ASSERT_EQ(natural.w, 640);
  ASSERT_EQ(natural.h, 480);
  // 1. The cloud covers the middle of the picture (splats sized to their voxels close the gaps).
  std::size_t covered = 0, total = 0;
  for (int y = 120; y < 360; ++y)
    for (int x = 160; x < 480; ++x, ++total) covered += !is_background(natural.at(x, y));
  EXPECT_GT(covered, total * 85 / 100) << "covered " << covered << " of " << total;

  // 2. Regions coloured: the gaze pixel is fovea, 22° out (between 18° and 30°) is near peripheral.
  RenderOptions regions;
  regions.color_regions = true;
  Image coloured = render("regions.png", regions);
  ASSERT_EQ(coloured.w, 640);
  const double f = cam_.focal_px();
  auto majority = [&](int cx, int cy, std::size_t k) {
    int hits = 0, n = 0;
    for (int y = cy - 4; y <= cy + 4; ++y)
      for (int x = cx - 4; x <= cx + 4; ++x, ++n) hits += is_region_colour(coloured.at(x, y), k);
    return hits * 2 > n;
  };
  EXPECT_TRUE(majority(320, 240, 0)) << "fovea at the gaze";
  const int r22 = static_cast<int>(f * std::tan(22 * EIGEN_PI / 180));
  EXPECT_TRUE(majority(320 - r22, 240, 3) || majority(320 + r22, 240, 3)) << "near peripheral 22° from the gaze";

  // 3. Every point one pixel: lit pixels per area is the point density on screen.
  RenderOptions dots;
  dots.splat_scale = 1e-3;
  dots.min_splat_px = dots.max_splat_px = 1;
  Image d = render("dots.png", dots);
  ASSERT_EQ(d.w, 640);
  auto lit_fraction = [&](double ecc_lo_deg, double ecc_hi_deg) {
    std::size_t lit = 0, n = 0;
    for (int y = 0; y < d.h; ++y)
      for (int x = 0; x < d.w; ++x) {
        const double ecc = std::atan(std::hypot(x + 0.5 - 320, y + 0.5 - 240) / f) * 180 / EIGEN_PI;
        if (ecc < ecc_lo_deg || ecc >= ecc_hi_deg || is_background(natural.at(x, y)))
          continue;  // only where the scene is
        ++n;
        lit += !is_background(d.at(x, y));
      }
    return n ? double(lit) / n : 0.0;
  };
  const double fovea = lit_fraction(0, 4.5), periphery = lit_fraction(18, 30);
  RecordProperty("fovea_lit", std::to_string(fovea));
  RecordProperty("periphery_lit", std::to_string(periphery));
  std::printf("lit fraction with 1-px points: fovea %.3f, near periphery %.3f\n", fovea, periphery);
  EXPECT_GT(fovea, 0.3);
  EXPECT_GT(fovea, 5 * periphery);
}

}  // namespace
}  // namespace fovea::client::viewer
