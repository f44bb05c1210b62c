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
  floor_level_ = floor_before_probe_ = max_level_ + 1;
  backoff_until_ns_.assign(static_cast<std::size_t>(max_level_ + 1), 0);
  backoff_s_.assign(static_cast<std::size_t>(max_level_ + 1), cfg_.probe_backoff_s);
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
  double sent = 0;
  for (std::size_t r = 0; r < region_bytes.size(); ++r) sent += static_cast<double>(region_bytes[r]);
  probe_sent_bytes_ += sent;
}

int LevelController::decide(std::int64_t now_ns, double estimate_Bps, bool quiet) {
  if (!learnt_) return level_;  // nothing sent yet: no cost to compare
  const int before = level_;
  probe(now_ns, estimate_Bps, quiet);
  // Degrade at once to the first level that fits below down_headroom (the last level if none does).
  if (expected_Bps(level_) > cfg_.down_headroom * estimate_Bps) {
    int l = level_;
    while (l < max_level_ && expected_Bps(l) > cfg_.down_headroom * estimate_Bps) ++l;
    // What a probe proved holds while the path stays quiet, whatever the (app-limited) estimate.
    level_ = std::min(l, floor_level_);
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
  if (level_ != before) {
    ++changes_;
    last_change_ns_ = now_ns;
  }
  return level_;
}

void LevelController::probe(std::int64_t now_ns, double estimate_Bps, bool quiet) {
  const auto ns = [](double s) { return static_cast<std::int64_t>(s * 1e9); };
  // The path is faster than when the last probe failed: the backoffs were about another path.
  if (estimate_at_failure_ > 0 && estimate_Bps > cfg_.probe_reset_rise * estimate_at_failure_) {
    std::fill(backoff_until_ns_.begin(), backoff_until_ns_.end(), 0);
    std::fill(backoff_s_.begin(), backoff_s_.end(), cfg_.probe_backoff_s);
    estimate_at_failure_ = 0;
  }
  if (!quiet) {
    const bool was_quiet = quiet_since_ns_ >= 0;
    quiet_since_ns_ = -1;
    if (floor_level_ > max_level_ && probe_from_ < 0) return;
    if (was_quiet || probe_from_ >= 0) {
      // A probe (or what it proved) ended the quiet: this level, and every better one, is not
      // probed again for a while (a fixation's reused frames let a probe climb past what the
      // path carries, and each level would fail in turn at the next saccade).
      const auto l = static_cast<std::size_t>(level_);
      const double wait_s = backoff_s_[l];
      for (std::size_t j = 0; j <= l; ++j) {
        backoff_until_ns_[j] = std::max(backoff_until_ns_[j], now_ns + ns(wait_s));
        backoff_s_[j] = std::max(backoff_s_[j], std::min(2 * wait_s, cfg_.probe_backoff_max_s));
      }
      // The estimate before the probe: at the failure it is already down with the queue.
      estimate_at_failure_ = std::max(estimate_at_probe_, estimate_Bps);
      ++probes_failed_;
      if (probe_from_ >= 0) {
        // Back at once to where the probe started, and to the floor that held there, for the
        // time the probe's own excess takes to drain.
        level_ = probe_from_;
        probe_from_ = -1;
        floor_level_ = floor_before_probe_;
        floor_hold_until_ns_ = now_ns + ns(cfg_.probe_interval_s);
        return;
      }
    }
    if (now_ns < floor_hold_until_ns_) return;
    // Still not quiet, and no probe to blame: the floor is dropped, and the estimate decides at
    // once. (Falling a level a frame kept a level proven during a fixation for several late
    // frames at the next saccade on a slow link.)
    floor_level_ = max_level_ + 1;
    return;
  }
  if (quiet_since_ns_ < 0) quiet_since_ns_ = now_ns;
  const std::int64_t interval = ns(cfg_.probe_interval_s);
  if (probe_from_ >= 0) {
    if (now_ns - probe_since_ns_ < interval) return;
    // A probe proves its level only by carrying that level's bytes: frames that were mostly reused
    // (a fixation) show nothing, and the probe stays open (held, not confirmed) until they do.
    const double sent_Bps = probe_sent_bytes_ / (static_cast<double>(now_ns - probe_since_ns_) * 1e-9);
    if (sent_Bps < cfg_.probe_load_share * expected_Bps(level_)) {
      probe_since_ns_ = now_ns;  // the next interval's frames are the next test
      probe_sent_bytes_ = 0;
      return;
    }
    // Quiet at the better level for a whole interval, carrying its bytes: it holds.
    probe_from_ = -1;
    backoff_s_[static_cast<std::size_t>(level_)] = cfg_.probe_backoff_s;
  }
  if (!cfg_.step_probe) return;
  if (level_ == 0 || now_ns - quiet_since_ns_ < interval || now_ns - last_change_ns_ < interval) return;
  if (now_ns < backoff_until_ns_[static_cast<std::size_t>(level_ - 1)]) return;
  start_probe(now_ns, estimate_Bps, level_ - 1);  // decide() counts the change
}

void LevelController::start_probe(std::int64_t now_ns, double estimate_Bps, int level) {
  floor_before_probe_ = floor_level_;
  estimate_at_probe_ = estimate_Bps;
  probe_from_ = level_;
  probe_since_ns_ = last_change_ns_ = now_ns;
  probe_sent_bytes_ = 0;
  level_ = level;
  ++probes_;
  floor_level_ = level_;
}

bool LevelController::could_improve(std::int64_t now_ns) const {
  return learnt_ && level_ > 0 && probe_from_ < 0 && now_ns >= backoff_until_ns_[static_cast<std::size_t>(level_ - 1)];
}

bool LevelController::on_capacity(std::int64_t now_ns, double capacity_Bps) {
  if (!could_improve(now_ns)) return false;
  int best = level_;
  while (best > 0 && expected_Bps(best - 1) <= cfg_.up_headroom * capacity_Bps &&
         now_ns >= backoff_until_ns_[static_cast<std::size_t>(best - 1)])
    --best;
  if (best == level_) return false;
  // The floor keeps it whatever the (app-limited) estimate, while the path stays quiet; the quiet
  // the pipeline last saw counts as its start, so the jump holds after probe_interval_s of quiet.
  start_probe(now_ns, capacity_Bps, best);
  if (quiet_since_ns_ < 0) quiet_since_ns_ = now_ns;
  up_candidate_ = -1;
  ++changes_;
  ++jumps_;
  return true;
}

}  // namespace fovea::rate
