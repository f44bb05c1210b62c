#include "fovea/server/rate/controller.hpp"

#include <algorithm>

namespace fovea::rate {

namespace {

double region_share(const RegionSpec& r, const QualityLevel& q) { return r.sampled ? q.sampled_bytes_share : 1.0; }

double region_period(const RegionSpec& r, const QualityLevel& q) {
  return r.sampled && r.inner_deg >= kOuterFromDeg ? static_cast<double>(std::max(1, q.outer_period)) : 1.0;
}

}  // namespace

LevelController::LevelController(const Profile& profile, ControllerConfig cfg)
    : profile_(profile), cfg_(cfg), level0_bytes_(profile.regions.size(), 0.0) {
  max_level_ = cfg_.max_level < 0 ? max_quality_level() : std::min(cfg_.max_level, max_quality_level());
  // A profile without sampled regions has nothing to trade: every level is level 0.
  if (std::none_of(profile_.regions.begin(), profile_.regions.end(), [](const RegionSpec& r) { return r.sampled; }))
    max_level_ = 0;
}

double LevelController::expected_Bps(int level) const {
  const QualityLevel& q = quality_levels()[static_cast<std::size_t>(std::clamp(level, 0, max_quality_level()))];
  double bytes = 0;
  for (std::size_t r = 0; r < profile_.regions.size(); ++r)
    bytes += level0_bytes_[r] * region_share(profile_.regions[r], q) / region_period(profile_.regions[r], q);
  return bytes * cfg_.fps;
}

void LevelController::observe(int level, std::span<const std::uint64_t> region_bytes, std::span<const bool> region_sent) {
  const QualityLevel& q = quality_levels()[static_cast<std::size_t>(std::clamp(level, 0, max_quality_level()))];
  const std::size_t n = std::min({region_bytes.size(), region_sent.size(), level0_bytes_.size()});
  for (std::size_t r = 0; r < n; ++r) {
    if (!region_sent[r]) continue;
    const double as_level0 = static_cast<double>(region_bytes[r]) / region_share(profile_.regions[r], q);
    level0_bytes_[r] = learnt_ ? (1 - cfg_.cost_smoothing) * level0_bytes_[r] + cfg_.cost_smoothing * as_level0 : as_level0;
  }
  learnt_ = true;
}

int LevelController::decide(std::int64_t now_ns, double estimate_Bps) {
  if (!learnt_) return level_;  // nothing sent yet: no cost to compare
  const int before = level_;
  // Degrade at once to the first level that fits below down_headroom (the last level if none does).
  if (expected_Bps(level_) > cfg_.down_headroom * estimate_Bps) {
    int l = level_;
    while (l < max_level_ && expected_Bps(l) > cfg_.down_headroom * estimate_Bps) ++l;
    level_ = l;
    up_candidate_ = -1;
  } else {
    // The best level that fits with the wider margin; improve after it has fitted for up_hold_s.
    int best = level_;
    while (best > 0 && expected_Bps(best - 1) <= cfg_.up_headroom * estimate_Bps) --best;
    if (best < level_) {
      if (up_candidate_ < 0) {
        up_since_ns_ = now_ns;
        up_candidate_ = best;
      }
      up_candidate_ = std::max(up_candidate_, best);  // the least improvement that held all along
      if (static_cast<double>(now_ns - up_since_ns_) >= cfg_.up_hold_s * 1e9) {
        level_ = up_candidate_;
        up_candidate_ = -1;
      }
    } else {
      up_candidate_ = -1;
    }
  }
  if (level_ != before) ++changes_;
  return level_;
}

}  // namespace fovea::rate
