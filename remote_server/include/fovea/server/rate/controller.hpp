#pragma once
// The per-operator, per-frame choice of a quality level (issue 18): the lowest level whose whole
// frames fit the path estimate, with hysteresis. Degrades at once when the expected rate exceeds
// down_headroom·estimate; improves only after the better level has fitted within up_headroom·estimate
// for up_hold_s without a break, so that the level does not oscillate around the link rate.
// An app-limited path shows no more than is sent, so an estimate of it is only a lower bound: while
// the path is quiet (RTT at its minimum, whole frames), the controller also probes upwards, one
// level every probe_interval_s, and holds the level a probe proved (whatever the estimate) until
// the path stops being quiet; then that floor is dropped. A probe that ends the quiet goes back at
// once, and neither that level nor any better one is probed again for probe_backoff_s, doubled at
// each failure in a row (hysteresis on a steady link).
// Owns: the frame cost model (bytes each region costs at each level, learnt from the frames sent,
// seeded by the levels' measured byte shares) and the level state. Time injected (ns). Pure; one
// per operator.
#include <cstdint>
#include <span>
#include <vector>

#include "fovea/common/foveation.hpp"
#include "fovea/server/rate/quality.hpp"

namespace fovea::rate {

struct ControllerConfig {
  double fps = 30;              ///< the server's frame rate
  double down_headroom = 0.85;  ///< degrade when the level's bytes/s exceed this share of the estimate
  double up_headroom = 0.70;    ///< improve when the better level's bytes/s fit in this share
  double up_hold_s = 0.5;       ///< ... for this long without a break
  double cost_smoothing = 0.2;  ///< EWMA weight of a new frame's bytes in the cost model
  int max_level = -1;           ///< highest level allowed; -1: the table's last
  double probe_interval_s = 0.25;     ///< quiet this long at a level (and since the last change): probe the next better one
  double probe_backoff_s = 2.0;      ///< a level whose probe failed is not probed again for this long ...
  double probe_backoff_max_s = 16.0; ///< ... doubled at each failure in a row, up to this
  /// A probe holds once the frames sent at its level carried this share of its expected rate (0:
  /// once quiet for probe_interval_s). Off: on the real link, with fixations' frames mostly reused,
  /// 0.7 held a probe open for seconds and the recovery after 10 -> 100 Mbit/s took 4.5 s.
  double probe_load_share = 0;
  double probe_reset_rise = 1.3;     ///< the estimate rose this far over its value at the last failure: the path changed, forget the backoffs
  bool step_probe = true;            ///< probe upwards one level at a time while quiet (stream.rate_probe)
};

class LevelController {
 public:
  LevelController(const Profile& profile, ControllerConfig cfg = {});

  /// The level for the next frame, given the path estimate at now_ns. `quiet`: the path shows no
  /// queue (RTT at its minimum, no drops, whole frames reported), which allows the probe upwards;
  /// false never probes.
  int decide(std::int64_t now_ns, double estimate_Bps, bool quiet = false);
  /// The bytes each region of a frame sent at `level` took (0 for a region not due this frame,
  /// which the model then does not learn from).
  void observe(int level, std::span<const std::uint64_t> region_bytes, std::span<const bool> region_sent);
  /// A measured capacity of the path (the capacity probe's timed padding train) at now_ns: jumps at
  /// once to the best level whose expected rate fits within up_headroom of it and is out of its
  /// backoff. The jump is a probe: held as a floor while the path stays quiet, and if the quiet
  /// ends within probe_interval_s, back at once with the backoff of a failed probe. True if it jumped.
  bool on_capacity(std::int64_t now_ns, double capacity_Bps);
  /// Whether a better level than the current one may be tried now (not level 0, costs learnt, the
  /// next better level out of its backoff).
  bool could_improve(std::int64_t now_ns) const;
  std::uint64_t capacity_jumps() const { return jumps_; }

  int level() const { return level_; }
  /// Expected bytes per second at `level` (frames at cfg.fps, outer regions at their period).
  double expected_Bps(int level) const;
  std::uint64_t level_changes() const { return changes_; }
  std::uint64_t probes() const { return probes_; }
  std::uint64_t probes_failed() const { return probes_failed_; }
  /// The level a probe proved, held while the path stays quiet whatever the estimate; -1: none.
  int probe_floor_level() const { return floor_level_ > max_level_ ? -1 : floor_level_; }

 private:
  Profile profile_;
  ControllerConfig cfg_;
  int level_ = 0;
  int max_level_;
  std::vector<double> level0_bytes_;  ///< per region: bytes a frame at level 0, learnt
  bool learnt_ = false;
  std::int64_t up_since_ns_ = -1;
  int up_candidate_ = -1;
  std::uint64_t changes_ = 0;
  // probing
  void probe(std::int64_t now_ns, double estimate_Bps, bool quiet);
  int floor_level_, floor_before_probe_;  ///< the level a probe proved; above max_level_: none
  int probe_from_ = -1;                 ///< the level a probe in progress started from; -1: none
  std::int64_t probe_since_ns_ = 0, quiet_since_ns_ = -1, last_change_ns_ = 0, floor_hold_until_ns_ = 0;
  std::vector<std::int64_t> backoff_until_ns_;  ///< per level: not probed before
  std::vector<double> backoff_s_;               ///< per level: the next failure's backoff
  double estimate_at_failure_ = 0, estimate_at_probe_ = 0;
  double probe_sent_bytes_ = 0;  ///< bytes of the frames observed since probe_since_ns_ (the probe's test interval)
  std::uint64_t probes_ = 0, probes_failed_ = 0, jumps_ = 0;
  void start_probe(std::int64_t now_ns, double estimate_Bps, int level);
};

}  // namespace fovea::rate
