#pragma once
// Entropy-coded byte blocks for the `fovea` codec.
//
// A block codes a byte stream whose length n the decoder already knows (it follows from data
// decoded before it). The stream is cut into four quarters of L = ceil(n/4) bytes (the last ones
// shorter or empty), each coded by its own rANS state, so that the decoder runs four independent
// chains. Every byte i has a context in [0, n_ctx):
//     ctx[i] = base[i] + map[previous byte of the same quarter]   (0 at a quarter's start;
//                                                                   base or map may be absent = 0)
// so a context may depend on other, already decoded streams (base) and on the stream's own previous
// byte (map, order-1). Each context has its own static frequency table.
//
// Block layout: u8 mode, then
//   mode 0 (stored):   the bytes
//   mode 1 (constant): u8 value (every byte equals it)
//   mode 2 (rANS):     varint coded size, then per context a frequency table, then the four final
//                      32-bit rANS states (12-bit probabilities, 16-bit renormalization) and the
//                      16-bit words they emitted, in the order the decoder consumes them: round r
//                      decodes byte r of quarters 0, 1, 2, 3
//   mode 3 (zstd):     varint coded size, one zstd frame (contexts unused)
// Frequency table: varint n (distinct symbols, 0 = context unused), the n symbols (a 32-byte bitmap
// when n >= 32, else a list), then varint (f - 1) for all but the last, whose frequency is the rest
// of 4096.
//
// The decoder checks every size against the remaining input and the expected length, validates each
// table (sums to 4096, no zero frequency) and that the rANS states end where the encoder started;
// any violation is an error, never a read past the input. A context without a table decodes as
// symbol 0 without consuming input (such a stream then fails the final-state check).
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "codec_internal.hpp"
#include "scratch_buffer.hpp"

namespace fovea::codec::detail {

enum class EntropyMode : std::uint8_t { rans, zstd, stored };

struct EntropyOptions {
  EntropyMode mode = EntropyMode::rans;
  int zstd_level = 1;
  /// rANS: a block whose tables are more than an eighth of its rANS form is also coded as zstd
  /// (level 1) and the smaller kept. 0.1–1.2 % smaller streams of 200 k points, 2.5–3 % of 15 k,
  /// 20 % for a 1,024-point part; the encoder takes up to 1.3× the CPU on blocks that short.
  bool zstd_for_tables = false;
};

inline constexpr int kMaxContexts = 64;

/// Scratch memory an encoder reuses across blocks (and frames); one per thread.
struct EntropyScratch {
  std::vector<std::uint32_t> counts;
  ScratchBuffer<std::uint8_t> words;
  ScratchBuffer<std::uint16_t> idx;  ///< each byte's table index, context · 256 + byte
  std::vector<std::uint8_t> coded;
  std::size_t table_bytes = 0;  ///< of `coded`, the frequency tables (rANS)
  std::vector<std::uint8_t> alt;  ///< the zstd form tried for a block whose tables are a large share
  struct Sym {
    std::uint32_t x_max, rcp_freq, bias;
    std::uint16_t cmpl_freq, rcp_shift;
  };
  ScratchBuffer<Sym> syms;  ///< only the entries of symbols present are written (and read)
};

/// Appends one block coding `raw` with the contexts given by base and map as above (every context
/// < n_ctx <= kMaxContexts). Picks the rANS or zstd form (options) or, if smaller, the stored one;
/// with rANS, a block whose tables are more than an eighth of its rANS form is also coded as zstd
/// and the smaller form kept.
void put_block(ByteWriter& w, std::span<const std::uint8_t> raw, const EntropyOptions& options,
               std::span<const std::uint8_t> base, const std::uint8_t* map, int n_ctx, EntropyScratch& scratch);

/// Decodes one block of exactly out.size() bytes into out, the contexts given by base (empty or
/// out.size() entries) and map (nullptr or 256 entries) as above. Returns "" or what is wrong.
std::string get_block(ByteReader& r, std::span<std::uint8_t> out, std::span<const std::uint8_t> base,
                      const std::uint8_t* map, int n_ctx);

}  // namespace fovea::codec::detail
