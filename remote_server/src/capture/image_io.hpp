#pragma once
// Image files and JPEG buffers through OpenCV, kept to one translation unit (image_io.cpp) so that no
// other file of the capture module parses OpenCV's headers. Internal to fovea_server_core.
#include <cstdint>
#include <string>
#include <vector>

namespace fovea::server::capture::image_io {

/// 8-bit colour image of any format OpenCV reads (PNG, JPEG, ...) as RGB (grey and BGRA converted).
/// Returns false when the file cannot be read or decoded; `error` then says why.
bool read_rgb(const std::string& path, std::vector<std::uint8_t>& rgb, int& width, int& height, std::string& error);

/// 16-bit single-channel PNG (depth). Returns false with `error` set for a missing/undecodable file
/// or an image that is not 16-bit single channel.
bool read_u16(const std::string& path, std::vector<std::uint16_t>& data, int& width, int& height, std::string& error);

/// Lossless PNG writers; false with `error` on failure.
bool write_rgb_png(const std::string& path, const std::uint8_t* rgb, int width, int height, std::string& error);
bool write_u16_png(const std::string& path, const std::uint16_t* data, int width, int height, std::string& error);

/// JPEG of 3-channel bytes taken as they are (no channel swap, as Logger2 writes .klg colour).
bool encode_jpeg(const std::uint8_t* pixels3, int width, int height, int quality, std::vector<std::uint8_t>& out,
                 std::string& error);
/// Decodes a JPEG into 3-channel bytes as stored (no channel swap); false with `error` on failure.
bool decode_jpeg(const std::uint8_t* data, std::size_t size, std::vector<std::uint8_t>& pixels3, int& width,
                 int& height, std::string& error);

}  // namespace fovea::server::capture::image_io
