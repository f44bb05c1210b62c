#pragma once
// The pipeline thread of one operator: at pipeline.frame_rate_hz, the operator's newest gaze and
// the map's newest snapshot through the FramePipeline, the chunks and the manifest handed to the
// io thread. No Asio: `deliver` is how the frame leaves this thread.
//
// Owns: the frame clock (never catches up: that is growing lag), frame ids, the skip rule (more
// than Operator::kMaxFramesInFlight frames not yet delivered: the frame is skipped and counted,
// not queued), the per-operator per-frame quality decision (profile_for_frame), the stage times.
// Threads: run() on the operator's own thread; reads the Operator under its mutex.
#include <functional>
#include <optional>
#include <memory>
#include <vector>

#include "fovea/server/frame_pipeline.hpp"
#include "fovea/server/map_source.hpp"
#include "operator_registry.hpp"
#include "../profile_registry.hpp"

namespace fovea::server::net {

class OperatorPipeline {
 public:
  /// Called on the pipeline thread with a frame's chunks (index = region) and its encoded manifest.
  using Deliver = std::function<void(std::vector<std::shared_ptr<const OutChunk>> chunks,
                                     std::shared_ptr<const std::vector<std::uint8_t>> manifest)>;

  /// `rate`: rate control settings (stream.rate_control auto), or nullopt for off (every frame at
  /// the requested profile, byte-identical to a server without rate control).
  /// `parts`: the server's cache of encoded map nodes (pipeline.part_cache_mb), shared by every
  /// operator's FramePipeline; null: off.
  OperatorPipeline(double frame_rate_hz, const MapSource& map, const ProfileRegistry& profiles, ParallelFor encoders,
                   std::optional<rate::RateSettings> rate = std::nullopt, std::shared_ptr<PartCache> parts = nullptr);

  /// Computes frames until op.stop. Throws what a stage throws (the caller's error boundary).
  void run(Operator& op, const Deliver& deliver);

 private:
  /// The quality of this operator's next frame: the profile it asked for (ProfileSwitch or the
  /// server's default) at the level rate control chooses (level 0 when off). The one place a
  /// per-operator, per-frame rate decision is made; null skips the frame (a profile removed by a
  /// reload; the next switch fixes it). Sets level_.
  const LoadedProfile* profile_for_frame(Operator& op, const ProfileSet& profiles, const std::string& requested,
                                         std::int64_t now_ns);

  double frame_rate_hz_;
  std::optional<rate::RateSettings> rate_;
  /// Every quality level of the profile in use (rate control): rebuilt when the operator's profile
  /// changes (a switch or a reload gives another LoadedProfile).
  const LoadedProfile* levels_of_ = nullptr;
  std::vector<LoadedProfile> levels_;
  std::optional<rate::LevelSet> level_set_;
  int level_ = 0;
  // Region reuse: the points the rebuilt regions come from (exact path) or the cones that hold
  // them (lod), their truncated profile, and what the operator holds of each region (the
  // manifest's summary of the copy that stands).
  Cloud keep_;
  std::vector<KeepCone> keep_cones_;
  LoadedProfile truncated_;
  std::vector<protocol::RegionSummary> held_;
  const MapSource& map_;
  const ProfileRegistry& profiles_;
  FramePipeline pipeline_;
};

}  // namespace fovea::server::net
