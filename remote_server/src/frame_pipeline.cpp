// The per-frame pipeline (frame_pipeline.hpp): ray cast → sample → encode in parallel → package.
#include "fovea/server/frame_pipeline.hpp"

#include <atomic>
#include <chrono>
#include <span>
#include <stdexcept>
#include <string>

#include "fovea/common/clock.hpp"

namespace fovea::server {

namespace {

using clock_type = std::chrono::steady_clock;

double ms_since(clock_type::time_point t0) {
  return std::chrono::duration<double, std::milli>(clock_type::now() - t0).count();
}

/// Whether `r`'s parts are runs of its points in order, disjoint and inside it (LodSelector reports
/// them so; anything else is encoded whole rather than split wrongly).
bool parts_in_order(const FoveatedRegion& r) {
  std::size_t at = 0;
  for (const RegionPart& p : r.parts) {
    if (p.count == 0 || p.offset < at || std::size_t{p.offset} + p.count > r.points.size()) return false;
    at = std::size_t{p.offset} + p.count;
  }
  return true;
}

/// A region as its parts' envelopes (cached, or encoded and cached) and one envelope of its other
/// points (`own`: scratch memory), joined by codec::encode_parts. The missing parts and the own
/// points are encoded as tasks of ctx.parallel: one operator's rebuilt fovea keeps both cores, as
/// the codec's own chunks would for the region encoded whole.
std::vector<std::uint8_t> encode_in_parts(PartCache& cache, const codec::Codec& codec, const std::string& identity,
                                          std::uint64_t layout, const FoveatedRegion& r, const codec::EncodeContext& ctx,
                                          Cloud& own, EncodedRegion& e) {
  const std::size_t n = r.parts.size();
  std::vector<PartCache::Bytes> pieces(n + 1);
  std::vector<std::size_t> missing;
  own.clear();
  const std::span<const Point> points(r.points);
  std::size_t at = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const RegionPart& p = r.parts[i];
    own.insert(own.end(), points.begin() + static_cast<std::ptrdiff_t>(at), points.begin() + p.offset);
    pieces[i] = cache.find({layout, p.slot, p.count, identity});
    if (pieces[i]) ++e.parts_cached;
    else missing.push_back(i);
    at = std::size_t{p.offset} + p.count;
  }
  own.insert(own.end(), points.begin() + static_cast<std::ptrdiff_t>(at), points.end());
  codec::EncodeContext cached = ctx;
  cached.reused = true;  // sent in many frames and to many operators: more time for fewer bytes
  cached.parallel = serial_for();  // a part is one task of its own
  const std::size_t tasks = missing.size() + (own.empty() ? 0 : 1);
  or_shared_pool(ctx.parallel)(tasks, [&](std::size_t j) {
    if (j == missing.size()) {
      pieces[n] = std::make_shared<const std::vector<std::uint8_t>>(codec::encode(codec, own, ctx));
      return;
    }
    const RegionPart& p = r.parts[missing[j]];
    pieces[missing[j]] = cache.insert({layout, p.slot, p.count, identity},
                                      std::make_shared<const std::vector<std::uint8_t>>(
                                          codec::encode(codec, points.subspan(p.offset, p.count), cached)));
  });
  std::vector<std::span<const std::uint8_t>> envelopes;
  envelopes.reserve(n + 1);
  for (const auto& b : pieces)
    if (b) envelopes.emplace_back(*b);
  e.parts = static_cast<std::uint32_t>(n);
  return codec::encode_parts(envelopes);
}

/// The selection reports parts only for a pipeline that sends them, from nodes of the cache's size.
LodSelectConfig selection_config(const PartCache* parts) {
  LodSelectConfig c;
  c.part_min_points = parts ? parts->min_points() : 0;
  return c;
}

}  // namespace

FramePipeline::FramePipeline(ParallelFor encoders, std::shared_ptr<PartCache> parts)
    : encoders_(std::move(encoders)), parts_(std::move(parts)), selector_(selection_config(parts_.get())) {
  selector_.set_parallel(or_shared_pool(encoders_));  // the lod selection's chunks on the encoders' executor
}

const FoveatedFrame& FramePipeline::sample(std::span<const Point> map, const LodMap* lod, const GazeRay& ray,
                                           const Profile& profile, const Eigen::Vector3d* gaze_hit,
                                           std::span<const KeepCone> keep, const Eigen::Vector3d* map_sum) {
  if (lod) return selector_.run(*lod, ray, profile, gaze_hit, keep);
  if (!keep.empty()) throw std::invalid_argument("FramePipeline::sample: keep cones need the lod map (the exact path takes the kept points as its map)");
  return foveator_.run(map, ray, profile, gaze_hit, map_sum);
}

