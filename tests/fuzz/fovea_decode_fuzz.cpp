// libFuzzer target for the `fovea` payload decoder, run by scripts/fuzz.sh.
//
// Input: u8 options (bit 0: decode on 2 threads), u32 little-endian point count, then the payload.
// The harness wraps it in a valid envelope (magic, versions, sizes, CRC) so that the bytes reach the
// payload decoder instead of stopping at the checksum, as a hostile sender's would. The decoder
// must return an error or a cloud of at most the declared count; sanitizers catch the rest.
#include <zlib.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "fovea/common/codec/codec.hpp"

namespace {

constexpr std::uint32_t kMaxPoints = 1u << 16;

void put_u32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 5) return 0;
  const unsigned threads = 1 + (data[0] & 1);
  std::uint32_t count = 0;
  std::memcpy(&count, data + 1, 4);
  count %= kMaxPoints + 1;
  const std::uint8_t* payload = data + 5;
  const std::size_t n = size - 5;

  std::vector<std::uint8_t> buf(fovea::codec::kEnvelopeSize + n);
  std::memcpy(buf.data(), "FVCD", 4);
  buf[4] = fovea::codec::kEnvelopeVersion;
  buf[5] = static_cast<std::uint8_t>(fovea::codec::CodecId::fovea);
  buf[6] = 1;
  buf[7] = 0;
  put_u32(buf.data() + 8, count);
  put_u32(buf.data() + 12, static_cast<std::uint32_t>(n));
  if (n) std::memcpy(buf.data() + fovea::codec::kEnvelopeSize, payload, n);
  uLong c = crc32(0L, Z_NULL, 0);
  c = crc32(c, buf.data(), 16);
  c = crc32(c, buf.data() + fovea::codec::kEnvelopeSize, static_cast<uInt>(n));
  put_u32(buf.data() + 16, static_cast<std::uint32_t>(c));

  fovea::codec::DecodeLimits limits;
  limits.max_points = kMaxPoints;
  limits.threads = threads;
  const fovea::codec::DecodeResult r = fovea::codec::decode(buf, limits);
  if (r.ok && r.points.size() > count) std::abort();  // more points than the envelope declares
  if (!r.ok && r.error.empty()) std::abort();        // every failure says why
  return 0;
}
