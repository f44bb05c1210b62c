// The byte layer's out-of-line parts: strings, the latched truncation errors and CRC-32 (zlib).
// See fovea/common/bytes.hpp.
#include "fovea/common/bytes.hpp"

#include <zlib.h>

#include <algorithm>
#include <stdexcept>

namespace fovea::bytes {

void ByteWriter::str(const std::string& s) {
  if (s.size() > 0xFFFF) throw std::length_error("protocol string longer than 65535 bytes");
  u16(static_cast<std::uint16_t>(s.size()));
  out_.insert(out_.end(), s.begin(), s.end());
}

void ByteReader::short_input(std::size_t n) {
  fail("truncated: needed " + std::to_string(n) + " more bytes at offset " + std::to_string(offset()) + ", " +
       std::to_string(remaining()) + " left");
}

std::uint64_t ByteReader::get(std::size_t n) {
  if (!ok()) return 0;
  if (remaining() < n) {
    short_input(n);
    return 0;
  }
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < n; ++i) v |= std::uint64_t{p_[i]} << (8 * i);
  p_ += n;
  return v;
}

std::string ByteReader::str(std::size_t max_len) {
  const std::uint16_t n = u16();
  if (!ok()) return {};
  if (n > max_len) {
    fail("string of " + std::to_string(n) + " bytes exceeds the limit of " + std::to_string(max_len));
    return {};
  }
  const auto b = bytes(n);
  return {b.begin(), b.end()};
}

std::span<const std::uint8_t> ByteReader::bytes(std::size_t n) {
  if (!ok()) return {};
  if (remaining() < n) {
    fail("truncated: needed " + std::to_string(n) + " bytes at offset " + std::to_string(offset()) + ", " +
         std::to_string(remaining()) + " left");
    return {};
  }
  const std::span<const std::uint8_t> b{p_, n};
  p_ += n;
  return b;
}

std::uint32_t crc32(std::span<const std::uint8_t> data, std::uint32_t crc) {
  uLong c = crc;
  // zlib takes uInt lengths; feed large inputs in pieces.
  for (std::size_t off = 0; off < data.size();) {
    const std::size_t n = std::min<std::size_t>(data.size() - off, 1u << 30);
    c = ::crc32(c, data.data() + off, static_cast<uInt>(n));
    off += n;
  }
  return static_cast<std::uint32_t>(c);
}

}  // namespace fovea::bytes
