#pragma once
// Rate control of one operator, the per-frame step of the server's frame pipeline (issue 18):
//   choose_level()  → the quality level of the next frame (LevelController on the PathEstimator),
//   plan_reuse()    → from which region on the operator's copies stand for this frame (reuse.hpp,
//                     and the outer regions a level updates less often),
//   on_frame_built()→ what the operator will hold (anchors) and what the frame cost (controller),
//   admit_frame()   → the hard cap: a frame that would take the last second's bytes over
//                     stream.max_rate_MBps is not sent.
// Inputs from the io side: TCP_INFO samples, latest-wins drops, operator feedback (gated).
// Owns: the estimator, the controller, the anchors, the cap window. Time injected (ns, monotonic).
// Not thread-safe: the caller serializes (the operator's pipeline thread, feedback under a mutex).
#include <cstdint>
#include <deque>
#include <optional>
#include <span>
#include <vector>

#include "fovea/common/foveation.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/server/rate/controller.hpp"
#include "fovea/server/rate/path_estimate.hpp"
#include "fovea/server/rate/reuse.hpp"

namespace fovea::rate {

struct RateSettings {
  double max_rate_Bps = 125e6;  ///< stream.max_rate_MBps · 1e6
  double fps = 30;              ///< pipeline.frame_rate_hz
  bool reuse = true;            ///< send "unchanged since frame N" for regions the operator holds
  bool pacing_backlog = false;  ///< stream.pacing_backlog (PathEstimatorConfig::pacing_rtt_share)
  bool probe = false;           ///< stream.rate_probe: step up to better levels while the path is quiet
  bool capacity_probe = true;   ///< stream.capacity_probe: padding trains on the probe stream (when attached)
};

/// The capacity probe (docs/RATE.md): while the path is quiet and a better level could be used, a
/// padding train every interval_s on the operator's probe stream; the operator times its arrival
/// and reports, and the controller jumps to the best level the measured rate carries.
struct CapacityProbeConfig {
  /// The train on the wire. Within ten segments (Linux's initial and restart window), so it leaves
  /// at once whatever the probe socket's idle time.
  std::uint32_t train_bytes = 14000;
  std::uint32_t min_train_bytes = 5000;
  double interval_s = 0.2;       ///< between trains ...
  double interval_max_s = 0.8;   ///< ... doubled up to this after each train that showed no better level
  double timeout_s = 1.0;        ///< a train unanswered this long is forgotten (counted)
  double min_span_s = 20e-6;     ///< a reported span is taken as at least this
  /// A measure jumps the level only when it is this far over the estimate: the path is faster than
  /// the sockets show. Below it the controller's own hysteresis decides (on a steady slow link the
  /// measure is the link, and a jump there would be a step probe's spending).
  double jump_over_estimate = 1.5;
};

/// A padding train due now: its id and its size on the wire.
struct ProbeDue {
  std::uint64_t id = 0;
  std::uint32_t bytes = 0;
};

class OperatorRate {
 public:
  OperatorRate(const Profile& profile, RateSettings settings);

  void on_sockets(std::int64_t now_ns, std::span<const std::optional<TcpSample>> sockets) { est_.on_sockets(now_ns, sockets); }
  /// A chunk of a frame was dropped by latest-wins: the operator holds an older copy of that region
  /// than the server's anchors say, so every anchor is dropped (the next frame is rebuilt whole).
  void on_dropped(std::int64_t now_ns, std::uint64_t chunks);
  /// Operator feedback; false when the gate refused it (rate-limited or malformed).
  bool on_feedback(std::int64_t now_ns, const ClientFeedback& f);

