#include "fovea/common/sampling.hpp"

#include <gtest/gtest.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_types.h>

#include <random>

namespace fovea {
namespace {

TEST(Sampling, CentroidAndMeanColourPerVoxel) {
  // Two points in voxel (0,0,0) of a 1 m grid, one in voxel (-1,0,0).
  const std::vector<Point> pts = {{0.25f, 0.5f, 0.5f, 10, 20, 30}, {0.75f, 0.5f, 0.5f, 20, 41, 30}, {-0.5f, 0.1f, 0.2f, 1, 2, 3}};
  const Cloud out = voxel_centroids(pts, 1.0);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_FLOAT_EQ(out[0].x, 0.5f);
  EXPECT_FLOAT_EQ(out[0].y, 0.5f);
  EXPECT_EQ(out[0].r, 15);
  EXPECT_EQ(out[0].g, 31);  // (20 + 41) / 2 = 30.5 rounds to 31
  EXPECT_EQ(out[1].x, -0.5f);
  EXPECT_EQ(out[1].b, 3);
}

TEST(Sampling, GridIsAnchoredAtTheOrigin) {
  // 0.09 and 0.11 straddle the 0.1 boundary of a 0.1 m grid: two voxels, whatever the cloud's extent.
  const std::vector<Point> pts = {{0.09f, 0, 0}, {0.11f, 0, 0}};
  EXPECT_EQ(voxel_centroids(pts, 0.1).size(), 2u);
  const std::vector<Point> same = {{0.11f, 0, 0}, {0.19f, 0, 0}};
  EXPECT_EQ(voxel_centroids(same, 0.1).size(), 1u);
}

TEST(Sampling, NonPositiveVoxelLeavesTheCloudUntouched) {
  const std::vector<Point> pts = {{0, 0, 0}, {0, 0, 0}};
  EXPECT_EQ(voxel_centroids(pts, 0).size(), 2u);
}

TEST(Sampling, MatchesPclVoxelGridOnAGridAlignedCloud) {
  // Points jittered around the centres of a 2 cm grid (never near a voxel boundary), random
  // occupancy: the number of occupied voxels must equal pcl::VoxelGrid's output.
  const double v = 0.02;
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> cell(-40, 40);
  std::uniform_real_distribution<double> jitter(-0.3 * v, 0.3 * v);
  std::vector<Point> pts;
  auto pc = std::make_shared<pcl::PointCloud<pcl::PointXYZRGB>>();
  for (int i = 0; i < 20000; ++i) {
    const double x = (cell(rng) + 0.5) * v + jitter(rng), y = (cell(rng) + 0.5) * v + jitter(rng),
                 z = (cell(rng) + 0.5) * v + jitter(rng);
    pts.push_back({float(x), float(y), float(z), 100, 100, 100});
    pcl::PointXYZRGB q;
    q.x = float(x);
    q.y = float(y);
    q.z = float(z);
    pc->push_back(q);
  }
  pcl::VoxelGrid<pcl::PointXYZRGB> grid;
  grid.setInputCloud(pc);
  grid.setLeafSize(float(v), float(v), float(v));
  pcl::PointCloud<pcl::PointXYZRGB> ref;
  grid.filter(ref);
  const Cloud out = voxel_centroids(pts, v);
  EXPECT_EQ(out.size(), ref.size());
  EXPECT_LT(out.size(), pts.size());
}

TEST(Sampling, DeterministicOrderAndValues) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-1, 1);
  std::vector<Point> pts(5000);
  for (auto& p : pts) p = {u(rng), u(rng), u(rng), 1, 2, 3};
  const Cloud a = voxel_centroids(pts, 0.1), b = voxel_centroids(pts, 0.1);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(a[i] == b[i]);
}

}  // namespace
}  // namespace fovea