const PipelineFrame& FramePipeline::run(const FrameRequest& rq) {
  if (!rq.profile || !rq.profile->codec) throw std::invalid_argument("FramePipeline::run: no profile");
  const Profile& profile = rq.profile->profile;
  frame_.hit.reset();
  frame_.ray_cast_ms = 0;

  // Ray cast: the hit is d0's fallback when the fovea cone is empty (Eq. 10) and the stream's
  // reported gaze point. Cast first, or only when the sampling found the fovea empty.
  const FoveatedFrame* f = nullptr;
  if (rq.cast && rq.cast_policy == RayCast::always) {
    const auto t = clock_type::now();
    frame_.hit = rq.cast(rq.ray);
    frame_.ray_cast_ms = ms_since(t);
  }
  f = &sample(rq.map, rq.lod, rq.ray, profile, frame_.hit ? &frame_.hit->point : nullptr, rq.keep, rq.map_sum);
  if (rq.cast && rq.cast_policy == RayCast::when_fovea_empty && f->d0.source != D0Source::fovea_centroid) {
    const auto t = clock_type::now();
    frame_.hit = rq.cast(rq.ray);
    frame_.ray_cast_ms = ms_since(t);
    if (frame_.hit) f = &sample(rq.map, rq.lod, rq.ray, profile, &frame_.hit->point, rq.keep, rq.map_sum);
  }
  frame_.foveated = f;
  encode(*rq.profile, *f);
  package(rq, *f);
  return frame_;
}

void FramePipeline::encode(const LoadedProfile& lp, const FoveatedFrame& f) {
  const auto t_enc = clock_type::now();
  const std::size_t n = f.regions.size();
  frame_.regions.assign(n, {});
  // One task per region; the codec's own loops run on the same executor (EncodeContext::parallel).
  // While another pipeline is encoding too (several operators), the frame is encoded on this
  // thread alone: the other pipelines keep the cores busy, and tasks handed to the pool would only
  // add wake-ups and task switches. The bytes are the same either way (the codec's output does
  // not depend on its executor).
  struct Encoding {
    static std::atomic<int>& count() {
      static std::atomic<int> c{0};
      return c;
    }
    const bool alone = count().fetch_add(1, std::memory_order_relaxed) == 0;
    ~Encoding() { count().fetch_sub(1, std::memory_order_relaxed); }
  } encoding;
  static const ParallelFor inline_for = serial_for();
  const ParallelFor& parallel = encoding.alone ? or_shared_pool(encoders_) : inline_for;
  // Parts: only where pieces coded apart decode to the points coded together.
  const bool split = parts_ && f.layout_id != 0 && lp.codec->preserves_count();
  const std::string identity = split ? PartCache::codec_identity(*lp.codec) : std::string();
  if (own_.size() < n) own_.resize(n);
  parallel(n, [&](std::size_t k) {
    const auto t0 = clock_type::now();
    const FoveatedRegion& r = f.regions[k];
    EncodedRegion& e = frame_.regions[k];
    codec::EncodeContext ctx{r.voxel_size_m};
    ctx.parallel = parallel;
    if (split && r.voxel_size_m == 0 && !r.parts.empty() && parts_in_order(r)) {
      e.payload = std::make_shared<const std::vector<std::uint8_t>>(
          encode_in_parts(*parts_, *lp.codec, identity, f.layout_id, r, ctx, own_[k], e));
      e.codec = codec::CodecId::parts;
    } else {
      e.payload = std::make_shared<const std::vector<std::uint8_t>>(codec::encode(*lp.codec, r.points, ctx));
      e.codec = lp.codec->id();
    }
    e.encode_ms = ms_since(t0);
  });
  frame_.encoding_ms = ms_since(t_enc);
}

void FramePipeline::package(const FrameRequest& rq, const FoveatedFrame& f) {
  const LoadedProfile& lp = *rq.profile;
  protocol::FrameManifest& m = frame_.manifest;
  m = {};
  m.frame_id = rq.frame_id;
  m.capture_time_ns = rq.capture_time_ns;
  m.gaze_sequence = rq.gaze_sequence;
  m.profile = lp.profile.name;
  m.d0_m = static_cast<float>(f.d0.d0_m);
  if (frame_.hit)
    m.gaze_hit_m = std::array<float, 3>{float(frame_.hit->point.x()), float(frame_.hit->point.y()), float(frame_.hit->point.z())};
  m.partition_ms = static_cast<float>(f.partition_ms);
  m.sampling_ms = static_cast<float>(f.sampling_ms);
  m.encoding_ms = static_cast<float>(frame_.encoding_ms);
  const Eigen::Quaterniond q(rq.camera.linear());
  m.camera = {rq.capture_time_ns,
              {rq.camera.translation().x(), rq.camera.translation().y(), rq.camera.translation().z()},
              {q.x(), q.y(), q.z(), q.w()}};
  const std::size_t n = f.regions.size();
  for (std::size_t k = 0; k < n; ++k) {
    const FoveatedRegion& reg = f.regions[k];
    EncodedRegion& e = frame_.regions[k];
    protocol::RegionChunk& h = e.header;
    h.frame_id = rq.frame_id;
    h.region_index = static_cast<std::uint8_t>(k);
    h.region_count = static_cast<std::uint8_t>(rq.region_count ? rq.region_count : n);
    h.capture_time_ns = rq.capture_time_ns;
    h.gaze_sequence = rq.gaze_sequence;
    h.codec_id = static_cast<std::uint8_t>(e.codec);
    h.voxel_size_m = static_cast<float>(reg.voxel_size_m);
    h.point_count = static_cast<std::uint32_t>(reg.points.size());
    h.encoded_time_ns = system_now_ns();
    m.regions.push_back({h.point_count, static_cast<std::uint32_t>(e.payload->size()), h.voxel_size_m,
                         static_cast<float>(reg.spec->inner_deg), static_cast<float>(reg.spec->outer_deg)});
  }
}

}  // namespace fovea::server
