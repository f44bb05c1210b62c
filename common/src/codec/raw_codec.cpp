// `raw`: 15 bytes a point (x, y, z as little-endian float32 metres, then r, g, b). The reference
// for every other codec and the cheapest to encode.
#include <bit>
#include <cstring>

#include "codec_internal.hpp"
#include "fovea/common/error.hpp"

namespace fovea::codec::detail {

static_assert(std::endian::native == std::endian::little, "raw codec assumes a little-endian host");

namespace {

constexpr std::size_t kBytesPerPoint = 15;

class RawCodec final : public Codec {
 public:
  CodecId id() const override { return CodecId::raw; }
  std::uint8_t payload_version() const override { return 1; }
  std::string settings() const override { return ""; }
  std::vector<std::uint8_t> encode_payload(std::span<const Point> cloud, const EncodeContext&) const override {
    std::vector<std::uint8_t> out(cloud.size() * kBytesPerPoint);
    std::uint8_t* o = out.data();
    for (const Point& p : cloud) {
      std::memcpy(o, &p.x, 12);  // x, y, z are contiguous floats
      o[12] = p.r;
      o[13] = p.g;
      o[14] = p.b;
      o += kBytesPerPoint;
    }
    return out;
  }
};

}  // namespace

std::unique_ptr<Codec> make_raw(const Params& params, const std::string& where) {
  if (!params.empty()) throw_input_error(where, "codec 'raw' takes no settings, got '" + params.front().first + "'");
  return std::make_unique<RawCodec>();
}

std::string decode_raw(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                       const DecodeLimits&, Cloud& out) {
  if (version != 1) return "unsupported version " + std::to_string(version);
  if (payload.size() != std::size_t{count} * kBytesPerPoint)
    return "size " + std::to_string(payload.size()) + " is not " + std::to_string(count) + " points of " +
           std::to_string(kBytesPerPoint) + " bytes";
  out.resize(count);
  const std::uint8_t* in = payload.data();
  for (Point& p : out) {
    std::memcpy(&p.x, in, 12);
    p.r = in[12];
    p.g = in[13];
    p.b = in[14];
    p.a = 255;
    in += kBytesPerPoint;
  }
  return "";
}

}  // namespace fovea::codec::detail
