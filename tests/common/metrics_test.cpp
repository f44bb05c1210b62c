#include "fovea/common/metrics.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace fovea {
namespace {

const double kVol1 = 4.0 / 3.0 * std::numbers::pi;  // sphere volume for R = 1

TEST(VolumetricDensity, CountsNeighboursWithinRadiusExcludingSelf) {
  // Points on a line at 0, 0.5, 1.0, 3.0 with R = 1: neighbours 2, 2, 2, 0 (boundary at 1.0 included).
  const std::vector<Point> pts = {{0, 0, 0}, {0.5f, 0, 0}, {1.0f, 0, 0}, {3.0f, 0, 0}};
  const auto vd = volumetric_density(pts, 1.0);
  ASSERT_EQ(vd.size(), 4u);
  EXPECT_DOUBLE_EQ(vd[0], 2 / kVol1);
  EXPECT_DOUBLE_EQ(vd[1], 2 / kVol1);
  EXPECT_DOUBLE_EQ(vd[2], 2 / kVol1);
  EXPECT_DOUBLE_EQ(vd[3], 0.0);
}

TEST(PsnrVd, IdenticalCloudsHaveInfinitePsnr) {
  const std::vector<Point> pts = {{0, 0, 0}, {0.5f, 0, 0}, {1, 0, 0}};
  const PsnrVd r = psnr_volumetric_density(pts, pts, 1.0, 2);
  EXPECT_TRUE(std::isinf(r.psnr_db));
  EXPECT_DOUBLE_EQ(r.rms_ref_to_test, 0.0);
}

TEST(PsnrVd, HandComputedOnATinyCloud) {
  // Reference: 0, 0.5, 1 on the x axis (densities 2, 2, 1 neighbours; R = 0.6 → {0,0.5}, {0,0.5,1}... )
  // Use R = 0.6: ref densities: p0 → {0.5}: 1, p1 → {0, 1}: 2, p2 → {0.5}: 1.
  // Test: only 0 and 1 (densities 0, 0).
  const double R = 0.6, V = 4.0 / 3.0 * std::numbers::pi * R * R * R;
  const std::vector<Point> ref = {{0, 0, 0}, {0.5f, 0, 0}, {1, 0, 0}};
  const std::vector<Point> test = {{0, 0, 0}, {1, 0, 0}};
  const PsnrVd r = psnr_volumetric_density(ref, test, R, 2);
  // Peak: k = 2 nearest neighbours (self excluded): p0 → {p1, p2}: (2+1)/2; p1 → {p0, p2}: 1; p2 → 1.5.
  EXPECT_NEAR(r.peak, 1.5 / V, 1e-12);
  // ref → test: p0→t0 (1−0), p1→t0 or t1 (2−0), p2→t1 (1−0): rms = sqrt((1+4+1)/3) = sqrt(2).
  EXPECT_NEAR(r.rms_ref_to_test, std::sqrt(2.0) / V, 1e-12);
  // test → ref: t0→p0 (0−1), t1→p2 (0−1): rms = 1.
  EXPECT_NEAR(r.rms_test_to_ref, 1.0 / V, 1e-12);
  EXPECT_NEAR(r.psnr_db, 10 * std::log10(1.5 * 1.5 / 2.0), 1e-9);
}

TEST(PsnrD1, HandComputedOnATinyCloud) {
  // Reference: unit square corners at z = 0 (bbox diagonal √2); test: the same shifted by 0.1 in z.
  const std::vector<Point> ref = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
  std::vector<Point> test = ref;
  for (auto& p : test) p.z = 0.1f;
  const PsnrD1 r = psnr_d1(ref, test);
  EXPECT_NEAR(r.peak_m, std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(r.mse_ref_to_test, 0.01, 1e-8);
  EXPECT_NEAR(r.mse_test_to_ref, 0.01, 1e-8);
  EXPECT_NEAR(r.psnr_db, 10 * std::log10(2.0 / 0.01), 1e-5);
}

TEST(PsnrD1, IsSymmetricMaxOfTheTwoDirections) {
  // A test cloud missing a far point: ref→test error is large, test→ref is zero.
  const std::vector<Point> ref = {{0, 0, 0}, {2, 0, 0}};
  const std::vector<Point> test = {{0, 0, 0}};
  const PsnrD1 r = psnr_d1(ref, test);
  EXPECT_NEAR(r.mse_ref_to_test, 2.0, 1e-12);  // (0 + 4) / 2
  EXPECT_EQ(r.mse_test_to_ref, 0.0);
  EXPECT_NEAR(r.psnr_db, 10 * std::log10(4.0 / 2.0), 1e-9);
}

TEST(PsnrY, LumaUsesBt709Weights) {
  EXPECT_NEAR(luma_bt709(Point{0, 0, 0, 255, 0, 0}), 54.213, 1e-9);
  EXPECT_NEAR(luma_bt709(Point{0, 0, 0, 0, 255, 0}), 182.376, 1e-9);
  EXPECT_NEAR(luma_bt709(Point{0, 0, 0, 0, 0, 255}), 18.411, 1e-9);
  EXPECT_NEAR(luma_bt709(Point{0, 0, 0, 255, 255, 255}), 255.0, 1e-9);
}

TEST(PsnrY, HandComputedSymmetricNearestNeighbourLuma) {
  // Reference: white at x = 0 (Y = 255), black at x = 10 (Y = 0). Test: one grey point (Y = 100)
  // at x = 0.1. ref→test: both reference points pair with the grey one: (155² + 100²) / 2 = 17012.5;
  // test→ref: the grey point pairs with the white one: 155² = 24025, the larger.
  const std::vector<Point> ref = {{0, 0, 0, 255, 255, 255}, {10, 0, 0, 0, 0, 0}};
  const std::vector<Point> test = {{0.1f, 0, 0, 100, 100, 100}};
  const PsnrY r = psnr_y(ref, test);
  EXPECT_NEAR(r.mse_ref_to_test, 17012.5, 1e-6);
  EXPECT_NEAR(r.mse_test_to_ref, 24025.0, 1e-6);
  EXPECT_NEAR(r.psnr_db, 10 * std::log10(65025.0 / 24025.0), 1e-9);  // 4.324 dB
  EXPECT_TRUE(std::isinf(psnr_y(ref, ref).psnr_db));
}

TEST(Metrics, EmptyCloudsAreRejected) {
  const std::vector<Point> one = {{0, 0, 0}};
  EXPECT_THROW(psnr_y(one, {}), std::invalid_argument);
  EXPECT_THROW(psnr_d1(one, {}), std::invalid_argument);
  EXPECT_THROW(psnr_volumetric_density({}, one, 1.0), std::invalid_argument);
  EXPECT_THROW(volumetric_density(one, 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace fovea
