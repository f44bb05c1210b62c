#pragma once
// The per-operator, per-frame choice of a quality level (issue 18): the lowest level whose whole
// frames fit the path estimate, with hysteresis. Degrades at once when the expected rate exceeds
// down_headroom·estimate; improves only after the better level has fitted within up_headroom·estimate
// for up_hold_s without a break, so that the level does not oscillate around the link rate.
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
};

class LevelController {
 public:
  LevelController(const Profile& profile, ControllerConfig cfg = {});

  /// The level for the next frame, given the path estimate at now_ns.
  int decide(std::int64_t now_ns, double estimate_Bps);
  /// The bytes each region of a frame sent at `level` took (0 for a region not due this frame,
  /// which the model then does not learn from).
  void observe(int level, std::span<const std::uint64_t> region_bytes, std::span<const bool> region_sent);

  int level() const { return level_; }
  /// Expected bytes per second at `level` (frames at cfg.fps, outer regions at their period).
  double expected_Bps(int level) const;
  std::uint64_t level_changes() const { return changes_; }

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
};

}  // namespace fovea::rate
