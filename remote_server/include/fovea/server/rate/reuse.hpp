#pragma once
// "Do not resend what the operator already has" (issue 18, docs/RATE.md): when may a region the
// operator decoded at frame N stand for the region of the current frame?
//
// A region n built around gaze g_N is reused while
//   (1) the map did not change since frame N (map version), or, for a live map that carries its
//       cells' versions (cell_versions.hpp), no cell that changed since could hold a point of the
//       region's cone band around g_N (inner edge to the outer edge it was built with), and
//   (2) the gaze moved by at most delta_n: delta = angle(g_N, g) + atan(|eye − eye_N| / d0), with
//         delta_n = eps/(1+eps) · (B_n + MAR0/m),
//       B_n the region's inner edge (the fovea's: its outer edge). A point of the reused region
//       comes at most delta_n nearer to the gaze, where the eye resolves MAR(B_n − delta_n) =
//       MAR(B_n)/(1+eps): the region's voxel, sized for its edge (Eq. 1, 12), is then at most eps
//       coarser than what the eye resolves there. For the fovea (never sampled) this bounds the
//       crescent of the new fovea cone that still shows the parafovea's voxels; its interior is
//       the same points. With m = 0.022, MAR0 = 1', eps = 10 %: fovea and parafovea 0.52°,
//       perifovea 0.80°, near peripheral 1.71°, mid peripheral 2.80°, far peripheral 5.52°
//       (docs/RATE.md), and
//   (3) d0 changed by at most a factor (1 ± eps) (every voxel size is proportional to d0), and
//   (4) every region outside n is reused too (reused regions are a suffix of the profile).
// Boundaries: the regions rebuilt (0..k−1) are built from exactly the points the reused regions'
// anchors left inside (reuse_keep_inner), so the operator's cloud has neither gaps nor doubles.
// Pure; thread-safe.
#include <cstdint>
#include <span>
#include <vector>

#include "fovea/common/foveation.hpp"
#include "fovea/common/lod_map.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/server/rate/cell_versions.hpp"

namespace fovea::rate {

inline constexpr double kReuseTolerance = 0.10;  ///< eps: 10 % of the region's MAR / voxel size

/// What the operator has of one region: the frame it was built at and with what.
struct RegionAnchor {
  bool valid = false;
  std::uint64_t frame_id = 0;
  std::uint64_t map_version = 0;
  GazeRay ray;
  double d0_m = 0;
  int level = 0;  ///< quality level it was built at: a better level now means a rebuild
  /// The outer edge of what it holds around `ray` (degrees): the profile's, or 180° when it was the
  /// last region built (it then took every point the reused regions left).
  double outer_deg = 180;
};

/// delta_n of the header (degrees) for region `region` of `profile`.
double reuse_gaze_threshold_deg(const Profile& profile, std::size_t region, double eps = kReuseTolerance);

/// The gaze move between two rays as the header's delta (degrees), with d0 the scale for the eye's
/// translation.
double gaze_move_deg(const GazeRay& from, const GazeRay& to, double d0_m);

/// Conditions (1)–(3) for one region, and that the region was built at `level` or a better one.
/// `cells`: the current map's cell versions (null: any other map version is a change).
bool region_reusable(const Profile& profile, std::size_t region, const RegionAnchor& anchor, std::uint64_t map_version,
                     const GazeRay& ray, double d0_m, double eps = kReuseTolerance, int level = 0,
                     const CellVersions* cells = nullptr);

/// Condition (1) alone: the points the anchor's region holds are the current map's.
bool region_unchanged(const Profile& profile, std::size_t region, const RegionAnchor& anchor, std::uint64_t map_version,
                      const CellVersions* cells);

/// Condition (4): the first region of the reused suffix (regions.size() when none is reused, 0
/// when the whole frame is). `anchors` has one entry per region.
std::size_t first_reused_region(const Profile& profile, std::span<const RegionAnchor> anchors,
                                std::uint64_t map_version, const GazeRay& ray, double d0_m,
                                double eps = kReuseTolerance, int level = 0, const CellVersions* cells = nullptr);

/// The points to rebuild regions 0..k−1 from when regions k.. are reused: those inside the inner
/// cone of every reused region around its own anchor gaze (Alg. 1's test, boundary inner), so that
/// the rebuilt and the reused regions partition the map. `keep` receives the points.
void reuse_keep_inner(std::span<const Point> map, const Profile& profile, std::span<const RegionAnchor> anchors,
                      std::size_t first_reused, Cloud& keep);

/// d0 of a frame (Eq. 9–10) as the full build would find it (the fovea cone's centroid, else the
/// gaze hit, else the map's centroid), for deciding reuse before building: one pass over the map.
/// `map_sum` (may be null): cloud_position_sum(map) when known (MapSnapshot::points_sum), as
/// Foveator::run takes it: the map's centroid then costs no second pass.
double frame_d0_m(std::span<const Point> map, const GazeRay& ray, const Eigen::Vector3d* gaze_hit,
                  const Eigen::Vector3d* map_sum = nullptr);

/// The profile truncated to regions 0..k−1 with region k−1 extended to 180°, for building the
/// rebuilt part from reuse_keep_inner()'s points (its last region takes every leftover point).
Profile truncated_profile(const Profile& profile, std::size_t k);

/// The cones reuse_keep_inner() keeps the points of, for a selection that tests the points itself
/// (the lod selection: LodSelector::run's keep cones): for each reused region j >= first_reused,
/// anchor j's gaze with region j−1's outer edge. `out` receives them (none when first_reused is 0:
/// nothing is rebuilt then).
void reuse_keep_cones(const Profile& profile, std::span<const RegionAnchor> anchors, std::size_t first_reused,
                      std::vector<KeepCone>& out);

}  // namespace fovea::rate
