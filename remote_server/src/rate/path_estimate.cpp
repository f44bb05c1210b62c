#include "fovea/server/rate/path_estimate.hpp"

#include <algorithm>
#include <cmath>

namespace fovea::rate {

bool FeedbackGate::admit(std::int64_t now_ns, const ClientFeedback& f) {
  for (double v : {f.received_bytes, f.frames_released, f.frames_complete, f.latency_p50_ms, f.dispersion_Bps})
    if (!std::isfinite(v) || v < 0) {
      ++malformed_;
      return false;
    }
  if (last_ns_ && now_ns - *last_ns_ < min_interval_ns_) {
    ++rate_limited_;
    return false;
  }
  last_ns_ = now_ns;
  ++admitted_;
  return true;
}

PathEstimator::PathEstimator(PathEstimatorConfig cfg) : cfg_(cfg), estimate_Bps_(cfg.max_rate_Bps) {
  cfg_.min_rate_Bps = std::min(cfg_.min_rate_Bps, cfg_.max_rate_Bps);
}

void PathEstimator::on_sockets(std::int64_t now_ns, std::span<const std::optional<TcpSample>> sockets) {
  if (last_acked_.size() != sockets.size()) last_acked_.assign(sockets.size(), 0);
  double acked = 0, capacity = 0;
  backlog_ = 0;
  pacing_backlog_ = 0;
  rtt_at_min_ = !sockets.empty();
  for (std::size_t i = 0; i < sockets.size(); ++i) {
    if (!sockets[i]) continue;
    const TcpSample& s = *sockets[i];
    // A counter that went back is a new connection on that index: its bytes start from zero.
    const std::uint64_t base = s.bytes_acked >= last_acked_[i] ? last_acked_[i] : 0;
    const std::uint64_t delta = s.bytes_acked - base;
    last_acked_[i] = s.bytes_acked;
    acked += static_cast<double>(delta);
    // The socket that finishes a frame's burst last has the link to itself at the end: its last
    // delivery-rate sample is the path's rate, while a sum over sockets that took turns would count
    // the link several times.
    // An app-limited sample (the socket ran out of data: a frame smaller than the path's
    // bandwidth-delay product) measures the flight over a round trip, not the path: left out.
    if (delta > 0 && !s.app_limited) capacity = std::max(capacity, static_cast<double>(s.delivery_rate_Bps));
    // BBR paces each socket at its own bandwidth estimate, which an app-limited stream never
    // raises: after the path got faster, a frame larger than the old pacing rate waits in the
    // sender's kernel while the path stays empty (RTT at its minimum). That backlog is not
    // congestion: taken as one, it would hold the level at the old rate. A queue on the path
    // raises the RTT and counts.
    const bool path_empty = cfg_.pacing_rtt_share > 0 && s.rtt_us > 0 && s.min_rtt_us > 0 &&
                            s.rtt_us <= cfg_.pacing_rtt_share * s.min_rtt_us + cfg_.pacing_rtt_slack_us;
    (path_empty ? pacing_backlog_ : backlog_) += s.notsent_bytes;
    rtt_at_min_ = rtt_at_min_ && s.rtt_us > 0 && s.min_rtt_us > 0 &&
                  s.rtt_us <= cfg_.quiet_rtt_share * s.min_rtt_us + cfg_.quiet_rtt_slack_us;
  }
  window_.push_back({now_ns, acked});
  const auto window_ns = static_cast<std::int64_t>(cfg_.window_s * 1e9);
  while (window_.size() > 2 && now_ns - window_[1].t_ns >= window_ns) window_.erase(window_.begin());
  if (window_.size() >= 2 && now_ns > window_.front().t_ns) {
    double bytes = 0;
    for (std::size_t i = 1; i < window_.size(); ++i) bytes += window_[i].bytes;  // after the first sample
    throughput_Bps_ = bytes / (static_cast<double>(now_ns - window_.front().t_ns) * 1e-9);
  }
  update(now_ns, capacity);
}

void PathEstimator::on_dropped(std::int64_t, std::uint64_t chunks) {
  if (chunks > 0) drops_pending_ = true;
}

void PathEstimator::on_feedback(std::int64_t now_ns, const ClientFeedback& raw) {
  ClientFeedback f = raw;
  auto sane = [](double v) { return std::isfinite(v) && v >= 0 ? v : 0.0; };
  f.received_bytes = sane(f.received_bytes);
  f.frames_released = sane(f.frames_released);
  f.frames_complete = std::min(sane(f.frames_complete), f.frames_released);
  f.latency_p50_ms = sane(f.latency_p50_ms);
  f.dispersion_Bps = std::min(sane(f.dispersion_Bps), cfg_.max_rate_Bps);
  if (f.dispersion_Bps > 0) {
    // The operator timed a frame's bytes arriving back to back: the path's rate, even while the
    // server sends less (app-limited sockets show TCP no capacity). A capacity sample like TCP's,
    // forgotten at the next queue; it can lift the estimate to the cap and no further.
    dispersion_Bps_ = f.dispersion_Bps;
    capacity_.push_back({now_ns, f.dispersion_Bps});
  }
  const bool counters_went_back = f.received_bytes < fb_last_.received_bytes || f.frames_released < fb_last_.frames_released ||
                                  f.frames_complete < fb_last_.frames_complete;
  if (fb_last_ns_ && now_ns > *fb_last_ns_ && !counters_went_back) {
    const double dt = static_cast<double>(now_ns - *fb_last_ns_) * 1e-9;
    // Measured against the server's own clock: a client cannot claim a rate by claiming times.
    // Reported only (statistics): it is the sending rate, which says nothing of the path's.
    fb_rate_Bps_ = std::clamp((f.received_bytes - fb_last_.received_bytes) / dt, 0.0, cfg_.max_rate_Bps);
    const double released = f.frames_released - fb_last_.frames_released;
    bool report = false;
    if (released >= 1) {
      complete_share_ = std::clamp((f.frames_complete - fb_last_.frames_complete) / released, 0.0, 1.0);
      report = 1.0 - complete_share_ > cfg_.incomplete_share;
    }
    if (f.latency_p50_ms > 0 && f.latency_p50_ms < 60'000) {
      min_latency_ms_ = std::min(min_latency_ms_, f.latency_p50_ms);
      report = report || f.latency_p50_ms > min_latency_ms_ + cfg_.latency_rise_ms;
    }
    if (report) fb_unquiet_until_ns_ = now_ns + static_cast<std::int64_t>(cfg_.quiet_feedback_s * 1e9);
    // Only while the stream uses a fair share of the estimate: on a path far faster than the stream
    // (loopback) a late frame is the machine's (CPU), not the path's.
    if (report && throughput_Bps_ >= cfg_.feedback_load_share * estimate_Bps_) {
      // The operator sees incomplete frames or a rising latency: a gentle step down (at most five
      // a second: the gate), and no probing upwards for a while. It can only lower its own rate.
      fb_congested_ = true;
      fb_congested_until_ns_ = now_ns + 500'000'000;
      estimate_Bps_ = std::max(cfg_.min_rate_Bps, cfg_.feedback_decrease * estimate_Bps_);
    }
  }
  fb_last_ = f;
  fb_last_ns_ = now_ns;
}

void PathEstimator::on_capacity(std::int64_t now_ns, double capacity_Bps) {
  if (!std::isfinite(capacity_Bps) || capacity_Bps <= 0) return;
  measured_Bps_ = std::min(capacity_Bps, cfg_.max_rate_Bps);
  measured_ns_ = now_ns;
  capacity_.push_back({now_ns, measured_Bps_});
}

void PathEstimator::update(std::int64_t now_ns, double capacity_Bps) {
  if (fb_congested_ && now_ns >= fb_congested_until_ns_) fb_congested_ = false;
  const bool queue = backlog_ > cfg_.backlog_bytes || drops_pending_;
  congested_ = queue || fb_congested_;
  quiet_ = rtt_at_min_ && !drops_pending_ && !fb_congested_ && now_ns >= fb_unquiet_until_ns_;
  drops_pending_ = false;
  if (capacity_Bps > 0) capacity_.push_back({now_ns, capacity_Bps});
  const auto cap_ns = static_cast<std::int64_t>(cfg_.capacity_window_s * 1e9);
  while (!capacity_.empty() && now_ns - capacity_.front().t_ns > cap_ns) capacity_.erase(capacity_.begin());
  double cap_max = 0;
  for (const Acked& c : capacity_) cap_max = std::max(cap_max, c.bytes);
  if (queue) capacity_.clear();  // samples from before the queue built are no longer the path's
  const double dt = last_ns_ ? std::max(0.0, static_cast<double>(now_ns - *last_ns_) * 1e-9) : 0.0;
  last_ns_ = now_ns;
  if (!congested_) uncongested_s_ += dt;
  else uncongested_s_ = 0;
  if (queue) {
    // A queue is building: down to what gets through, by at most 15 % a sample (frames come at
    // 30 Hz: 100 → 10 Mbit/s takes half a second), never below the throughput measured.
    const double target = std::max(throughput_Bps_, cfg_.congestion_decrease * estimate_Bps_);
    if (!sampled_ || target < estimate_Bps_) estimate_Bps_ = target;
    sampled_ = true;
  } else if (pacing_backlog_ > cfg_.backlog_bytes) {
    // The senders' own pacing holds the bytes back while the path shows no queue: the sockets are
    // not app-limited, so what gets through (and the delivery rate, as BBR probes) is the rate
    // the path gives now. Followed both ways, without the probe; held while no socket has shown a
    // delivery rate (the throughput alone would be the sending rate).
    if (cap_max > 0) {
      estimate_Bps_ = std::max(throughput_Bps_, cap_max);
      sampled_ = true;
    }
  } else {
    // Until a queue says otherwise the estimate stays at its optimistic start (the cap): what an
    // uncongested path carries says nothing of what more it could.
    const double target = std::max(throughput_Bps_, cap_max);
    if (target > estimate_Bps_) {
      estimate_Bps_ += (target - estimate_Bps_) * (1.0 - std::exp(-dt / cfg_.up_time_constant_s));
    }
    // Frames smaller than the path's bandwidth-delay product leave the sockets app-limited: they
    // show no capacity beyond what is sent. A path quiet for a while is probed slowly upwards.
    if (!fb_congested_ && uncongested_s_ > cfg_.probe_after_s) {
      const double crept = estimate_Bps_ * (1.0 + cfg_.probe_per_s * dt);
      // A fresh measure of the capacity probe is the path's rate: the guess stops there (at
      // 10 Mbit/s it crept to 1.46 MB/s over trains measuring 1.06-1.18, and the level overshot).
      const bool measured = measured_ns_ && now_ns - *measured_ns_ <= cap_ns;
      estimate_Bps_ = measured ? std::max(estimate_Bps_, std::min(crept, measured_Bps_)) : crept;
    }
  }
  estimate_Bps_ = std::clamp(estimate_Bps_, cfg_.min_rate_Bps, cfg_.max_rate_Bps);
}

}  // namespace fovea::rate
