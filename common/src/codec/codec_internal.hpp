#pragma once
// Per-codec factories and payload decoders, used only by the registry (codec.cpp).
#include <memory>
#include <span>
#include <string>

#include "fovea/common/codec/codec.hpp"

namespace fovea::codec::detail {

using Params = std::vector<std::pair<std::string, std::string>>;

std::unique_ptr<Codec> make_raw(const Params& params, const std::string& where);
/// Decodes a payload of `count` points into out; returns an error message or "".
std::string decode_raw(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count, Cloud& out);

std::unique_ptr<Codec> make_pcl_octree(const Params& params, const std::string& where);
std::string decode_pcl_octree(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                              Cloud& out);

std::unique_ptr<Codec> make_fovea(const Params& params, const std::string& where);
std::string decode_fovea(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         const DecodeLimits& limits, Cloud& out);

std::unique_ptr<Codec> make_draco(const Params& params, const std::string& where);
std::string decode_draco(std::span<const std::uint8_t> payload, std::uint8_t version, std::uint32_t count,
                         Cloud& out);

}  // namespace fovea::codec::detail
