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
                                   const Eigen::Vector3d* gaze_hit) {
  FoveatedFrame& f = frame_;
  f.points_in = map.size();
  auto t0 = std::chrono::steady_clock::now();
  outer_.clear();
  for (const auto& r : profile.regions) outer_.push_back(r.outer_deg);
  partition(map, ray, outer_, part_, kRetinalRegions[0].outer_deg);
  f.d0 = fovea_distance(part_, map, ray, gaze_hit);
  f.partition_ms = ms_since(t0);

  t0 = std::chrono::steady_clock::now();
  f.regions.resize(profile.regions.size());
  for (std::size_t k = 0; k < profile.regions.size(); ++k) {
    FoveatedRegion& out = f.regions[k];
    out.spec = &profile.regions[k];
    out.voxel_size_m = region_voxel_m(profile, profile.regions[k], f.d0.d0_m);
    out.points_in = part_.regions[k].size();
    if (out.voxel_size_m > 0)
      sampler_.sample(part_.regions[k], out.voxel_size_m, out.points);
    else
      out.points.swap(part_.regions[k]);  // the fovea is not sampled; swapping keeps both buffers warm
  }
  f.sampling_ms = ms_since(t0);
  return f;
}

FoveatedFrame foveate(std::span<const Point> map, const GazeRay& ray, const Profile& profile,
                      const Eigen::Vector3d* gaze_hit) {
  Foveator f;
  return f.run(map, ray, profile, gaze_hit);
}

}  // namespace fovea
