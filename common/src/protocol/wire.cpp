#include "fovea/common/protocol/wire.hpp"

#include <stdexcept>

namespace fovea::protocol {

void ByteWriter::str(const std::string& s) {
  if (s.size() > 0xFFFF) throw std::length_error("protocol string longer than 65535 bytes");
  u16(static_cast<std::uint16_t>(s.size()));
  out_.insert(out_.end(), s.begin(), s.end());
}

std::uint64_t ByteReader::get(std::size_t n) {
  if (!ok()) return 0;
  if (remaining() < n) {
    fail("truncated: needed " + std::to_string(n) + " more bytes at offset " + std::to_string(pos_) + ", " +
         std::to_string(remaining()) + " left");
    return 0;
  }
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < n; ++i) v |= std::uint64_t{in_[pos_ + i]} << (8 * i);
  pos_ += n;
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
    fail("truncated: needed " + std::to_string(n) + " bytes at offset " + std::to_string(pos_) + ", " +
         std::to_string(remaining()) + " left");
    return {};
  }
  const auto b = in_.subspan(pos_, n);
  pos_ += n;
  return b;
}

}  // namespace fovea::protocol
