// The capture module's only OpenCV translation unit.
#include "image_io.hpp"

#include <cstring>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace fovea::server::capture::image_io {

namespace {

bool exists_or_say(const std::string& path, std::string& error) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    error = "no such file";
    return false;
  }
  return true;
}

}  // namespace

bool read_rgb(const std::string& path, std::vector<std::uint8_t>& rgb, int& width, int& height, std::string& error) {
  if (!exists_or_say(path, error)) return false;
  cv::Mat bgr;
  try {
    bgr = cv::imread(path, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    error = std::string("cannot decode image: ") + e.what();
    return false;
  }
  if (bgr.empty()) {
    error = "cannot decode image (not a readable PNG/JPEG)";
    return false;
  }
  if (bgr.depth() != CV_8U) {
    error = "colour image is not 8-bit";
    return false;
  }
  width = bgr.cols;
  height = bgr.rows;
  rgb.resize(static_cast<std::size_t>(width) * height * 3);
  cv::Mat out(height, width, CV_8UC3, rgb.data());
  cv::cvtColor(bgr, out, cv::COLOR_BGR2RGB);
  return true;
}

bool read_u16(const std::string& path, std::vector<std::uint16_t>& data, int& width, int& height, std::string& error) {
  if (!exists_or_say(path, error)) return false;
  cv::Mat m;
  try {
    m = cv::imread(path, cv::IMREAD_ANYDEPTH);
  } catch (const cv::Exception& e) {
    error = std::string("cannot decode image: ") + e.what();
    return false;
  }
  if (m.empty()) {
    error = "cannot decode image (not a readable PNG)";
    return false;
  }
  if (m.type() != CV_16UC1) {
    error = "depth image is not 16-bit single channel";
    return false;
  }
  width = m.cols;
  height = m.rows;
  data.resize(static_cast<std::size_t>(width) * height);
  for (int r = 0; r < height; ++r)
    std::memcpy(data.data() + static_cast<std::size_t>(r) * width, m.ptr<std::uint16_t>(r),
                width * sizeof(std::uint16_t));
  return true;
}

bool write_rgb_png(const std::string& path, const std::uint8_t* rgb, int width, int height, std::string& error) {
  cv::Mat in(height, width, CV_8UC3, const_cast<std::uint8_t*>(rgb));
  cv::Mat bgr;
  cv::cvtColor(in, bgr, cv::COLOR_RGB2BGR);
  try {
    // Compression 1: fast, still lossless.
    if (cv::imwrite(path, bgr, {cv::IMWRITE_PNG_COMPRESSION, 1})) return true;
  } catch (const cv::Exception& e) {
    error = e.what();
    return false;
  }
  error = "cannot write PNG";
  return false;
}

bool write_u16_png(const std::string& path, const std::uint16_t* data, int width, int height, std::string& error) {
  cv::Mat m(height, width, CV_16UC1, const_cast<std::uint16_t*>(data));
  try {
    if (cv::imwrite(path, m, {cv::IMWRITE_PNG_COMPRESSION, 1})) return true;
  } catch (const cv::Exception& e) {
    error = e.what();
    return false;
  }
  error = "cannot write PNG";
  return false;
}

bool encode_jpeg(const std::uint8_t* pixels3, int width, int height, int quality, std::vector<std::uint8_t>& out,
                 std::string& error) {
  cv::Mat m(height, width, CV_8UC3, const_cast<std::uint8_t*>(pixels3));
  try {
    if (cv::imencode(".jpg", m, out, {cv::IMWRITE_JPEG_QUALITY, quality})) return true;
  } catch (const cv::Exception& e) {
    error = e.what();
    return false;
  }
  error = "JPEG encoding failed";
  return false;
}

bool decode_jpeg(const std::uint8_t* data, std::size_t size, std::vector<std::uint8_t>& pixels3, int& width,
                 int& height, std::string& error) {
  if (size == 0 || size > static_cast<std::size_t>(INT32_MAX)) {
    error = "empty colour image";
    return false;
  }
  cv::Mat m;
  try {
    const cv::Mat buf(1, static_cast<int>(size), CV_8UC1, const_cast<std::uint8_t*>(data));
    m = cv::imdecode(buf, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    error = std::string("cannot decode JPEG: ") + e.what();
    return false;
  }
  if (m.empty() || m.type() != CV_8UC3) {
    error = "cannot decode JPEG colour image";
    return false;
  }
  width = m.cols;
  height = m.rows;
  pixels3.resize(static_cast<std::size_t>(width) * height * 3);
  for (int r = 0; r < height; ++r)
    std::memcpy(pixels3.data() + static_cast<std::size_t>(r) * width * 3, m.ptr<std::uint8_t>(r),
                static_cast<std::size_t>(width) * 3);
  return true;
}

}  // namespace fovea::server::capture::image_io
