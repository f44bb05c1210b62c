#pragma once
// The per-frame pipeline of one operator, with no sockets and no Asio:
//   gaze ray (map frame O) → ray cast (hit G) → sample (partition Alg. 1 + foveated sampling
//   Eq. 8–13) → encode every region in parallel → region chunks + the frame manifest.
// Used by the streaming server (one FramePipeline per operator, on the operator's pipeline thread)
// and by `--once` (oneshot.cpp): the same map, gaze and profile give byte-identical regions.
//
// Owns: the stage order, the timing of each stage, the chunk headers and the manifest of a frame.
// Does not own: where the map comes from (MapSource), which profile a frame uses (the caller's
// per-frame quality decision: the server's OperatorPipeline::profile_for_frame), where the chunks go.
// Threads: encoding runs on the executor given at construction (the server's encoder pool through
// parallel_for_on; the codec's own loops run on the same executor, so no threads are started per
// call; while another pipeline is encoding, a frame is encoded on the calling thread alone, the
// same bytes). Not thread-safe: one FramePipeline per pipeline thread (it reuses its working memory).
// Extension points: sample() is the one sampling step (exact voxel centroids over the map, or the
// selection from its multi-resolution map, pipeline.sampling); a codec is chosen by the profile
// (codec registry). Parts (docs/LOD.md "Parts"): with a PartCache, an unsampled region's map nodes
// taken whole (FoveatedRegion::parts) are encoded once for every frame and operator that sends them.
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include <Eigen/Geometry>

#include "fovea/common/codec/codec.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/lod_map.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/common/protocol/messages.hpp"
#include "fovea/server/gaze/raycaster.hpp"
#include "fovea/server/part_cache.hpp"

namespace fovea::server {

/// A profile ready to run: the parsed profile and its codec.
struct LoadedProfile {
  Profile profile;
  std::shared_ptr<const codec::Codec> codec;
};

/// When the gaze ray is cast.
enum class RayCast {
  always,            ///< every frame (the stream reports the hit in its manifest)
  when_fovea_empty,  ///< only when d0 needs it (Eq. 10 fallback); --once, whose caster is built lazily
};

/// One frame to compute.
struct FrameRequest {
  std::span<const Point> map;                        ///< map frame O, metres
  /// cloud_position_sum(map) when known (MapSnapshot::points_sum of the map `map` is), else null:
  /// the exact path's d0 fallback then sums `map`. Never set it for other points (the kept ones).
  const Eigen::Vector3d* map_sum = nullptr;
  /// The multi-resolution map of `map` (may be null): when set the sampling step selects from it
  /// (pipeline.sampling: lod), else it runs the exact path over `map`.
  const LodMap* lod = nullptr;
  /// With `lod`: the frame of the points inside every keep cone alone (region reuse rebuilds
  /// regions 0..k−1 from the points the reused regions leave, fovea/server/rate/reuse.hpp). The
  /// exact path takes those points as `map` instead: keep cones without `lod` are refused.
  std::span<const KeepCone> keep;
  GazeRay ray;                                       ///< map frame O
  const LoadedProfile* profile = nullptr;            ///< the quality decided for this frame
  /// Casts the gaze ray (may be empty: no hit). Called at most once per frame.
  std::function<std::optional<GazeHit>(const GazeRay&)> cast;
  RayCast cast_policy = RayCast::always;
  // Stamps of the chunks and the manifest.
  std::uint64_t frame_id = 0;
  std::int64_t capture_time_ns = 0;
  std::uint64_t gaze_sequence = 0;
  Eigen::Isometry3d camera = Eigen::Isometry3d::Identity();  ///< ᴼP of the newest frame in the map
  /// The frame's region count on the wire when `profile` is a truncation (rate control rebuilds
  /// regions 0..k−1 and reuses the rest, fovea/server/rate/reuse.hpp); 0: the profile's own.
  std::size_t region_count = 0;
};

/// One encoded region: its chunk header (without `data`), the payload and its encoding time.
struct EncodedRegion {
  protocol::RegionChunk header;
  std::shared_ptr<const std::vector<std::uint8_t>> payload;
  double encode_ms = 0;
  /// The payload's codec: the profile's, or `parts` (codec::encode_parts) when the region went out
  /// as its map nodes' cached envelopes and one of its own points.
  codec::CodecId codec = codec::CodecId::raw;
  std::uint32_t parts = 0;         ///< map nodes sent as pieces (0: encoded whole)
  std::uint32_t parts_cached = 0;  ///< of them, found in the cache (not encoded for this frame)
};

/// A computed frame; valid until the next run() of the same pipeline.
struct PipelineFrame {
  const FoveatedFrame* foveated = nullptr;  ///< partition and sampling result
  std::optional<GazeHit> hit;
  double ray_cast_ms = 0, encoding_ms = 0;
  std::vector<EncodedRegion> regions;
  protocol::FrameManifest manifest;  ///< timings, d0, gaze hit, per-region summary
};

class FramePipeline {
 public:
  /// `encoders`: where the regions (and the codec's inner loops) are encoded and the lod selection's
  /// chunks run (LodSelectConfig::chunks); empty = the shared pool. `parts`: the cache of map
  /// nodes' envelopes shared with the server's other pipelines (pipeline.part_cache_mb); null: every
  /// region is encoded whole, as without lod.
  explicit FramePipeline(ParallelFor encoders = {}, std::shared_ptr<PartCache> parts = nullptr);

  /// Runs every stage for one frame. Throws std::invalid_argument for a zero gaze direction.
  /// Encoding: a region with parts (lod, unsampled, FoveatedFrame::layout_id set), when a cache is
  /// set and the codec preserves the point count (pieces coded apart decode to the points coded
  /// together; a merging or voxelizing codec is never split), goes out as codec::encode_parts of
  /// each part's envelope (from the cache, or encoded and cached: codec::encode of the part's points
  /// with voxel_size_m 0 and EncodeContext::reused) and one envelope of the region's other points, in order (none when there
  /// are none); its chunk's codec id says `parts`. Every other region: codec::encode of its points.
  /// The bytes depend only on the frame and the codec, not on what the cache held.
  const PipelineFrame& run(const FrameRequest& request);

  /// The sampling step: partition and foveated sampling of the map around the gaze, exact
  /// (voxel centroids over `map`, Eq. 13) or, when `lod` is given, selected from the
  /// multi-resolution map (the same regions, d0 and voxel sizes; docs/LOD.md), restricted to the
  /// `keep` cones when given. The one place a frame's sampling mode is chosen; region reuse's plan
  /// (OperatorPipeline) follows the same `lod` test for its d0 and for how it hands over the kept
  /// points (keep cones with lod, the kept points as `map` without).
  /// `map_sum`: FrameRequest::map_sum (exact path only; may be null).
  const FoveatedFrame& sample(std::span<const Point> map, const LodMap* lod, const GazeRay& ray,
                              const Profile& profile, const Eigen::Vector3d* gaze_hit,
                              std::span<const KeepCone> keep = {}, const Eigen::Vector3d* map_sum = nullptr);

 private:
  void encode(const LoadedProfile& lp, const FoveatedFrame& f);
  void package(const FrameRequest& request, const FoveatedFrame& f);

  ParallelFor encoders_;
  std::shared_ptr<PartCache> parts_;
  std::vector<Cloud> own_;  ///< per region: its points outside its parts (encode, reused)
  Foveator foveator_;
  LodSelector selector_;
  PipelineFrame frame_;
};

}  // namespace fovea::server
