#include "fovea/common/foveate.hpp"

#include <chrono>

#include "fovea/common/sampling.hpp"

namespace fovea {

namespace {
double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
}  // namespace

std::size_t FoveatedFrame::points_out() const {
  std::size_t n = 0;
  for (const auto& r : regions) n += r.points.size();
  return n;
}

double region_voxel_m(const Profile& profile, const RegionSpec& region, double d0_m) {
  return region.sampled ? profile.acuity.voxel_m(d0_m, region.voxel_eccentricity_deg) : 0.0;
}

double default_psnr_radius_m(const AcuityModel& acuity, double d0_m) {
  double sum = 0;
  for (int i = 1; i <= 5; ++i) sum += acuity.voxel_m(d0_m, kRetinalRegions[i].inner_deg);
  return sum / 5.0;
}

const FoveatedFrame& Foveator::run(std::span<const Point> map, const GazeRay& ray, const Profile& profile,
                                   const Eigen::Vector3d* gaze_hit, const Eigen::Vector3d* map_sum) {
  // Partition (Alg. 1) as a label per point, then one pass that puts each run of points of one
  // region into that region's grid (or copies it, unsampled): no region clouds in between. Every
  // voxel gets the same points in the same order as partition() followed by sample() would give it.
  FoveatedFrame& f = frame_;
  f.points_in = map.size();
  auto t0 = std::chrono::steady_clock::now();
  outer_.clear();
  for (const auto& r : profile.regions) outer_.push_back(r.outer_deg);
  const ConeClassifier cone(ray, outer_, kRetinalRegions[0].outer_deg);
  cone.classify(map, labels_);
  f.d0 = fovea_distance(labels_.fovea_cone_points, labels_.fovea_cone_sum, map, ray, gaze_hit, map_sum);
  f.partition_ms = ms_since(t0);

  t0 = std::chrono::steady_clock::now();
  const std::size_t n_regions = profile.regions.size();
  f.regions.resize(n_regions);
  if (samplers_.size() < n_regions) samplers_.resize(n_regions);
  bool sampled[16];
  for (std::size_t k = 0; k < n_regions; ++k) {
    FoveatedRegion& out = f.regions[k];
    out.spec = &profile.regions[k];
    out.voxel_size_m = region_voxel_m(profile, profile.regions[k], f.d0.d0_m);
    out.points_in = 0;
    out.points.clear();  // keeps capacity
    sampled[k] = out.voxel_size_m > 0;  // as sample(): voxel_m <= 0 copies
    if (sampled[k]) samplers_[k].open(out.voxel_size_m);
  }
  labels_.for_each_run([&](std::uint8_t k, std::size_t i, std::size_t j) {
    f.regions[k].points_in += j - i;
    if (sampled[k])
      samplers_[k].put(map.subspan(i, j - i));
    else
      f.regions[k].points.insert(f.regions[k].points.end(), map.begin() + static_cast<std::ptrdiff_t>(i),
                                 map.begin() + static_cast<std::ptrdiff_t>(j));
  });
  for (std::size_t k = 0; k < n_regions; ++k)
    if (sampled[k]) samplers_[k].close(f.regions[k].points);
  f.sampling_ms = ms_since(t0);
  return f;
}

FoveatedFrame foveate(std::span<const Point> map, const GazeRay& ray, const Profile& profile,
                      const Eigen::Vector3d* gaze_hit) {
  Foveator f;
  return f.run(map, ray, profile, gaze_hit);
}

}  // namespace fovea
