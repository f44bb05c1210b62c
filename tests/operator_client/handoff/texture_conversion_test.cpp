#include "fovea/client/handoff/texture_conversion.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/frames.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client::handoff {
namespace {

struct Textures {
  explicit Textures(std::size_t n) : pos(4 * n, -1.f), col(4 * n, 0xAB) {}
  std::vector<float> pos;
  std::vector<std::uint8_t> col;
};

TEST(TextureConversion, RealPointsLandInUnrealCentimetresWithSplatAndRegion) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  ASSERT_GT(cloud.size(), 200000u);
  // Three regions of the real cloud with the voxel sizes a foveated frame would carry.
  const std::vector<RegionView> regions = {
      {cloud.data(), 50000, 0.f}, {cloud.data() + 50000, 70000, 0.0113f}, {cloud.data() + 120000, 80000, 0.1194f}};
  Textures t(200000);
  const ConversionResult r = convert_to_textures(regions, 0.5f, 200000, t.pos.data(), t.col.data());
  EXPECT_EQ(r.written, 200000u);
  EXPECT_EQ(r.dropped, 0u);
  EXPECT_EQ(r.region_count, 3u);
  EXPECT_EQ(r.region_points[1], 70000u);
  EXPECT_EQ(r.region_first[2], 120000u);
  EXPECT_FLOAT_EQ(r.region_splat_cm[0], 0.5f);   // unsampled: the minimum
  EXPECT_FLOAT_EQ(r.region_splat_cm[1], 1.13f);  // 1.13 cm voxel
  EXPECT_FLOAT_EQ(r.region_splat_cm[2], 11.94f);
  for (std::size_t i = 0; i < 200000; i += 97) {
    const Point& p = cloud[i];
    const Eigen::Vector3d u = frames::point_U_from_O(Eigen::Vector3d(p.x, p.y, p.z));
    ASSERT_NEAR(t.pos[4 * i + 0], u.x(), 1e-3 * (1 + std::abs(u.x()))) << i;
    ASSERT_NEAR(t.pos[4 * i + 1], u.y(), 1e-3 * (1 + std::abs(u.y()))) << i;
    ASSERT_NEAR(t.pos[4 * i + 2], u.z(), 1e-3 * (1 + std::abs(u.z()))) << i;
    const std::size_t k = i < 50000 ? 0 : i < 120000 ? 1 : 2;
    ASSERT_EQ(t.pos[4 * i + 3], r.region_splat_cm[k]);
    ASSERT_EQ(t.col[4 * i + 0], p.r);
    ASSERT_EQ(t.col[4 * i + 1], p.g);
    ASSERT_EQ(t.col[4 * i + 2], p.b);
    ASSERT_EQ(t.col[4 * i + 3], k);
  }
}

TEST(TextureConversion, UnrealAxesAreForwardRightUp) {
  // O: x right, y up, z backwards. U: x forward (= −z_O), y right (= x_O), z up (= y_O), cm.
  const Cloud pts = {{1.f, 0.f, 0.f}, {0.f, 1.f, 0.f}, {0.f, 0.f, -1.f}};
  Textures t(3);
  convert_to_textures(std::vector<RegionView>{{pts.data(), 3, 0.02f}}, 0.5f, 3, t.pos.data(), t.col.data());
  const float expect[3][4] = {{0, 100, 0, 2}, {0, 0, 100, 2}, {100, 0, 0, 2}};
  for (int i = 0; i < 3; ++i)
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(t.pos[4 * i + c], expect[i][c], 1e-4) << i << "," << c;
}

TEST(TextureConversion, CapacityCutsTheOutermostRegionsFirstAndLeavesTheRestAlone) {
  const Cloud a(10, Point{1, 2, 3}), b(10, Point{4, 5, 6});
  const std::vector<RegionView> regions = {{a.data(), 10, 0}, {b.data(), 10, 0.05f}};
  Textures t(16);
  const ConversionResult r = convert_to_textures(regions, 0.5f, 15, t.pos.data(), t.col.data());
  EXPECT_EQ(r.written, 15u);
  EXPECT_EQ(r.dropped, 5u);
  EXPECT_EQ(r.region_points[0], 10u);
  EXPECT_EQ(r.region_points[1], 5u);
  EXPECT_EQ(t.pos[4 * 15 + 3], -1.f) << "texel 15 is beyond the capacity and must be untouched";
  clear_texels(t.pos.data(), t.col.data(), 15, 16);
  EXPECT_EQ(t.pos[4 * 15 + 3], 0.f);
  EXPECT_EQ(t.col[4 * 15 + 3], 0);
}

TEST(TextureConversion, RegionsBeyondTheLayoutAreCountedAsDropped) {
  const Cloud a(3, Point{});
  std::vector<RegionView> regions(kMaxRegions + 2, RegionView{a.data(), 3, 0.01f});
  Textures t(100);
  const ConversionResult r = convert_to_textures(regions, 0.5f, 100, t.pos.data(), t.col.data());
  EXPECT_EQ(r.region_count, kMaxRegions);
  EXPECT_EQ(r.written, 3 * kMaxRegions);
  EXPECT_EQ(r.dropped, 6u);
}

}  // namespace
}  // namespace fovea::client::handoff
