#include "fovea/server/oneshot.hpp"

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/server/frame_pipeline.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server {

namespace fs = std::filesystem;

namespace {

void write_file(const fs::path& path, const std::vector<std::uint8_t>& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error(path.string() + ": cannot write");
}

}  // namespace

OnceSummary run_once(const OnceOptions& o) {
  // Validate everything before touching the output directory.
  Profile profile = load_profile(o.profile_path);
  if (o.codec_override) profile.codec = *o.codec_override;
  const std::shared_ptr<const codec::Codec> codec = codec::make_codec(profile.codec, o.codec_override ? o.codec_origin : o.profile_path);
  if (!(o.gaze.norm() > 0) || !o.gaze.allFinite()) throw_input_error("--gaze", "gaze direction must be a non-zero finite vector");
  if (!o.eye_m.allFinite()) throw_input_error("--eye", "eye position must be finite");
  const Cloud map = load_cloud(o.map_path);
  if (map.empty()) throw_input_error(o.map_path, "map has no valid points");

  const GazeRay ray{o.eye_m, o.gaze.normalized()};
  // The streaming server's per-frame pipeline. The gaze hit is needed only when the fovea cone is
  // empty (d0 fallback, Eq. 10): the ray caster is built lazily.
  const LoadedProfile lp{profile, codec};
  FrameRequest rq;
  rq.map = map;
  rq.ray = ray;
  rq.profile = &lp;
  rq.cast_policy = RayCast::when_fovea_empty;
  rq.cast = [&](const GazeRay& r) {
    GazeRaycaster caster;
    caster.build_facing(map, r.eye, o.gaze_hit_radius_m);
    return caster.cast(r.eye, r.direction);
  };
  LodMap lod;
  if (o.sampling == "lod") {
    lod.build(map);
    rq.lod = &lod;
  } else if (o.sampling != "exact") {
    throw_input_error("pipeline.sampling", "'" + o.sampling + "' is not one of exact, lod");
  }
  std::optional<WorkerPool> encoders;
  if (o.encode_threads > 0) encoders.emplace(o.encode_threads);
  // The daemon's bytes: its regions with parts (lod) from a cache of this one frame's.
  FramePipeline pipeline(encoders ? encoders->executor() : ParallelFor{},
                         o.part_cache_mb ? std::make_shared<PartCache>(std::size_t{o.part_cache_mb} << 20, o.part_min_points) : nullptr);
  const PipelineFrame& result = pipeline.run(rq);
  const FoveatedFrame& frame = *result.foveated;
  const std::optional<GazeHit>& hit = result.hit;
  const double encoding_ms = result.encoding_ms;

  const fs::path dir(o.dump_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw_input_error(o.dump_dir, "cannot create output directory: " + ec.message());
  // Nothing stale may pass for part of this result: the old stats.json and region files go first.
  fs::remove(dir / "stats.json", ec);
  for (int k = 0; k < 16; ++k)
    for (const char* ext : {".bin", ".pcd"}) fs::remove(dir / ("region_" + std::to_string(k) + ext), ec);
  fs::remove(dir / "all.pcd", ec);

  OnceSummary sum;
  sum.points_in = frame.points_in;
  sum.points_out = frame.points_out();
  sum.d0_m = frame.d0.d0_m;
  nlohmann::json regions = nlohmann::json::array();
  Cloud all;
  for (std::size_t k = 0; k < frame.regions.size(); ++k) {
    const FoveatedRegion& r = frame.regions[k];
    const std::vector<std::uint8_t>& encoded = *result.regions[k].payload;
    write_file(dir / ("region_" + std::to_string(k) + ".bin"), encoded);
    sum.bytes += encoded.size();
    regions.push_back({{"index", k},
                       {"name", r.spec->name},
                       {"eccentricity_deg", {r.spec->inner_deg, r.spec->outer_deg}},
                       {"sampled", r.spec->sampled},
                       {"voxel_size_m", r.voxel_size_m},
                       {"points_in", r.points_in},
                       {"points_out", r.points.size()},
                       {"bytes", encoded.size()},
                       {"codec", codec::to_string(codec->id())},
                       {"codec_settings", codec->settings()},
                       {"parts", result.regions[k].parts},
                       {"encode_ms", result.regions[k].encode_ms}});
    if (o.dump_pcd) {
      codec::DecodeResult dec = codec::decode(encoded);
      if (!dec.ok) throw std::runtime_error("region " + std::to_string(k) + " does not decode: " + dec.error);
      save_pcd((dir / ("region_" + std::to_string(k) + ".pcd")).string(), dec.points);
      all.insert(all.end(), dec.points.begin(), dec.points.end());
    }
  }
  if (o.dump_pcd) save_pcd((dir / "all.pcd").string(), all);

  nlohmann::json stats = {
      {"profile", profile.name},
      {"map", o.map_path},
      {"eye_m", {o.eye_m.x(), o.eye_m.y(), o.eye_m.z()}},
      {"gaze", {ray.direction.x(), ray.direction.y(), ray.direction.z()}},
      {"acuity", {{"slope_deg_per_deg", profile.acuity.slope_deg_per_deg}, {"mar0_arcmin", profile.acuity.mar0_arcmin}}},
      {"points_in", sum.points_in},
      {"points_out", sum.points_out},
      {"bytes", sum.bytes},
      {"d0_m", sum.d0_m},
      {"d0_source", to_string(frame.d0.source)},
      {"sampling", o.sampling},
      {"timings_ms", {{"partition", frame.partition_ms}, {"sampling", frame.sampling_ms}, {"encoding", encoding_ms}}},
      {"regions", regions}};
  if (hit) stats["gaze_hit_m"] = {hit->point.x(), hit->point.y(), hit->point.z()};
  std::ofstream out(dir / "stats.json.tmp");
  out << stats.dump(2) << "\n";
  out.close();
  if (!out) throw std::runtime_error((dir / "stats.json").string() + ": cannot write");
  fs::rename(dir / "stats.json.tmp", dir / "stats.json");
  return sum;
}

}  // namespace fovea::server
