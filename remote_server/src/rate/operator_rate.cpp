#include "fovea/server/rate/operator_rate.hpp"

#include <algorithm>

#include "fovea/server/rate/quality.hpp"

namespace fovea::rate {

namespace {
PathEstimatorConfig estimator_config(const RateSettings& s) {
  PathEstimatorConfig c;
  c.max_rate_Bps = s.max_rate_Bps;
  if (!s.pacing_backlog) c.pacing_rtt_share = 0;
  return c;
}
ControllerConfig controller_config(const RateSettings& s) {
  ControllerConfig c;
  c.fps = s.fps;
  c.step_probe = s.probe;
  return c;
}
}  // namespace

OperatorRate::OperatorRate(const Profile& profile, RateSettings settings)
    : profile_(profile),
      settings_(settings),
      est_(estimator_config(settings)),
      ctl_(profile, controller_config(settings)),
      anchors_(profile.regions.size()),
      probe_interval_s_(probe_cfg_.interval_s) {}

std::optional<ProbeDue> OperatorRate::probe_due(std::int64_t now_ns, const std::optional<TcpSample>& probe_socket) {
  const auto ns = [](double s) { return static_cast<std::int64_t>(s * 1e9); };
  if (!settings_.capacity_probe || !est_.quiet() || !ctl_.could_improve(now_ns)) return std::nullopt;
  if (in_flight_) {
    if (now_ns - in_flight_ns_ < ns(probe_cfg_.timeout_s)) return std::nullopt;
    in_flight_.reset();  // lost, or the operator does not answer
    ++probes_lost_;
  }
  if (last_probe_ns_ && now_ns - *last_probe_ns_ < ns(probe_interval_s_)) return std::nullopt;
  std::uint32_t bytes = probe_cfg_.train_bytes;
  if (probe_socket && probe_socket->snd_cwnd > 0 && probe_socket->snd_mss > 0) {
    if (probe_socket->unacked > 0) return std::nullopt;
    bytes = static_cast<std::uint32_t>(
        std::min<std::uint64_t>(bytes, std::uint64_t{probe_socket->snd_cwnd} * probe_socket->snd_mss));
  }
  if (bytes < probe_cfg_.min_train_bytes) return std::nullopt;
  in_flight_ = ProbeDue{++next_probe_id_, bytes};
  in_flight_ns_ = now_ns;
  last_probe_ns_ = now_ns;
  ++probes_sent_;
  return in_flight_;
}

bool OperatorRate::on_probe_report(std::int64_t now_ns, std::uint64_t probe_id, std::uint32_t bytes, std::int64_t span_ns) {
  if (!in_flight_ || probe_id != in_flight_->id) {
    ++probe_refused_;
    return false;
  }
  const double sent = in_flight_->bytes;
  in_flight_.reset();
  ++probe_reports_;
  const double span_s = std::max(static_cast<double>(span_ns) * 1e-9, probe_cfg_.min_span_s);
  probe_Bps_ = std::min(std::min(static_cast<double>(bytes), sent) / span_s, settings_.max_rate_Bps);
  const bool faster = probe_Bps_ > probe_cfg_.jump_over_estimate * est_.estimate_Bps();
  est_.on_capacity(now_ns, probe_Bps_);
  // A train that showed a better level: the next one soon (the path may carry more still);
  // one that did not: less often, so that a steady slow link pays little for the probing.
  probe_interval_s_ = faster && ctl_.on_capacity(now_ns, probe_Bps_) ? probe_cfg_.interval_s
                                                                     : std::min(2 * probe_interval_s_, probe_cfg_.interval_max_s);
  return true;
}

void OperatorRate::on_dropped(std::int64_t now_ns, std::uint64_t chunks) {
  est_.on_dropped(now_ns, chunks);
  if (chunks > 0)
    for (RegionAnchor& a : anchors_) a.valid = false;
}

bool OperatorRate::on_feedback(std::int64_t now_ns, const ClientFeedback& f) {
  if (!gate_.admit(now_ns, f)) return false;
  est_.on_feedback(now_ns, f);
  return true;
}

bool OperatorRate::reusable(std::size_t r, std::uint64_t frame_id, int level, std::uint64_t map_version,
                            const GazeRay& ray, double d0_m, const CellVersions* cells) const {
  const RegionAnchor& a = anchors_[r];
  if (!a.valid) return false;
  if (!region_due(profile_, r, level, frame_id)) return true;  // the level updates it less often
  return settings_.reuse && region_reusable(profile_, r, a, map_version, ray, d0_m, kReuseTolerance, level, cells);
}

std::size_t OperatorRate::plan_reuse(std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray,
                                     double d0_m, const CellVersions* cells) const {
  std::size_t k = anchors_.size();
  while (k > 0 && reusable(k - 1, frame_id, level, map_version, ray, d0_m, cells)) --k;
  return k;
}

bool OperatorRate::reuse_possible(std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray,
                                  const CellVersions* cells) const {
  if (anchors_.empty()) return false;
  const std::size_t last = anchors_.size() - 1;  // reuse is a suffix: it starts with the last region
  return reusable(last, frame_id, level, map_version, ray, anchors_[last].d0_m, cells);
}

void OperatorRate::on_frame_built(std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray,
                                  double d0_m, std::size_t first_reused, std::span<const std::uint64_t> region_bytes) {
  bool sent[16] = {};
  const std::size_t n = std::min<std::size_t>(anchors_.size(), 16);
  for (std::size_t r = 0; r < n && r < first_reused; ++r) {
    // The last region built takes every point the reused ones leave (truncated_profile).
    const bool last_built = r + 1 == first_reused || r + 1 == anchors_.size();
    anchors_[r] = {true, frame_id, map_version, ray, d0_m, level, last_built ? 180.0 : profile_.regions[r].outer_deg};
    sent[r] = true;
  }
  regions_reused_ += anchors_.size() - std::min(first_reused, anchors_.size());
  ctl_.observe(level, region_bytes, std::span<const bool>(sent, n));
}

bool OperatorRate::admit_frame(std::int64_t now_ns, std::uint64_t bytes) {
  while (!window_.empty() && now_ns - window_.front().t_ns >= 1'000'000'000) {
    window_bytes_ -= window_.front().bytes;
    window_.pop_front();
  }
  if (static_cast<double>(window_bytes_ + bytes) > settings_.max_rate_Bps) {
    ++over_cap_;
    return false;
  }
  window_.push_back({now_ns, bytes});
  window_bytes_ += bytes;
  return true;
}

}  // namespace fovea::rate
