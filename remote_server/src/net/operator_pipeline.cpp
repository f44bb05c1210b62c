// The pipeline thread of one operator (operator_pipeline.hpp).
#include "operator_pipeline.hpp"

#include <chrono>
#include <thread>

#include "fovea/common/frames.hpp"
#include "fovea/common/clock.hpp"

namespace fovea::server::net {

OperatorPipeline::OperatorPipeline(double frame_rate_hz, const MapSource& map, const ProfileRegistry& profiles,
                                   ParallelFor encoders)
    : frame_rate_hz_(frame_rate_hz), map_(map), profiles_(profiles), pipeline_(std::move(encoders)) {}

const LoadedProfile* OperatorPipeline::profile_for_frame(Operator&, const ProfileSet& profiles,
                                                         const std::string& requested) {
  const auto it = profiles.find(requested);
  return it == profiles.end() ? nullptr : it->second.get();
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
    const LoadedProfile* lp = profile_for_frame(op, *profiles, requested);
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
