#pragma once
// Quality levels within a profile, for rate control (issue 18). Level 0 is the profile exactly;
// each higher level sends fewer bytes per second by (a) a voxel multiplier over the Eq. 12 size of
// the sampled regions, (b) fewer colour bits in the sampled regions and (c) a lower update rate of
// the outer regions (inner eccentricity >= kOuterFromDeg). Unsampled regions (the fovea) are never
// changed and are sent every frame.
// Owns: the level table and how a level rewrites a profile. Pure; thread-safe.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "fovea/common/foveation.hpp"

namespace fovea::rate {

struct QualityLevel {
  double voxel_scale = 1.0;    ///< multiplier over the profile's voxel size of every sampled region
  int sampled_color_bits = 0;  ///< colour bits a channel of sampled regions; 0: the profile's own
  int outer_period = 1;        ///< outer regions are rebuilt every outer_period-th frame
  /// Measured share of a sampled region's bytes this level keeps (office1, F2/F3, bench_rate_levels;
  /// docs/RATE.md): what the controller predicts before it has observed the level.
  double sampled_bytes_share = 1.0;
};

/// Regions whose inner eccentricity is at least this (the near peripheral and beyond) follow
/// QualityLevel::outer_period.
inline constexpr double kOuterFromDeg = 18.0;

/// The level table, level 0 first (docs/RATE.md has the measured bytes per frame of each).
std::span<const QualityLevel> quality_levels();
inline int max_quality_level() { return static_cast<int>(quality_levels().size()) - 1; }

/// The profile at a level: level 0 returns `profile` unchanged (byte-identical output). Higher
/// levels scale each sampled region's voxel through its voxel eccentricity (MAR(E') = s·MAR(E),
/// so Eq. 12 gives s times the voxel) and lower the codec's `sampled_color_bits` when the codec is
/// `fovea`. Throws std::invalid_argument for a level outside the table, or a scale > 1 on a profile
/// whose acuity slope is 0 (no eccentricity gives a coarser MAR).
Profile level_profile(const Profile& profile, int level);

/// Whether region `region` is rebuilt at frame `frame_id` at `level`: outer regions every
/// outer_period-th frame, all on the same frames (between them the operator keeps its copy, as a
/// reused suffix of regions: reuse.hpp), every other region every frame.
bool region_due(const Profile& profile, std::size_t region, int level, std::uint64_t frame_id);

}  // namespace fovea::rate

namespace fovea::codec {
class Codec;
}

namespace fovea::rate {

/// Every level of one profile ready to run, built once: the level's profile, its codec, and the
/// profile truncated at each region k for a frame whose regions k.. are reused (reuse.hpp).
/// Immutable after construction; thread-safe to read.
class LevelSet {
 public:
  /// Throws what level_profile() and the codec registry throw; `where` names the profile in errors.
  LevelSet(const Profile& profile, const std::string& where);
  const Profile& profile(int level) const { return levels_.at(static_cast<std::size_t>(level)).full; }
  /// Regions 0..k−1 of the level's profile, the last one extended to 180° (k in 1..regions).
  const Profile& truncated(int level, std::size_t k) const { return levels_.at(static_cast<std::size_t>(level)).truncated.at(k - 1); }
  const std::shared_ptr<const codec::Codec>& codec(int level) const { return levels_.at(static_cast<std::size_t>(level)).codec; }
  int max_level() const { return static_cast<int>(levels_.size()) - 1; }

 private:
  struct Level {
    Profile full;
    std::vector<Profile> truncated;
    std::shared_ptr<const codec::Codec> codec;
  };
  std::vector<Level> levels_;
};

}  // namespace fovea::rate
