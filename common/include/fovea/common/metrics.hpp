#pragma once
// Quality metrics of a decoded (foveated) cloud against a reference: the paper's volumetric-density
// PSNR (Eq. 14–16) and the MPEG point-to-point (D1) PSNR. Pure functions, thread-safe.
#include <span>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea {

/// Per-point volumetric density (Eq. 14): neighbours of p within radius_m in the same cloud, p itself
/// excluded, divided by the sphere volume 4/3·π·R³. Units: points per m³.
std::vector<double> volumetric_density(std::span<const Point> cloud, double radius_m);

struct PsnrVd {
  double psnr_db = 0;          ///< 10·log10(peak² / max(rms_ab, rms_ba)²); +inf if the densities agree
  double peak = 0;             ///< max over reference points of the mean density of their k nearest neighbours
  double rms_ref_to_test = 0;  ///< RMS of vd_ref(p) − vd_test(nn_test(p)) over reference points
  double rms_test_to_ref = 0;  ///< RMS of vd_test(q) − vd_ref(nn_ref(q)) over test points
};

/// Eq. 14–16. k nearest neighbours exclude the point itself. Throws std::invalid_argument if a cloud is
/// empty or radius_m <= 0.
PsnrVd psnr_volumetric_density(std::span<const Point> ref, std::span<const Point> test, double radius_m, int k = 10);

struct PsnrD1 {
  double psnr_db = 0;          ///< 10·log10(peak² / max(mse_ab, mse_ba)); +inf for identical geometry
  double peak_m = 0;           ///< diagonal of the reference's bounding box
  double mse_ref_to_test = 0;  ///< mean squared distance from each reference point to its nearest test point, m²
  double mse_test_to_ref = 0;
};

/// Symmetric point-to-point PSNR. Throws std::invalid_argument if a cloud is empty.
PsnrD1 psnr_d1(std::span<const Point> ref, std::span<const Point> test);

struct PsnrY {
  double psnr_db = 0;          ///< 10·log10(255² / max(mse_ab, mse_ba)); +inf if every luma matches
  double mse_ref_to_test = 0;  ///< mean of (Y(p) − Y(nn_test(p)))² over reference points, 8-bit units²
  double mse_test_to_ref = 0;  ///< mean of (Y(q) − Y(nn_ref(q)))² over test points
};

/// Luma of an 8-bit sRGB colour, BT.709 weights (as MPEG's pc_error): 0.2126 R + 0.7152 G + 0.0722 B.
double luma_bt709(const Point& p);

/// Symmetric colour PSNR of the luma: every point is compared with the nearest point (geometry) of
/// the other cloud, peak 255. Throws std::invalid_argument if a cloud is empty.
PsnrY psnr_y(std::span<const Point> ref, std::span<const Point> test);

}  // namespace fovea
