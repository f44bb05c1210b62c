#include "fovea/server/rate/reuse.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

namespace fovea::rate {

namespace {
constexpr double kRadToDeg = 180.0 / std::numbers::pi;
}

double reuse_gaze_threshold_deg(const Profile& profile, std::size_t region, double eps) {
  if (region >= profile.regions.size()) return 0;
  const AcuityModel& a = profile.acuity;
  // The edge that comes nearer to the gaze: the region's inner one; for the fovea (inner edge 0°)
  // its outer one, behind which the parafovea's coarser voxels start.
  const double edge = region == 0 ? profile.regions[0].outer_deg : profile.regions[region].inner_deg;
  // MAR(B − δ) ≥ MAR(B)/(1+ε)  ⇔  δ ≤ ε/(1+ε)·(B + MAR0/m). With m = 0 the MAR is flat: any move
  // keeps the acuity, and only the edge itself bounds δ.
  if (!(a.slope_deg_per_deg > 0)) return edge;
  return eps / (1 + eps) * (edge + a.mar0_arcmin / 60.0 / a.slope_deg_per_deg);
}

double gaze_move_deg(const GazeRay& from, const GazeRay& to, double d0_m) {
  const double na = from.direction.norm(), nb = to.direction.norm();
  if (!(na > 0) || !(nb > 0)) return 180;
  const double c = std::clamp(from.direction.dot(to.direction) / (na * nb), -1.0, 1.0);
  // atan2 of |a×b| and a·b stays accurate for tiny angles, where acos(c) does not.
  const double angle = std::atan2(from.direction.cross(to.direction).norm() / (na * nb), c) * kRadToDeg;
  const double shift = (to.eye - from.eye).norm();
  const double translation = d0_m > 0 ? std::atan(shift / d0_m) * kRadToDeg : (shift > 0 ? 180.0 : 0.0);
  return angle + translation;
}

bool region_unchanged(const Profile& profile, std::size_t region, const RegionAnchor& anchor, std::uint64_t map_version,
                      const CellVersions* cells) {
  if (!anchor.valid || region >= profile.regions.size()) return false;
  if (anchor.map_version == map_version) return true;
  if (!cells || cells->version() != map_version || anchor.map_version > map_version) return false;
  // The region holds the points of its band around the anchor's gaze: unchanged while no cell
  // that changed since could hold one of them.
  const double inner = region == 0 ? 0.0 : profile.regions[region].inner_deg;
  return !cells->changed_within(anchor.map_version, anchor.ray, inner, anchor.outer_deg);
}

bool region_reusable(const Profile& profile, std::size_t region, const RegionAnchor& anchor, std::uint64_t map_version,
                     const GazeRay& ray, double d0_m, double eps, int level, const CellVersions* cells) {
  if (!region_unchanged(profile, region, anchor, map_version, cells)) return false;
  if (anchor.level > level) return false;  // built coarser than the level asks for now
  if (!(anchor.d0_m > 0) || !(d0_m > 0) || std::abs(d0_m / anchor.d0_m - 1.0) > eps) return false;
  const double threshold = reuse_gaze_threshold_deg(profile, region, eps);
  return threshold > 0 && gaze_move_deg(anchor.ray, ray, anchor.d0_m) <= threshold;
}

std::size_t first_reused_region(const Profile& profile, std::span<const RegionAnchor> anchors,
                                std::uint64_t map_version, const GazeRay& ray, double d0_m, double eps, int level,
                                const CellVersions* cells) {
  const std::size_t n = std::min(profile.regions.size(), anchors.size());
  std::size_t k = profile.regions.size();
  while (k > 0 && k - 1 < n && region_reusable(profile, k - 1, anchors[k - 1], map_version, ray, d0_m, eps, level, cells)) --k;
  return k;
}

void reuse_keep_cones(const Profile& profile, std::span<const RegionAnchor> anchors, std::size_t first_reused,
                      std::vector<KeepCone>& out) {
  out.clear();
  if (first_reused == 0) return;
  for (std::size_t j = first_reused; j < profile.regions.size() && j < anchors.size(); ++j)
    out.push_back({anchors[j].ray, profile.regions[j - 1].outer_deg});  // anchor j, region j−1's outer edge
}

void reuse_keep_inner(std::span<const Point> map, const Profile& profile, std::span<const RegionAnchor> anchors,
                      std::size_t first_reused, Cloud& keep) {
  if (first_reused == 0) {  // the whole frame is reused: nothing to rebuild
    keep.clear();
    return;
  }
  // The build at anchor j put into regions < j exactly the points Alg. 1 finds within region j−1's
  // outer bound (= region j's inner one) of the anchor's gaze, among what was left to it: a point is
  // kept when every reused region's anchor puts it into region 0 of {outer_{j−1}, 180°}. One pass,
  // in map order (as partitioning once per reused region would leave them).
  thread_local std::vector<KeepCone> keep_cones;
  thread_local std::vector<ConeClassifier> cones;
  reuse_keep_cones(profile, anchors, first_reused, keep_cones);
  cones.clear();
  for (const KeepCone& c : keep_cones) {
    const double bounds[2] = {c.inside_deg, 180.0};
    cones.emplace_back(c.ray, bounds);
  }
  ConeClassifier::select_first_region(cones, map, keep);
}

double frame_d0_m(std::span<const Point> map, const GazeRay& ray, const Eigen::Vector3d* gaze_hit,
                  const Eigen::Vector3d* map_sum) {
  // Foveator::run's count and sum of the fovea cone (the same doubles), without labelling the map.
  const double bounds[1] = {180.0};
  const ConeClassifier cone(ray, bounds, kRetinalRegions[0].outer_deg);
  std::size_t points;
  Eigen::Vector3d sum;
  cone.fovea_cone(map, points, sum);
  return fovea_distance(points, sum, map, ray, gaze_hit, map_sum).d0_m;
}

Profile truncated_profile(const Profile& profile, std::size_t k) {
  Profile p = profile;
  k = std::clamp<std::size_t>(k, 1, p.regions.size());
  p.regions.resize(k);
  p.regions.back().outer_deg = 180;
  return p;
}

}  // namespace fovea::rate
