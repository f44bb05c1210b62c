#include "fovea/common/codec/codec.hpp"

#include <cstring>

#include "codec_internal.hpp"
#include "fovea/common/error.hpp"

namespace fovea::codec {

namespace {

constexpr std::uint8_t kMagic[4] = {'F', 'V', 'C', 'D'};

/// The registry: every codec, once. A new codec adds its file and one row here (see README).
constexpr detail::CodecEntry kCodecs[] = {
    {CodecId::raw, "raw", detail::make_raw, detail::decode_raw},
    {CodecId::pcl_octree, "pcl_octree", detail::make_pcl_octree, detail::decode_pcl_octree},
    {CodecId::draco, "draco", detail::make_draco, detail::decode_draco},
    {CodecId::fovea, "fovea", detail::make_fovea, detail::decode_fovea},
};

const detail::CodecEntry* find(std::uint8_t id) {
  for (const auto& e : kCodecs)
    if (static_cast<std::uint8_t>(e.id) == id) return &e;
  return nullptr;
}

std::uint32_t checksum(std::span<const std::uint8_t> head16, std::span<const std::uint8_t> payload) {
  return bytes::crc32(payload, bytes::crc32(head16));
}

}  // namespace

const char* to_string(CodecId id) {
  const detail::CodecEntry* e = find(static_cast<std::uint8_t>(id));
  return e ? e->name : "unknown";
}

std::unique_ptr<Codec> make_codec(const CodecSpec& spec, const std::string& where) {
  std::string known;
  for (const auto& e : kCodecs) {
    if (spec.name == e.name) return e.make(spec.params, where);
    known += (known.empty() ? "" : ", ") + std::string(e.name);
  }
  throw_input_error(where, "unknown codec '" + spec.name + "' (known: " + known + ")");
}

std::vector<std::uint8_t> encode(const Codec& codec, std::span<const Point> cloud, const EncodeContext& ctx) {
  if (cloud.size() > UINT32_MAX) throw std::length_error("encode: more than 2^32-1 points");
  std::vector<std::uint8_t> out(kEnvelopeSize);
  if (!cloud.empty()) codec.append_payload(cloud, ctx, out);
  const std::size_t payload = out.size() - kEnvelopeSize;
  if (payload > UINT32_MAX) throw std::length_error("encode: payload larger than 4 GiB");
  std::vector<std::uint8_t> head;
  head.reserve(kEnvelopeSize);
  bytes::ByteWriter w(head);
  w.bytes(kMagic);
  w.u8(kEnvelopeVersion);
  w.u8(static_cast<std::uint8_t>(codec.id()));
  w.u8(codec.payload_version());
  w.u8(0);  // flags
  w.u32(static_cast<std::uint32_t>(cloud.size()));
  w.u32(static_cast<std::uint32_t>(payload));
  w.u32(checksum(head, {out.data() + kEnvelopeSize, payload}));
  std::memcpy(out.data(), head.data(), kEnvelopeSize);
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
  fovea::bytes::ByteReader head(bytes.subspan(8, 12));  // count, size, CRC
  const std::uint8_t id = bytes[5], version = bytes[6];
  const std::uint32_t count = head.u32(), size = head.u32(), crc = head.u32();
  if (bytes[7] != 0) return fail("unknown flags " + std::to_string(bytes[7]));
  if (count > limits.max_points)
    return fail("claims " + std::to_string(count) + " points, more than the limit of " +
                std::to_string(limits.max_points));
  if (size != bytes.size() - kEnvelopeSize)
    return fail("payload size " + std::to_string(size) + " does not match the " +
                std::to_string(bytes.size() - kEnvelopeSize) + " bytes that follow the header");
  const auto payload = bytes.subspan(kEnvelopeSize);
  if (checksum(bytes.first(16), payload) != crc) return fail("checksum mismatch (corrupt data)");

  r.codec = static_cast<CodecId>(id);
  std::string err;
  if (count == 0) {
    if (size != 0) err = "empty cloud with a non-empty payload";
    r.points.clear();
  } else if (const detail::CodecEntry* e = find(id)) {
    err = e->decode(payload, version, count, limits, r.points);
  } else {
    return fail("unknown codec id " + std::to_string(id));
  }
  if (!err.empty()) return fail(std::string(to_string(r.codec)) + " payload: " + err);
  r.ok = true;
}

}  // namespace fovea::codec
