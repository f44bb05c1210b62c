// The pipeline thread of one operator (operator_pipeline.hpp).
#include "operator_pipeline.hpp"

#include <chrono>
#include <thread>

#include <spdlog/spdlog.h>

#include "fovea/common/frames.hpp"
#include "fovea/common/clock.hpp"
#include "fovea/server/rate/reuse.hpp"

namespace fovea::server::net {

OperatorPipeline::OperatorPipeline(double frame_rate_hz, const MapSource& map, const ProfileRegistry& profiles,
                                   ParallelFor encoders, std::optional<rate::RateSettings> rate,
                                   std::shared_ptr<PartCache> parts)
    : frame_rate_hz_(frame_rate_hz), rate_(rate), map_(map), profiles_(profiles),
      pipeline_(std::move(encoders), std::move(parts)) {}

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
    level_set_.emplace(set);
    held_.clear();
    std::lock_guard lk(op.rate_mutex);
    op.rate = std::make_unique<rate::OperatorRate>(base->profile, *rate_);
    op.rate_fresh = true;
  }
  {
    std::lock_guard lk(op.rate_mutex);
    const int before = op.rate->quality_level();
    level_ = op.rate->choose_level(now_ns);
    if (level_ != before)
      spdlog::debug("operator {}: level {} -> {} (estimate {:.2f} MB/s, probe floor level {}, quiet {}, queue {} B, probes {}/{} failed)",
                    op.name, before, level_, op.rate->estimate_MBps(), op.rate->controller().probe_floor_level(),
                    op.rate->estimator().quiet(), op.rate->estimator().queue_backlog_bytes(), op.rate->controller().probes(),
                    op.rate->controller().probes_failed());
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
    rq.map_sum = snap->points_sum ? &*snap->points_sum : nullptr;
    rq.lod = snap->lod.get();  // set when pipeline.sampling is lod (static and live maps)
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
    const std::size_t n = lp->profile.regions.size();
    const auto now = steady_now_ns();
    // Region reuse (rate control): from which region on the operator's copies stand for this frame.
    std::size_t k = n;
    std::vector<rate::RegionAnchor> anchors;
    double estimate_MBps = 0;
    if (rate_) {
      bool possible;
      {
        std::lock_guard lk(op.rate_mutex);
        possible = op.rate->reuse_possible(rq.frame_id, level_, snap->version, rq.ray, snap->cells.get());
        if (possible) anchors.assign(op.rate->anchors().begin(), op.rate->anchors().end());
        estimate_MBps = op.rate->estimate_MBps();
      }
      if (possible) {
        // d0 as the frame would find it, only when a copy may stand: from the lod map's nodes (the
        // selection's own first pass), else one pass over the map.
        const double d0 = rq.lod ? LodSelector::d0(*rq.lod, rq.ray).d0_m : rate::frame_d0_m(snap->points, rq.ray, nullptr, rq.map_sum);
        std::lock_guard lk(op.rate_mutex);
        k = op.rate->plan_reuse(rq.frame_id, level_, snap->version, rq.ray, d0, snap->cells.get());
      }
    }
    const PipelineFrame* f = nullptr;
    if (k > 0) {
      if (k < n) {
        // Rebuild regions 0..k−1 from exactly the points the kept regions leave inside (no gap, no
        // double density where a fresh region meets a kept one): the lod selection keeps to the
        // reused regions' inner cones around their anchors, the exact path takes those points.
        if (rq.lod) {
          rate::reuse_keep_cones(lp->profile, anchors, k, keep_cones_);
          rq.keep = keep_cones_;
        } else {
          rate::reuse_keep_inner(snap->points, lp->profile, anchors, k, keep_);
          rq.map = keep_;
          rq.map_sum = nullptr;  // the kept points, not the map
        }
        truncated_ = LoadedProfile{level_set_->truncated(level_, k), lp->codec};
        rq.profile = &truncated_;
        rq.region_count = n;
      }
      f = &pipeline_.run(rq);
    }

    protocol::FrameManifest m;
    if (f) {
      m = f->manifest;
      m.profile = lp->profile.name;
      if (k < n) m.regions.back().outer_deg = static_cast<float>(lp->profile.regions[k - 1].outer_deg);
    } else {
      m.frame_id = rq.frame_id;
      m.capture_time_ns = rq.capture_time_ns;
      m.gaze_sequence = rq.gaze_sequence;
      m.profile = lp->profile.name;
      m.d0_m = static_cast<float>(anchors.empty() ? 0.0 : anchors.front().d0_m);
      const Eigen::Quaterniond q(rq.camera.linear());
      m.camera = {rq.capture_time_ns,
                  {rq.camera.translation().x(), rq.camera.translation().y(), rq.camera.translation().z()},
                  {q.x(), q.y(), q.z(), q.w()}};
    }
    held_.resize(n);
    for (std::size_t r = 0; r < k; ++r) held_[r] = m.regions[r];
    for (std::size_t r = k; r < n; ++r) {
      protocol::RegionSummary s = held_[r];
      s.bytes = 0;
      s.unchanged_since = anchors[r].frame_id;
      m.regions.push_back(s);
    }
    if (rate_) {
      m.quality_level = static_cast<std::uint8_t>(level_);
      m.rate_estimate_MBps = static_cast<float>(estimate_MBps);
    }

    std::vector<std::shared_ptr<const OutChunk>> chunks;
    std::vector<std::uint64_t> region_bytes(n, 0);
    std::uint64_t total = 0;
    std::size_t points = 0;
    for (std::size_t r = 0; r < k; ++r) {
      const EncodedRegion& e = f->regions[r];
      auto c = std::make_shared<OutChunk>();
      c->prefix = protocol::encode_region_chunk_prefix(e.header, *e.payload);
      c->data = e.payload;
      c->frame_id = rq.frame_id;
      region_bytes[r] = e.payload->size();
      total += c->prefix.size() + e.payload->size();
      chunks.push_back(std::move(c));
    }
    for (std::size_t r = k; r < n; ++r) {
      auto c = std::make_shared<OutChunk>();
      c->prefix = protocol::encode(protocol::RegionUnchanged{rq.frame_id, static_cast<std::uint8_t>(r),
                                                             static_cast<std::uint8_t>(n), rq.capture_time_ns,
                                                             system_now_ns(), rq.gaze_sequence, anchors[r].frame_id});
      c->frame_id = rq.frame_id;
      c->unchanged_since = anchors[r].frame_id;
      total += c->prefix.size();
      chunks.push_back(std::move(c));
    }
    for (const auto& s : m.regions) points += s.points;
    if (rate_) {
      std::lock_guard lk(op.rate_mutex);
      // The cap holds whatever the estimate: a frame that would exceed it is not sent.
      if (!op.rate->admit_frame(now, total)) {
        ++op.frames_over_cap;
        continue;
      }
      op.rate->on_frame_built(rq.frame_id, level_, snap->version, rq.ray, f ? f->foveated->d0.d0_m : 0.0, k,
                              region_bytes);
    }
    op.frames++;
    op.points_out = points;
    {
      std::lock_guard lk(op.stage_mutex);
      op.stages.read_ms += snap->read_ms;
      op.stages.fusion_ms += snap->fusion_ms;
      op.stages.ray_cast_ms += f ? f->ray_cast_ms : 0.0;
      op.stages.encoding_ms += f ? f->encoding_ms : 0.0;
      op.stages.frames++;
    }
    ++op.frames_in_flight;
    deliver(std::move(chunks), std::make_shared<const std::vector<std::uint8_t>>(protocol::encode(m)));
  }
}

}  // namespace fovea::server::net