  int choose_level(std::int64_t now_ns) {
    return ctl_.decide(now_ns, est_.estimate_Bps(), (settings_.probe || settings_.capacity_probe) && est_.quiet());
  }
  /// A padding train to send now on the probe stream, or nullopt: capacity probe off, level 0, no
  /// better level out of its backoff, the path not quiet, a train still unanswered (until
  /// timeout_s), the interval not yet over, or the probe socket (`probe_socket`, its TCP_INFO when
  /// readable) with segments still in flight. The train is at most the socket's congestion window
  /// (after a loss reno's window is halved, and a longer train would arrive in two flights a round
  /// trip apart), and at least min_train_bytes (else none).
  std::optional<ProbeDue> probe_due(std::int64_t now_ns, const std::optional<TcpSample>& probe_socket = std::nullopt);
  /// The operator's report of a train (untrusted): only the train in flight counts, its bytes at
  /// most what was sent, its span at least min_span_s, the rate at most max_rate_Bps. A capacity
  /// sample for the estimator, and the controller's jump when it is jump_over_estimate over the
  /// estimate. False when refused (another id).
  bool on_probe_report(std::int64_t now_ns, std::uint64_t probe_id, std::uint32_t bytes, std::int64_t span_ns);
  /// The last train's measured rate (0: none yet).
  double probe_MBps() const { return probe_Bps_ / 1e6; }
  std::uint64_t probes_sent() const { return probes_sent_; }
  std::uint64_t probe_reports() const { return probe_reports_; }
  std::uint64_t probe_reports_refused() const { return probe_refused_; }
  std::uint64_t probes_unanswered() const { return probes_lost_; }
  /// The first region of the suffix the operator's copies stand for at this frame (regions.size():
  /// none). `d0_m` is the current frame's d0; `cells` the map's cell versions (live map; null: any
  /// other map version rebuilds everything).
  std::size_t plan_reuse(std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray,
                         double d0_m, const CellVersions* cells = nullptr) const;
  /// Whether any region could be reused at all, before d0 is known (saves computing d0 when no
  /// anchor is close): the same checks as plan_reuse with d0 taken from each anchor.
  bool reuse_possible(std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray,
                      const CellVersions* cells = nullptr) const;
  const RegionAnchor& anchor(std::size_t region) const { return anchors_[region]; }
  std::span<const RegionAnchor> anchors() const { return anchors_; }

  /// The frame was built and handed to the io side: regions < first_reused were rebuilt (their
  /// bytes in region_bytes), the others sent as "unchanged".
  void on_frame_built(std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray, double d0_m,
                      std::size_t first_reused, std::span<const std::uint64_t> region_bytes);
  /// The hard cap over a sliding second; counts the frames it refuses. Call before on_frame_built.
  bool admit_frame(std::int64_t now_ns, std::uint64_t bytes);

  double estimate_MBps() const { return est_.estimate_Bps() / 1e6; }
  int quality_level() const { return ctl_.level(); }
  double complete_share() const { return est_.complete_share(); }
  double dispersion_MBps() const { return est_.dispersion_Bps() / 1e6; }
  bool congested() const { return est_.congested(); }
  std::uint64_t frames_over_cap() const { return over_cap_; }
  std::uint64_t regions_reused() const { return regions_reused_; }
  std::uint64_t level_changes() const { return ctl_.level_changes(); }
  const LevelController& controller() const { return ctl_; }
  const PathEstimator& estimator() const { return est_; }
  const FeedbackGate& feedback_gate() const { return gate_; }

 private:
  bool reusable(std::size_t r, std::uint64_t frame_id, int level, std::uint64_t map_version, const GazeRay& ray,
                double d0_m, const CellVersions* cells) const;

  Profile profile_;
  RateSettings settings_;
  PathEstimator est_;
  LevelController ctl_;
  FeedbackGate gate_;
  std::vector<RegionAnchor> anchors_;
  struct Sent {
    std::int64_t t_ns;
    std::uint64_t bytes;
  };
  std::deque<Sent> window_;
  std::uint64_t window_bytes_ = 0, over_cap_ = 0, regions_reused_ = 0;
  // capacity probe
  CapacityProbeConfig probe_cfg_;
  std::optional<ProbeDue> in_flight_;
  std::int64_t in_flight_ns_ = 0;
  std::optional<std::int64_t> last_probe_ns_;
  double probe_interval_s_;
  double probe_Bps_ = 0;
  std::uint64_t next_probe_id_ = 0, probes_sent_ = 0, probe_reports_ = 0, probe_refused_ = 0, probes_lost_ = 0;
};

}  // namespace fovea::rate
