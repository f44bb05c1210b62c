#pragma once
// Foveation model of the paper: retinal regions (Table II), the acuity model MAR(E) = m·E + MAR0
// (Eq. 1, 12) and the voxel size of a region from the fovea distance d0 (Eq. 8–12).
#include <string>
#include <vector>

namespace fovea {

/// Linear acuity model. Angles in degrees, except MAR0 which is given in arcminutes.
struct AcuityModel {
  double slope_deg_per_deg = 0.022;  ///< m, paper range [0.022, 0.034]
  double mar0_arcmin = 1.0;          ///< MAR0, paper range [1, 2] arcmin

  /// Minimum angle of resolution at eccentricity E, in degrees (Eq. 1).
  double mar_deg(double eccentricity_deg) const { return slope_deg_per_deg * eccentricity_deg + mar0_arcmin / 60.0; }

  /// Fovea voxel size v0 = d0·tan(MAR0) in metres (Eq. 11).
  double fovea_voxel_m(double d0_m) const;

  /// Voxel size of a region whose inner eccentricity is E_n (Eq. 12). The recurrence
  /// v_n = MAR(E_n)/MAR(E_{n-1})·v_{n-1} telescopes from v0 (E_0 = 0, MAR(0) = MAR0) to
  /// v_n = MAR(E_n)/MAR0·v0, which is what this returns.
  double voxel_m(double d0_m, double eccentricity_deg) const;
};

/// The six retinal regions of Table II, as half-angle eccentricity bounds in degrees.
struct RetinalRegion {
  const char* name;
  double inner_deg;
  double outer_deg;
};
inline constexpr RetinalRegion kRetinalRegions[6] = {
    {"fovea", 0, 5},           {"parafovea", 5, 8},         {"perifovea", 8, 18},
    {"near_peripheral", 18, 30}, {"mid_peripheral", 30, 60}, {"far_peripheral", 60, 180},
};

/// One region of a profile: a cone shell [inner, outer) around the gaze ray.
struct RegionSpec {
  std::string name;
  double inner_deg = 0;
  double outer_deg = 180;
  bool sampled = false;
  /// Eccentricity whose MAR sets the voxel size (the region's own inner eccentricity, 60° for a
  /// "remainder", 18° for F0). Ignored when !sampled.
  double voxel_eccentricity_deg = 0;
};

/// Codec selection: a name and free-form key=value settings, interpreted by the codec registry.
struct CodecSpec {
  std::string name = "raw";
  std::vector<std::pair<std::string, std::string>> params;
};

/// A foveation profile (§4.2: F0, F1, F2, F3, FREF).
struct Profile {
  std::string name;
  AcuityModel acuity;
  std::vector<RegionSpec> regions;
  CodecSpec codec;
};

/// Checks the profile's invariants; throws InputError naming `where` and the bad key.
/// Regions must start at 0°, be contiguous, strictly increasing and end at 180°.
void validate_profile(const Profile& profile, const std::string& where);

}  // namespace fovea
