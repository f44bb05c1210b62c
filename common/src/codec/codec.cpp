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
  if (id == CodecId::parts) return "parts";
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

namespace {

/// Writes the envelope header into out[0, kEnvelopeSize) for the payload that follows it.
void seal(std::vector<std::uint8_t>& out, CodecId id, std::uint8_t version, std::uint64_t count, const char* what) {
  if (count > UINT32_MAX) throw std::length_error(std::string(what) + ": more than 2^32-1 points");
  const std::size_t payload = out.size() - kEnvelopeSize;
  if (payload > UINT32_MAX) throw std::length_error(std::string(what) + ": payload larger than 4 GiB");
  std::vector<std::uint8_t> head;
  head.reserve(kEnvelopeSize);
  bytes::ByteWriter w(head);
  w.bytes(kMagic);
  w.u8(kEnvelopeVersion);
  w.u8(static_cast<std::uint8_t>(id));
  w.u8(version);
  w.u8(0);  // flags
  w.u32(static_cast<std::uint32_t>(count));
  w.u32(static_cast<std::uint32_t>(payload));
  w.u32(checksum(head, {out.data() + kEnvelopeSize, payload}));
  std::memcpy(out.data(), head.data(), kEnvelopeSize);
}

constexpr std::uint8_t kPartsVersion = 1;

}  // namespace

std::vector<std::uint8_t> encode(const Codec& codec, std::span<const Point> cloud, const EncodeContext& ctx) {
  if (cloud.size() > UINT32_MAX) throw std::length_error("encode: more than 2^32-1 points");
  std::vector<std::uint8_t> out(kEnvelopeSize);
  if (!cloud.empty()) codec.append_payload(cloud, ctx, out);
  seal(out, codec.id(), codec.payload_version(), cloud.size(), "encode");
  return out;
}

std::vector<std::uint8_t> encode_parts(std::span<const std::span<const std::uint8_t>> envelopes) {
  std::size_t size = kEnvelopeSize + 10;
  std::uint64_t count = 0;
  for (std::size_t i = 0; i < envelopes.size(); ++i) {
    const auto e = envelopes[i];
    const std::string where = "encode_parts: piece " + std::to_string(i);
    if (e.size() < kEnvelopeSize || std::memcmp(e.data(), kMagic, 4) != 0)
      throw std::invalid_argument(where + " is not a codec envelope");
    if (e[5] == static_cast<std::uint8_t>(CodecId::parts)) throw std::invalid_argument(where + " is itself a parts envelope");
    fovea::bytes::ByteReader head(e.subspan(8, 8));
    count += head.u32();
    if (head.u32() != e.size() - kEnvelopeSize) throw std::invalid_argument(where + ": its payload size does not match its bytes");
    size += 10 + e.size();
  }
  std::vector<std::uint8_t> out(kEnvelopeSize);
  if (count == 0) {  // an empty cloud, as encode() writes one: no payload
    seal(out, CodecId::parts, kPartsVersion, 0, "encode_parts");
    return out;
  }
  out.reserve(size);
  bytes::ByteWriter w(out);
  w.varint(envelopes.size());
  for (const auto e : envelopes) {
    w.varint(e.size());
    w.bytes(e);
  }
  seal(out, CodecId::parts, kPartsVersion, count, "encode_parts");
  return out;
}

namespace {

/// A parts payload: each piece decoded as an envelope of its own (never parts) and appended to
/// `out`, within the outer envelope's declared count, every byte used. "" or what is wrong.
std::string decode_parts(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         const DecodeLimits& limits, Cloud& out) {
  if (version != kPartsVersion)
    return "unsupported format version " + std::to_string(version) + " (expected " + std::to_string(kPartsVersion) + ")";
  bytes::ByteReader r(payload);
  std::uint64_t n = 0;
  if (!r.varint(n)) return r.error();
  if (n > r.remaining() / kEnvelopeSize)
    return "claims " + std::to_string(n) + " pieces in " + std::to_string(r.remaining()) + " bytes";
  out.clear();
  thread_local DecodeResult piece;
  std::uint64_t declared = 0;
  for (std::uint64_t i = 0; i < n; ++i) {
    const std::string where = "piece " + std::to_string(i) + ": ";
    std::uint64_t size = 0;
    if (!r.varint(size)) return where + r.error();
    if (size > r.remaining())
      return where + "size " + std::to_string(size) + " runs past the payload (" + std::to_string(r.remaining()) + " bytes left)";
    std::span<const std::uint8_t> env;
    r.bytes(size, env);
    if (env.size() >= kEnvelopeSize && env[5] == static_cast<std::uint8_t>(CodecId::parts))
      return where + "a parts envelope inside parts";
    if (env.size() >= kEnvelopeSize) {
      fovea::bytes::ByteReader head(env.subspan(8, 4));
      declared += head.u32();
      if (declared > count)
        return where + "its points take the pieces past the " + std::to_string(count) + " points declared";
    }
    DecodeLimits lim = limits;
    lim.max_points = count;
    decode_into(env, piece, lim);
    if (!piece.ok) return where + piece.error;
    out.insert(out.end(), piece.points.begin(), piece.points.end());
  }
  if (r.remaining() != 0) return std::to_string(r.remaining()) + " bytes after the last piece";
  if (declared != count)
    return "the pieces hold " + std::to_string(declared) + " points, the envelope declares " + std::to_string(count);
  return {};
}

}  // namespace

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
  } else if (id == static_cast<std::uint8_t>(CodecId::parts)) {
    err = decode_parts(payload, version, count, limits, r.points);
  } else if (const detail::CodecEntry* e = find(id)) {
    err = e->decode(payload, version, count, limits, r.points);
  } else {
    return fail("unknown codec id " + std::to_string(id));
  }
  if (!err.empty()) return fail(std::string(to_string(r.codec)) + " payload: " + err);
  r.ok = true;
}

}  // namespace fovea::codec
