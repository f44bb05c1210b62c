#pragma once
// The one byte layer of Fovea: a little-endian writer, a bounds-checked reader and CRC-32, shared
// by the codecs' envelope and payloads (common/src/codec/) and the wire protocol
// (fovea/common/protocol/wire.hpp aliases these classes).
//
// Owns: byte order (every multi-byte integer little-endian; floats as their IEEE-754 bits), the
// LEB128 varint (7 bits a byte, low bits first, at most 10 bytes), the u16-length string and the
// zlib CRC-32 (polynomial 0xEDB88320, the value zlib's crc32() returns).
// Reader: never reads past its span. Two styles on one object, both latching the first error:
//   value style  `std::uint32_t v = r.u32();`  returns 0 / empty on a short input (check ok()),
//   flag style   `if (!r.u32(v)) ...`          returns false on a short input (v unspecified).
// Once an error is latched, every later read fails.
// Thread-safety: a writer or reader is used by one thread at a time; crc32() is reentrant.
#include <array>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <vector>

namespace fovea::bytes {

class ByteWriter {
 public:
  explicit ByteWriter(std::vector<std::uint8_t>& out) : out_(out) {}
  void u8(std::uint8_t v) { out_.push_back(v); }
  void u16(std::uint16_t v) { put(v); }
  void u32(std::uint32_t v) { put(v); }
  void u64(std::uint64_t v) { put(v); }
  void i32(std::int32_t v) { put(static_cast<std::uint32_t>(v)); }
  void i64(std::int64_t v) { put(static_cast<std::uint64_t>(v)); }
  void f32(float v) {
    std::uint32_t u;
    std::memcpy(&u, &v, 4);
    put(u);
  }
  void f64(double v) {
    std::uint64_t u;
    std::memcpy(&u, &v, 8);
    put(u);
  }
  /// LEB128: 7 bits a byte, low bits first.
  void varint(std::uint64_t v) {
    while (v >= 0x80) {
      out_.push_back(static_cast<std::uint8_t>(v | 0x80));
      v >>= 7;
    }
    out_.push_back(static_cast<std::uint8_t>(v));
  }
  /// u16 length + bytes. Longer strings are a programming error (throws std::length_error).
  void str(const std::string& s);
  void bytes(std::span<const std::uint8_t> b) { out_.insert(out_.end(), b.begin(), b.end()); }
  std::size_t size() const { return out_.size(); }
  std::vector<std::uint8_t>& buffer() { return out_; }

 private:
  template <typename T>
  void put(T v) {
    std::uint8_t b[sizeof(T)];
    for (std::size_t i = 0; i < sizeof(T); ++i) b[i] = static_cast<std::uint8_t>(v >> (8 * i));
    out_.insert(out_.end(), b, b + sizeof(T));
  }
  std::vector<std::uint8_t>& out_;
};

class ByteReader {
 public:
  explicit ByteReader(std::span<const std::uint8_t> in) : begin_(in.data()), p_(in.data()), end_(in.data() + in.size()) {}

  // Value style: 0 (empty) and the error latched when the input is too short.
  std::uint8_t u8() { return static_cast<std::uint8_t>(get(1)); }
  std::uint16_t u16() { return static_cast<std::uint16_t>(get(2)); }
  std::uint32_t u32() { return static_cast<std::uint32_t>(get(4)); }
  std::uint64_t u64() { return get(8); }
  std::int64_t i64() { return static_cast<std::int64_t>(get(8)); }
  float f32() {
    const auto u = static_cast<std::uint32_t>(get(4));
    float v;
    std::memcpy(&v, &u, 4);
    return v;
  }
  double f64() {
    const std::uint64_t u = get(8);
    double v;
    std::memcpy(&v, &u, 8);
    return v;
  }
  /// u16 length + bytes; a longer string latches an error.
  std::string str(std::size_t max_len = 4096);
  /// A view of the next n bytes (empty and error latched if fewer remain).
  std::span<const std::uint8_t> bytes(std::size_t n);
  template <std::size_t N>
  std::array<std::uint8_t, N> fixed() {
    std::array<std::uint8_t, N> a{};
    const auto b = bytes(N);
    if (b.size() == N) std::memcpy(a.data(), b.data(), N);
    return a;
  }

  // Flag style: false (and the error latched) when the input is too short.
  bool u8(std::uint8_t& v) { return take(v); }
  bool u32(std::uint32_t& v) { return take(v); }
  bool u64(std::uint64_t& v) { return take(v); }
  bool i32(std::int32_t& v) {
    std::uint32_t u;
    if (!take(u)) return false;
    v = static_cast<std::int32_t>(u);
    return true;
  }
  bool f64(double& v) {
    std::uint64_t u;
    if (!take(u)) return false;
    std::memcpy(&v, &u, 8);
    return true;
  }
  /// LEB128 of at most 10 bytes; false if truncated or longer.
  bool varint(std::uint64_t& v) {
    v = 0;
    if (!ok()) return false;
    for (int shift = 0; shift < 64; shift += 7) {
      if (p_ == end_) return short_input(1), false;
      const std::uint8_t b = *p_++;
      v |= std::uint64_t(b & 0x7f) << shift;
      if (!(b & 0x80)) return true;
    }
    fail("varint longer than 10 bytes at offset " + std::to_string(offset() - 10));
    return false;
  }
  /// A view of the next n bytes.
  bool bytes(std::size_t n, std::span<const std::uint8_t>& out) {
    if (remaining() < n || !ok()) return short_input(n), false;
    out = {p_, n};
    p_ += n;
    return true;
  }

  bool ok() const { return error_.empty(); }
  const std::string& error() const { return error_; }
  std::size_t remaining() const { return static_cast<std::size_t>(end_ - p_); }
  std::size_t offset() const { return static_cast<std::size_t>(p_ - begin_); }
  /// Latches an error (the first one wins).
  void fail(std::string why) {
    if (error_.empty()) error_ = std::move(why);
  }

 private:
  template <typename T>
  bool take(T& v) {
    if (remaining() < sizeof(T) || !ok()) return short_input(sizeof(T)), false;
    T x = 0;
    for (std::size_t i = 0; i < sizeof(T); ++i) x = static_cast<T>(x | T(p_[i]) << (8 * i));
    v = x;
    p_ += sizeof(T);
    return true;
  }
  std::uint64_t get(std::size_t n);
  /// Latches "truncated: ..." for a read of n bytes.
  void short_input(std::size_t n);

  const std::uint8_t* begin_;
  const std::uint8_t* p_;
  const std::uint8_t* end_;
  std::string error_;
};

/// zlib's CRC-32 of `data`, continuing from `crc` (0 to start): crc32(b, crc32(a)) == crc32(a ++ b).
std::uint32_t crc32(std::span<const std::uint8_t> data, std::uint32_t crc = 0);

}  // namespace fovea::bytes
