#include "fovea/common/foveation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "fovea/common/error.hpp"
#include "fovea/common/foveate.hpp"

namespace fovea {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

TEST(Acuity, MarIsLinearInEccentricity) {
  AcuityModel a;  // m = 0.022, MAR0 = 1 arcmin
  EXPECT_DOUBLE_EQ(a.mar_deg(0), 1.0 / 60.0);
  EXPECT_DOUBLE_EQ(a.mar_deg(18), 0.022 * 18 + 1.0 / 60.0);
  a.slope_deg_per_deg = 0.034;
  a.mar0_arcmin = 2.0;
  EXPECT_DOUBLE_EQ(a.mar_deg(30), 0.034 * 30 + 2.0 / 60.0);
}

TEST(Acuity, FoveaVoxelIsDistanceTimesTanMar0) {
  AcuityModel a;
  EXPECT_DOUBLE_EQ(a.fovea_voxel_m(2.0), 2.0 * std::tan(1.0 / 60.0 * kDeg));
  EXPECT_NEAR(a.fovea_voxel_m(2.0), 5.8178e-4, 1e-7);
}

TEST(Acuity, VoxelSizesFollowTheRecurrenceOfEq12) {
  const AcuityModel a;
  const double d0 = 1.7;
  // v_n = MAR(E_n)/MAR(E_{n-1}) * v_{n-1}, chained over the inner eccentricities of Table II.
  double v = a.fovea_voxel_m(d0);
  double prev_e = 0;
  for (int n = 1; n < 6; ++n) {
    const double e = kRetinalRegions[n].inner_deg;
    v = a.mar_deg(e) / a.mar_deg(prev_e) * v;
    prev_e = e;
    EXPECT_NEAR(a.voxel_m(d0, e), v, 1e-15) << "region " << n;
  }
  // Hand-computed for d0 = 1.7 m: parafovea E = 5°: (0.11 + 1/60)/(1/60) = 7.6 × v0.
  EXPECT_NEAR(a.voxel_m(d0, 5), 7.6 * a.fovea_voxel_m(d0), 1e-15);
  EXPECT_NEAR(a.voxel_m(d0, 60), 80.2 * a.fovea_voxel_m(d0), 1e-14);
}

TEST(Acuity, PsnrRadiusMatchesThePapersFigure9ScaleAtTwoMetres) {
  // Mean of the F3 voxel sizes of regions 1–5 at d0 = 2 m ≈ 19 mm (Fig. 9 uses R = 0.0198 m).
  const double r = default_psnr_radius_m(AcuityModel{}, 2.0);
  const double v0 = AcuityModel{}.fovea_voxel_m(2.0);
  EXPECT_NEAR(r, v0 * (7.6 + 11.56 + 24.76 + 40.6 + 80.2) / 5.0, 1e-12);
  EXPECT_NEAR(r, 0.01917, 1e-4);
}

Profile valid_profile() {
  Profile p;
  p.name = "T";
  p.regions = {{"a", 0, 5, false, 0}, {"b", 5, 180, true, 60}};
  return p;
}

TEST(ProfileValidation, AcceptsContiguousRegions) { EXPECT_NO_THROW(validate_profile(valid_profile(), "t.yaml")); }

TEST(ProfileValidation, RejectsGapsOverlapsAndBadEnds) {
  auto expect_error = [](Profile p, const std::string& needle) {
    try {
      validate_profile(p, "t.yaml");
      ADD_FAILURE() << "accepted a profile that should fail with: " << needle;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("t.yaml: "), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  Profile p = valid_profile();
  p.regions[1].inner_deg = 6;
  expect_error(p, "regions[1].eccentricity_deg");
  p = valid_profile();
  p.regions[0].outer_deg = 0;
  expect_error(p, "regions[0].eccentricity_deg must be increasing");
  p = valid_profile();
  p.regions[0].inner_deg = -1;
  expect_error(p, "non-negative");
  p = valid_profile();
  p.regions[1].outer_deg = 90;
  expect_error(p, "must end at 180");
  p = valid_profile();
  p.acuity.mar0_arcmin = 0;
  expect_error(p, "mar0_arcmin");
  p = valid_profile();
  p.regions.clear();
  expect_error(p, "at least one region");
}

}  // namespace
}  // namespace fovea
