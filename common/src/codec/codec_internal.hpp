#pragma once
// The codec registry's row type and each codec's two entry points (factory, payload decoder); the
// table itself is kCodecs in codec.cpp, the only place that lists the codecs.
// Owns: the signatures a codec implements. Thread-safety: factories and decoders are reentrant.
#include <memory>
#include <span>
#include <string>

#include "fovea/common/bytes.hpp"
#include "fovea/common/codec/codec.hpp"

namespace fovea::codec::detail {

using bytes::ByteReader;
using bytes::ByteWriter;
using Params = std::vector<std::pair<std::string, std::string>>;

/// Builds the codec from its settings; throws InputError naming `where` for a bad setting.
using MakeFn = std::unique_ptr<Codec> (*)(const Params& params, const std::string& where);
/// Decodes a payload of `count` points (count > 0; the envelope is already checked) into out;
/// returns "" or what is wrong with the bytes. Never throws on bad bytes.
using DecodeFn = std::string (*)(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                                 const DecodeLimits& limits, Cloud& out);

/// One row of the registry.
struct CodecEntry {
  CodecId id;
  const char* name;  ///< as in profiles' `codec:` and --codec
  MakeFn make;
  DecodeFn decode;
};

std::unique_ptr<Codec> make_raw(const Params& params, const std::string& where);
std::string decode_raw(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                       const DecodeLimits& limits, Cloud& out);

std::unique_ptr<Codec> make_pcl_octree(const Params& params, const std::string& where);
std::string decode_pcl_octree(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                              const DecodeLimits& limits, Cloud& out);

std::unique_ptr<Codec> make_draco(const Params& params, const std::string& where);
std::string decode_draco(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         const DecodeLimits& limits, Cloud& out);

std::unique_ptr<Codec> make_fovea(const Params& params, const std::string& where);
std::string decode_fovea(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         const DecodeLimits& limits, Cloud& out);

}  // namespace fovea::codec::detail
