#include "fovea/common/foveation.hpp"

#include <cmath>
#include <numbers>

#include "fovea/common/error.hpp"

namespace fovea {

namespace {
constexpr double kDegToRad = std::numbers::pi / 180.0;
}

double AcuityModel::fovea_voxel_m(double d0_m) const { return d0_m * std::tan(mar0_arcmin / 60.0 * kDegToRad); }

double AcuityModel::voxel_m(double d0_m, double eccentricity_deg) const {
  // Eq. 12 telescoped: v_n = Π MAR(E_k)/MAR(E_{k-1}) · v0 = MAR(E_n)/MAR(0) · v0.
  return mar_deg(eccentricity_deg) / mar_deg(0.0) * fovea_voxel_m(d0_m);
}

void validate_profile(const Profile& p, const std::string& where) {
  if (p.name.empty()) throw_input_error(where, "key 'name' is missing or empty");
  if (!(p.acuity.slope_deg_per_deg >= 0) || !std::isfinite(p.acuity.slope_deg_per_deg))
    throw_input_error(where, "key 'acuity.slope_deg_per_deg' must be a finite number >= 0");
  if (!(p.acuity.mar0_arcmin > 0) || !std::isfinite(p.acuity.mar0_arcmin))
    throw_input_error(where, "key 'acuity.mar0_arcmin' must be a finite number > 0");
  if (p.regions.empty()) throw_input_error(where, "key 'regions' must list at least one region");
  if (p.regions.size() > 16) throw_input_error(where, "key 'regions' lists more than 16 regions");
  double prev_outer = 0;
  for (std::size_t i = 0; i < p.regions.size(); ++i) {
    const RegionSpec& r = p.regions[i];
    const std::string key = "regions[" + std::to_string(i) + "]";
    if (r.name.empty()) throw_input_error(where, key + ".name is missing or empty");
    if (!std::isfinite(r.inner_deg) || !std::isfinite(r.outer_deg) || r.inner_deg < 0 || r.outer_deg < 0)
      throw_input_error(where, key + ".eccentricity_deg must be non-negative finite numbers");
    if (r.inner_deg != prev_outer)
      throw_input_error(where, key + ".eccentricity_deg starts at " + std::to_string(r.inner_deg) +
                                   " but the previous region ends at " + std::to_string(prev_outer) +
                                   " (regions must be contiguous from 0)");
    if (!(r.outer_deg > r.inner_deg))
      throw_input_error(where, key + ".eccentricity_deg must be increasing (outer > inner)");
    if (r.outer_deg > 180) throw_input_error(where, key + ".eccentricity_deg exceeds 180 degrees");
    if (r.sampled && (!std::isfinite(r.voxel_eccentricity_deg) || r.voxel_eccentricity_deg < 0 ||
                      r.voxel_eccentricity_deg > 180))
      throw_input_error(where, key + ".voxel_eccentricity_deg must be in [0, 180]");
    prev_outer = r.outer_deg;
  }
  if (prev_outer != 180)
    throw_input_error(where, "the last region must end at 180 degrees so that every point has a region");
  if (p.codec.name.empty()) throw_input_error(where, "key 'codec.name' is missing or empty");
}

}  // namespace fovea
