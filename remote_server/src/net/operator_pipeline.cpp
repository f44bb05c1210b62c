// The pipeline thread of one operator (operator_pipeline.hpp).
#include "operator_pipeline.hpp"

#include <chrono>
#include <thread>

#include "fovea/common/frames.hpp"
#include "fovea/common/clock.hpp"

namespace fovea::server::net {

OperatorPipeline::OperatorPipeline(double frame_rate_hz, const MapSource& map, const ProfileRegistry& profiles,
                                   ParallelFor encoders, std::optional<rate::RateSettings> rate)
    : frame_rate_hz_(frame_rate_hz), rate_(rate), map_(map), profiles_(profiles), pipeline_(std::move(encoders)) {}

const LoadedProfile* OperatorPipeline::profile_for_frame(Operator& op, const ProfileSet& profiles,
                                                         const std::string& requested, std::int64_t now_ns) {
  level_ = 0;
  const auto it = profiles.find(requested);
  if (it == profiles.end()) return nullptr;
  const LoadedProfile* base = it->second.get();
  if (!rate_) return base;
  if (base != levels_of_) {
    // A new profile for this operator: its levels, and a rate state that learns its costs afresh.
    const rate::LevelSet set(base->profile, "profile " + base->profile.name);
    levels_.clear();
    for (int l = 0; l <= set.max_level(); ++l)
      levels_.push_back(l == 0 ? *base : LoadedProfile{set.profile(l), set.codec(l)});
    levels_of_ = base;
    std::lock_guard lk(op.rate_mutex);
    op.rate = std::make_unique<rate::OperatorRate>(base->profile, *rate_);
    op.rate_fresh = true;
  }
  {
    std::lock_guard lk(op.rate_mutex);
    level_ = op.rate->choose_level(now_ns);
  }
  return &levels_[static_cast<std::size_t>(level_)];
}

void OperatorPipeline::run(Operator& op, const Deliver& deliver) {
  using clock = std::chrono::steady_clock;
  const auto period = std::chrono::nanoseconds(static_cast<std::int64_t>(1e9 / frame_rate_hz_));
  std::uint64_t frame_id = 0;
  auto next = clock::now();
  while (!op.stop) {
    std::this_thread::sleep_until(next);
    next += period;
    if (next < clock::now()) next = clock::now();  // never try to catch up: that is growing lag
    std::optional<protocol::GazeSample> gaze;
    std::string requested;
    {
      std::lock_guard lk(op.mutex);
      gaze = op.gaze;
      requested = op.profile;
    }
    if (!gaze) continue;  // nothing to foveate around yet
    const auto profiles = profiles_.current();  // held for the frame: a reload does not pull it away
    const LoadedProfile* lp = profile_for_frame(op, *profiles, requested, steady_now_ns());
    if (!lp) continue;
    const auto snap = map_.latest();
    if (!snap) continue;
    if (op.frames_in_flight.load() >= Operator::kMaxFramesInFlight) {
      ++op.frames_skipped;
      continue;
    }

    FrameRequest rq;
    rq.map = snap->points;
    // Eq. 5: head position and gaze from Unreal's frame into the map frame O.
    rq.ray = GazeRay{frames::point_O_from_U({gaze->head_position_cm[0], gaze->head_position_cm[1], gaze->head_position_cm[2]}),
                     frames::dir_O_from_U({gaze->gaze_direction[0], gaze->gaze_direction[1], gaze->gaze_direction[2]})};
    rq.profile = lp;
    if (snap->raycaster)
      rq.cast = [caster = snap->raycaster.get()](const GazeRay& r) { return caster->cast(r.eye, r.direction); };
    rq.cast_policy = RayCast::always;
    rq.frame_id = ++frame_id;
    rq.capture_time_ns = snap->capture_time_ns ? snap->capture_time_ns : system_now_ns();
    rq.gaze_sequence = gaze->sequence;
    rq.camera = snap->camera;
    const PipelineFrame& f = pipeline_.run(rq);

    if (rate_) {
      std::vector<std::uint64_t> region_bytes;
      std::uint64_t total = 0;
      for (const EncodedRegion& e : f.regions) {
        region_bytes.push_back(e.payload->size());
        total += e.payload->size();
      }
      std::lock_guard lk(op.rate_mutex);
      // The cap holds whatever the estimate: a frame that would exceed it is not sent.
      if (!op.rate->admit_frame(steady_now_ns(), total)) {
        ++op.frames_over_cap;
        continue;
      }
      op.rate->on_frame_built(rq.frame_id, level_, snap->version, rq.ray, f.foveated->d0.d0_m, f.regions.size(),
                              region_bytes);
    }

    std::vector<std::shared_ptr<const OutChunk>> chunks;
    std::size_t points = 0;
    for (const EncodedRegion& e : f.regions) {
      auto c = std::make_shared<OutChunk>();
      c->prefix = protocol::encode_region_chunk_prefix(e.header, *e.payload);
      c->data = e.payload;
      points += e.header.point_count;
      chunks.push_back(std::move(c));
    }
    op.frames++;
    op.points_out = points;
    {
      std::lock_guard lk(op.stage_mutex);
      op.stages.read_ms += snap->read_ms;
      op.stages.fusion_ms += snap->fusion_ms;
      op.stages.ray_cast_ms += f.ray_cast_ms;
      op.stages.frames++;
    }
    ++op.frames_in_flight;
    deliver(std::move(chunks), std::make_shared<const std::vector<std::uint8_t>>(protocol::encode(f.manifest)));
  }
}

}  // namespace fovea::server::net
