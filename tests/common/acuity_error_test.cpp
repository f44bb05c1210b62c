#include "fovea/common/acuity_error.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace fovea {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

TEST(AcuityError, IdenticalCloudsHaveNoError) {
  const std::vector<Point> pts = {{0, 0, 1}, {0.5f, 0, 1}, {0, 0.7f, 2}};
  const AcuityError a = acuity_error_share(pts, pts, GazeRay{}, AcuityModel{});
  EXPECT_EQ(a.share, 0.0);
  EXPECT_EQ(a.points, 3u);
  EXPECT_EQ(a.fovea_points, 1u);  // only (0, 0, 1) is within 5°
}

TEST(AcuityError, TheSameErrorIsVisibleInTheFoveaAndNotInThePeriphery) {
  // A 1 mm error at 1 m subtends 3.4 arcmin: above MAR(0°) = 1 arcmin, far below MAR(45°) ≈ 1°.
  const double r45 = 1.0;  // a point at 45° and 1.414 m
  const std::vector<Point> ref = {{0, 0, 1}, {float(r45), 0, 1}};
  const std::vector<Point> test = {{0.001f, 0, 1}, {float(r45) + 0.001f, 0, 1}};
  const AcuityError a = acuity_error_share(ref, test, GazeRay{}, AcuityModel{});
  EXPECT_DOUBLE_EQ(a.share, 0.5);
  EXPECT_DOUBLE_EQ(a.fovea_share, 1.0);
  // The periphery would need an error of about tan(MAR(45°))·1.414 m ≈ 2.5 cm to count.
  const double mar45 = AcuityModel{}.mar_deg(45) * kDeg;
  const std::vector<Point> far_test = {{0, 0, 1}, {float(r45 + 1.1 * std::tan(mar45) * std::sqrt(2.0)), 0, 1}};
  EXPECT_DOUBLE_EQ(acuity_error_share(ref, far_test, GazeRay{}, AcuityModel{}).share, 0.5);
}

TEST(AcuityError, RejectsEmptyClouds) {
  const std::vector<Point> one = {{0, 0, 1}};
  EXPECT_THROW(acuity_error_share(one, {}, GazeRay{}, AcuityModel{}), std::invalid_argument);
}

}  // namespace
}  // namespace fovea
