#pragma once
// The foveation stage of one frame: partition (Alg. 1) → d0 (Eq. 9–10) → per-region voxel size
// (Eq. 11–12) → sampling (Eq. 13). Pure; the caller encodes and ships the regions.
#include <vector>

#include "fovea/common/foveation.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/common/sampling.hpp"

namespace fovea {

/// A run of an unsampled region's points that is one node of the multi-resolution map taken whole
/// (lod selection, LodSelectConfig::part_min_points): the map's slots [slot, slot + count), the same
/// points in every frame that takes the node, for as long as the map's layout_id() stands
/// (FoveatedFrame::layout_id). A server may encode it once and send the bytes in many frames and to
/// many operators (FramePipeline's part cache, docs/LOD.md "Parts").
struct RegionPart {
  std::uint32_t offset = 0;  ///< its first point in FoveatedRegion::points
  std::uint32_t count = 0;
  std::uint32_t slot = 0;    ///< its first map slot (LodMap::Node::first)
};

struct FoveatedRegion {
  const RegionSpec* spec = nullptr;  ///< points into the profile passed to foveate()
  double voxel_size_m = 0;           ///< 0 for an unsampled region
  std::size_t points_in = 0;
  Cloud points;                      ///< sampled output
  /// lod, unsampled regions: the runs of `points` that are map nodes, by offset, disjoint; the
  /// other points are the region's own. Empty on the exact path.
  std::vector<RegionPart> parts;
};

struct FoveatedFrame {
  D0 d0;
  std::vector<FoveatedRegion> regions;
  double partition_ms = 0;
  double sampling_ms = 0;
  std::size_t points_in = 0;
  /// LodMap::layout_id() of the map the regions' parts name; 0: no parts (the exact path).
  std::uint64_t layout_id = 0;
  std::size_t points_out() const;
};

/// Voxel size of a region for a given d0 (0 when the region is not sampled).
double region_voxel_m(const Profile& profile, const RegionSpec& region, double d0_m);

/// The psnr radius R of the paper: mean of the F3 voxel sizes of regions 1–5 (inner eccentricities
/// 5, 8, 18, 30, 60 degrees) for the given d0.
double default_psnr_radius_m(const AcuityModel& acuity, double d0_m);

/// The stage with its working memory: a frame loop that reuses one Foveator allocates nothing once
/// warm (on this VM a fresh page costs more than sampling the points on it). Not thread-safe: one
/// per pipeline thread.
class Foveator {
 public:
  /// Runs the stage. `gaze_hit` (may be null) is the ray-cast hit, used for d0 when the fovea cone
  /// is empty. The result stays valid until the next run(). Throws std::invalid_argument for a
  /// zero gaze direction. `map_sum` (may be null): cloud_position_sum(map), known beforehand for a
  /// map that many frames foveate (MapSnapshot::points_sum): d0's last fallback then takes no pass
  /// over the map. The frame is the same with or without it.
  const FoveatedFrame& run(std::span<const Point> map, const GazeRay& ray, const Profile& profile,
                           const Eigen::Vector3d* gaze_hit = nullptr, const Eigen::Vector3d* map_sum = nullptr);

 private:
  ConeLabels labels_;
  std::vector<VoxelSampler> samplers_;  ///< one per region: the regions are sampled in one pass
  FoveatedFrame frame_;
  std::vector<double> outer_;
};

/// One-off convenience over a temporary Foveator.
FoveatedFrame foveate(std::span<const Point> map, const GazeRay& ray, const Profile& profile,
                      const Eigen::Vector3d* gaze_hit = nullptr);

}  // namespace fovea
