#pragma once
// Point-cloud codecs behind one interface, selected by name (profile YAML `codec:` or --codec).
//
// Every encoded buffer is an envelope (all integers little-endian):
//   offset size field
//        0    4 magic "FVCD"
//        4    1 envelope format version (kEnvelopeVersion)
//        5    1 codec id (CodecId)
//        6    1 codec payload format version
//        7    1 flags (0; reserved)
//        8    4 point count of the encoded cloud (upper bound of the decoded count)
//       12    4 payload size in bytes
//       16    4 CRC-32 (zlib) of bytes [0, 16) and of the payload
//       20    … payload
// The decoder checks the magic, versions, sizes against the remaining input and the point count
// against a configured maximum before allocating anything.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "fovea/common/foveation.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/common/point.hpp"

namespace fovea::codec {

/// `parts` is not a codec of its own: its payload is envelopes of the others (encode_parts()).
enum class CodecId : std::uint8_t { raw = 1, pcl_octree = 2, draco = 3, fovea = 4, parts = 5 };
inline constexpr std::uint8_t kEnvelopeVersion = 1;
inline constexpr std::size_t kEnvelopeSize = 20;

const char* to_string(CodecId id);

/// What the encoder knows about the region it encodes.
struct EncodeContext {
  /// The region's sampling voxel size, metres; 0 for an unsampled region (the fovea). `fovea` derives
  /// its geometry step from it: max(step_m, voxel_size_m / voxel_divisor).
  double voxel_size_m = 0;
  /// Where the codec runs its tasks (`fovea`: the sort shares and the chunks, at most its `threads`
  /// setting at a time). Empty: the process-wide shared pool (fovea/common/parallel.hpp). A caller
  /// that encodes several regions at once on its own pool passes that pool here (parallel_for_on),
  /// so the codec adds no threads of its own.
  ParallelFor parallel = {};
  /// The bytes will be sent in many frames or to many operators (a part a server caches,
  /// encode_parts()): the codec may spend more time for fewer bytes (`fovea`: a short block whose
  /// rANS tables are a large share of it is also tried as zstd, docs/CODEC.md "Parts"). Any decoder
  /// reads the result.
  bool reused = false;
};

/// What a decoder may spend on one buffer.
struct DecodeLimits {
  std::uint32_t max_points = 20'000'000;  ///< refuse buffers that claim more points
  unsigned threads = 1;                   ///< tasks a codec may run at once (fovea: one per chunk); 0 = all cores
  ParallelFor parallel = {};              ///< where they run; empty: the shared pool (as EncodeContext)
};

/// Result of decoding: ok, or an error saying what is wrong with the bytes.
struct DecodeResult {
  bool ok = false;
  std::string error;
  CodecId codec = CodecId::raw;
  Cloud points;
};

/// A codec instance with its settings. encode() is const and thread-safe.
class Codec {
 public:
  virtual ~Codec() = default;
  virtual CodecId id() const = 0;
  virtual std::uint8_t payload_version() const = 0;
  /// Human-readable effective settings, e.g. "profile=MED_RES_ONLINE_COMPRESSION_WITH_COLOR".
  virtual std::string settings() const = 0;
  /// The settings that shape an unsampled region's bytes (EncodeContext::voxel_size_m == 0): two
  /// codecs that agree here encode such a region to the same bytes, whatever their settings for
  /// sampled regions (rate control's quality levels change only those). Default: settings().
  virtual std::string unsampled_settings() const { return settings(); }
  /// Whether decoding yields exactly the encoded point count (false for voxelizing codecs).
  virtual bool preserves_count() const { return true; }
  /// Payload only; the envelope is added by encode(). `cloud` is never empty.
  virtual std::vector<std::uint8_t> encode_payload(std::span<const Point> cloud, const EncodeContext& ctx) const = 0;
  /// Appends the payload to `out` (which already holds the envelope header); the default copies
  /// encode_payload(). Codecs that can write in place override it to save a copy.
  virtual void append_payload(std::span<const Point> cloud, const EncodeContext& ctx, std::vector<std::uint8_t>& out) const {
    const std::vector<std::uint8_t> p = encode_payload(cloud, ctx);
    out.insert(out.end(), p.begin(), p.end());
  }
};

/// Builds a codec from a spec: any name of the registry (kCodecs in common/src/codec/codec.cpp): `raw`,
/// `pcl_octree` (FREF), `draco` or `fovea` (settings documented in common/src/codec/<name>_codec.cpp,
/// fovea_settings.hpp and docs/CODEC.md). Throws InputError naming `where` for an
/// unknown codec or setting.
std::unique_ptr<Codec> make_codec(const CodecSpec& spec, const std::string& where);

/// Envelope + payload. Throws std::invalid_argument for a cloud the codec cannot represent (for
/// example a non-finite coordinate, or `fovea` with more than 2^21 steps across).
std::vector<std::uint8_t> encode(const Codec& codec, std::span<const Point> cloud, const EncodeContext& ctx = {});

/// One region as independent pieces: `envelopes` (each a complete envelope from encode(), of any
/// codec but `parts`) in one envelope of codec id `parts`, whose point count is theirs summed. A
/// server encodes a piece that many frames or operators send (a map node's points, RegionPart)
/// once and sends its bytes again; decode() yields the pieces' points in order. Payload (format
/// version 1): varint piece count, then per piece varint size and the envelope. Throws
/// std::invalid_argument for a piece that is not an envelope or is itself `parts`, and
/// std::length_error past 2^32-1 points or 4 GiB.
std::vector<std::uint8_t> encode_parts(std::span<const std::span<const std::uint8_t>> envelopes);

/// Decodes any envelope whatever its codec. Never throws on bad bytes: returns !ok with a reason.
/// Thread-safe (codecs keep per-thread scratch memory).
DecodeResult decode(std::span<const std::uint8_t> bytes, const DecodeLimits& limits = {});

/// As decode(), into `result`, reusing the memory of result.points: a frame loop that keeps one
/// result per stream then allocates nothing per frame. On failure result.points is empty.
void decode_into(std::span<const std::uint8_t> bytes, DecodeResult& result, const DecodeLimits& limits = {});

}  // namespace fovea::codec
