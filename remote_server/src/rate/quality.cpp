#include "fovea/server/rate/quality.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "fovea/common/codec/codec.hpp"
#include "fovea/server/rate/reuse.hpp"

namespace fovea::rate {

namespace {

// voxel_scale, sampled_color_bits, outer_period, sampled_bytes_share (office1 F2/F3, docs/RATE.md).
constexpr QualityLevel kLevels[] = {
    {1.0, 0, 1, 1.00},
    {1.5, 5, 1, 0.51},
    {2.0, 5, 2, 0.36},
    {2.0, 4, 3, 0.31},
    {3.0, 4, 3, 0.18},
    {4.0, 3, 4, 0.11},
};

int profile_sampled_bits(const CodecSpec& codec) {
  int color = 8, sampled = 0;
  for (const auto& [k, v] : codec.params) {
    if (k == "color_bits") color = std::stoi(v);
    if (k == "sampled_color_bits") sampled = std::stoi(v);
  }
  return sampled ? sampled : color;
}

}  // namespace

std::span<const QualityLevel> quality_levels() { return kLevels; }

Profile level_profile(const Profile& profile, int level) {
  if (level < 0 || level > max_quality_level())
    throw std::invalid_argument("quality level " + std::to_string(level) + " outside 0.." +
                                std::to_string(max_quality_level()));
  if (level == 0) return profile;
  const QualityLevel& q = kLevels[level];
  Profile p = profile;
  const AcuityModel& a = p.acuity;
  if (q.voxel_scale != 1.0 && !(a.slope_deg_per_deg > 0))
    throw std::invalid_argument("quality level " + std::to_string(level) + ": profile '" + p.name +
                                "' has acuity slope 0, so its voxel size cannot be scaled");
  for (RegionSpec& r : p.regions) {
    if (!r.sampled) continue;
    // MAR(E') = s·MAR(E)  =>  E' = (s·MAR(E) − MAR0) / m; voxel_m(d0, E') = s·voxel_m(d0, E).
    r.voxel_eccentricity_deg = (q.voxel_scale * a.mar_deg(r.voxel_eccentricity_deg) - a.mar0_arcmin / 60.0) /
                               a.slope_deg_per_deg;
  }
  if (q.sampled_color_bits > 0 && p.codec.name == "fovea") {
    const int bits = std::min(q.sampled_color_bits, profile_sampled_bits(p.codec));
    auto it = std::find_if(p.codec.params.begin(), p.codec.params.end(),
                           [](const auto& kv) { return kv.first == "sampled_color_bits"; });
    if (it == p.codec.params.end())
      p.codec.params.emplace_back("sampled_color_bits", std::to_string(bits));
    else
      it->second = std::to_string(bits);
  }
  return p;
}

bool region_due(const Profile& profile, std::size_t region, int level, std::uint64_t frame_id) {
  if (level <= 0 || level > max_quality_level() || region >= profile.regions.size()) return true;
  const RegionSpec& r = profile.regions[region];
  const auto period = static_cast<std::uint64_t>(kLevels[level].outer_period);
  if (!r.sampled || r.inner_deg < kOuterFromDeg || period <= 1) return true;
  // All outer regions on the same frames: they are the outermost suffix of the profile, which is
  // what region reuse keeps consistent (reuse.hpp).
  return frame_id % period == 0;
}

LevelSet::LevelSet(const Profile& profile, const std::string& where) {
  for (int l = 0; l <= max_quality_level(); ++l) {
    Level lv;
    lv.full = level_profile(profile, l);
    for (std::size_t k = 1; k <= lv.full.regions.size(); ++k) lv.truncated.push_back(truncated_profile(lv.full, k));
    lv.codec = codec::make_codec(lv.full.codec, where + " (quality level " + std::to_string(l) + ")");
    levels_.push_back(std::move(lv));
  }
}

}  // namespace fovea::rate
