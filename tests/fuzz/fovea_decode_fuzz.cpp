// libFuzzer target for the `fovea` payload decoder and the `parts` container of envelopes (whose
// pieces are `fovea` and other envelopes), run by scripts/fuzz.sh.
//
// Input: u8 options (bit 0: decode on 2 threads; bit 1: the payload is a `parts` payload), u32
// little-endian point count, then the payload.
// The harness wraps it in a valid envelope (magic, versions, sizes, CRC) so that the bytes reach the
// payload decoder instead of stopping at the checksum, as a hostile sender's would. The decoder
// must return an error or a cloud of at most the declared count; sanitizers catch the rest.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "fovea/common/bytes.hpp"
#include "fovea/common/codec/codec.hpp"

namespace {

constexpr std::uint32_t kMaxPoints = 1u << 16;

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 5) return 0;
  const unsigned threads = 1 + (data[0] & 1);
  std::uint32_t count = 0;
  std::memcpy(&count, data + 1, 4);
  count %= kMaxPoints + 1;
  const std::uint8_t* payload = data + 5;
  const std::size_t n = size - 5;

  std::vector<std::uint8_t> buf;
  buf.reserve(fovea::codec::kEnvelopeSize + n);
  fovea::bytes::ByteWriter w(buf);
  w.bytes(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>("FVCD"), 4));
  w.u8(fovea::codec::kEnvelopeVersion);
  w.u8(static_cast<std::uint8_t>((data[0] & 2) ? fovea::codec::CodecId::parts : fovea::codec::CodecId::fovea));
  w.u8(1);
  w.u8(0);
  w.u32(count);
  w.u32(static_cast<std::uint32_t>(n));
  const std::span<const std::uint8_t> body(payload, n);
  w.u32(fovea::bytes::crc32(body, fovea::bytes::crc32(buf)));
  w.bytes(body);

  fovea::codec::DecodeLimits limits;
  limits.max_points = kMaxPoints;
  limits.threads = threads;
  const fovea::codec::DecodeResult r = fovea::codec::decode(buf, limits);
  if (r.ok && r.points.size() > count) std::abort();  // more points than the envelope declares
  if (!r.ok && r.error.empty()) std::abort();        // every failure says why
  return 0;
}
