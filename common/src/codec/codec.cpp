#include "fovea/common/codec/codec.hpp"

#include <zlib.h>

#include <cstring>

#include "codec_internal.hpp"
#include "fovea/common/error.hpp"

namespace fovea::codec {

namespace {

constexpr std::uint8_t kMagic[4] = {'F', 'V', 'C', 'D'};

void put_u32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
std::uint32_t get_u32(const std::uint8_t* p) {
  return std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 | std::uint32_t(p[3]) << 24;
}

std::uint32_t checksum(std::span<const std::uint8_t> head16, std::span<const std::uint8_t> payload) {
  uLong c = crc32(0L, Z_NULL, 0);
  c = crc32(c, head16.data(), static_cast<uInt>(head16.size()));
  // zlib takes uInt lengths; feed large payloads in pieces.
  for (std::size_t off = 0; off < payload.size();) {
    const std::size_t n = std::min<std::size_t>(payload.size() - off, 1u << 30);
    c = crc32(c, payload.data() + off, static_cast<uInt>(n));
    off += n;
  }
  return static_cast<std::uint32_t>(c);
}

}  // namespace

const char* to_string(CodecId id) {
  switch (id) {
    case CodecId::raw: return "raw";
    case CodecId::pcl_octree: return "pcl_octree";
    case CodecId::draco: return "draco";
    case CodecId::fovea: return "fovea";
  }
  return "unknown";
}

std::unique_ptr<Codec> make_codec(const CodecSpec& spec, const std::string& where) {
  if (spec.name == "raw") return detail::make_raw(spec.params, where);
  if (spec.name == "pcl_octree") return detail::make_pcl_octree(spec.params, where);
  if (spec.name == "draco") return detail::make_draco(spec.params, where);
  if (spec.name == "fovea") return detail::make_fovea(spec.params, where);
  throw_input_error(where, "unknown codec '" + spec.name + "' (known: raw, pcl_octree, draco, fovea)");
}

std::vector<std::uint8_t> encode(const Codec& codec, std::span<const Point> cloud, const EncodeContext& ctx) {
  if (cloud.size() > UINT32_MAX) throw std::length_error("encode: more than 2^32-1 points");
  std::vector<std::uint8_t> out(kEnvelopeSize);
  if (!cloud.empty()) codec.append_payload(cloud, ctx, out);
  const std::size_t payload = out.size() - kEnvelopeSize;
  if (payload > UINT32_MAX) throw std::length_error("encode: payload larger than 4 GiB");
  std::memcpy(out.data(), kMagic, 4);
  out[4] = kEnvelopeVersion;
  out[5] = static_cast<std::uint8_t>(codec.id());
  out[6] = codec.payload_version();
  out[7] = 0;
  put_u32(out.data() + 8, static_cast<std::uint32_t>(cloud.size()));
  put_u32(out.data() + 12, static_cast<std::uint32_t>(payload));
  put_u32(out.data() + 16, checksum({out.data(), 16}, {out.data() + kEnvelopeSize, payload}));
  return out;
}

DecodeResult decode(std::span<const std::uint8_t> bytes, const DecodeLimits& limits) {
  DecodeResult r;
  decode_into(bytes, r, limits);
  return r;
}

void decode_into(std::span<const std::uint8_t> bytes, DecodeResult& r, const DecodeLimits& limits) {
  r.ok = false;
  r.error.clear();
  auto fail = [&r](std::string why) {
    r.ok = false;
    r.error = std::move(why);
    r.points.clear();
  };
  if (bytes.size() < kEnvelopeSize)
    return fail("truncated: " + std::to_string(bytes.size()) + " bytes, the header alone needs " +
                std::to_string(kEnvelopeSize));
  if (std::memcmp(bytes.data(), kMagic, 4) != 0) return fail("bad magic (not a Fovea codec buffer)");
  if (bytes[4] != kEnvelopeVersion)
    return fail("unsupported envelope version " + std::to_string(bytes[4]) + " (expected " +
                std::to_string(kEnvelopeVersion) + ")");
  const std::uint8_t id = bytes[5], version = bytes[6];
  const std::uint32_t count = get_u32(bytes.data() + 8);
  const std::uint32_t size = get_u32(bytes.data() + 12);
  if (bytes[7] != 0) return fail("unknown flags " + std::to_string(bytes[7]));
  if (count > limits.max_points)
    return fail("claims " + std::to_string(count) + " points, more than the limit of " +
                std::to_string(limits.max_points));
  if (size != bytes.size() - kEnvelopeSize)
    return fail("payload size " + std::to_string(size) + " does not match the " +
                std::to_string(bytes.size() - kEnvelopeSize) + " bytes that follow the header");
  const auto payload = bytes.subspan(kEnvelopeSize);
  if (checksum(bytes.first(16), payload) != get_u32(bytes.data() + 16)) return fail("checksum mismatch (corrupt data)");

  r.codec = static_cast<CodecId>(id);
  std::string err;
  if (count == 0) {
    if (size != 0) err = "empty cloud with a non-empty payload";
    r.points.clear();
  } else if (id == static_cast<std::uint8_t>(CodecId::raw)) {
    err = detail::decode_raw(payload, version, count, r.points);
  } else if (id == static_cast<std::uint8_t>(CodecId::pcl_octree)) {
    err = detail::decode_pcl_octree(payload, version, count, r.points);
  } else if (id == static_cast<std::uint8_t>(CodecId::draco)) {
    err = detail::decode_draco(payload, version, count, r.points);
  } else if (id == static_cast<std::uint8_t>(CodecId::fovea)) {
    err = detail::decode_fovea(payload, version, count, limits, r.points);
  } else {
    return fail("unknown codec id " + std::to_string(id));
  }
  if (!err.empty()) return fail(std::string(to_string(r.codec)) + " payload: " + err);
  r.ok = true;
}

}  // namespace fovea::codec
