// ElasticFusion .klg logs: reader and writer (see datasets.hpp). Layout as in ElasticFusion's
// RawLogReader and Logger2: int32 count, then per frame int64 µs, int32 depth bytes, int32 colour
// bytes, depth payload, colour payload; little-endian (the machines that write them).
#include <zlib.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>

#include "fovea/server/capture/datasets.hpp"
#include "image_io.hpp"

namespace fovea::server::capture {

namespace {

struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};
using FilePtr = std::unique_ptr<std::FILE, FileCloser>;

bool read_exact(std::FILE* f, void* dst, std::size_t n) { return std::fread(dst, 1, n, f) == n; }

}  // namespace

Intrinsics klg_default_intrinsics() {
  Intrinsics k;
  k.fx = k.fy = 528.0;
  k.cx = 320.0;
  k.cy = 240.0;
  return k;
}

struct KlgSource::Impl {
  std::string path;
  DatasetOptions options;
  Intrinsics intrinsics;
  double depth_scale = 1000.0;
  FilePtr file;
  struct Entry {
    std::int64_t t_us;
    std::int32_t depth_bytes, colour_bytes;
    long offset;  ///< of the depth payload
  };
  std::vector<Entry> entries;
  std::size_t cursor = 0;
  std::vector<unsigned char> depth_buf, colour_buf;
  std::vector<std::uint16_t> depth_raw;
  std::vector<std::uint8_t> rgb_scratch;

  std::size_t pixels() const {
    return static_cast<std::size_t>(intrinsics.width) * static_cast<std::size_t>(intrinsics.height);
  }

  /// Walks every frame header once: the structure is checked before the first frame is handed out.
  void index_file() {
    std::int32_t count = 0;
    if (!read_exact(file.get(), &count, 4)) throw_input_error(path, "too short for a .klg header");
    if (count < 0) throw_input_error(path, "negative frame count " + std::to_string(count) + " in the header");
    std::error_code ec;
    const auto size = std::filesystem::file_size(path, ec);
    if (ec) throw_input_error(path, "cannot stat file: " + ec.message());
    const std::size_t max_depth = compressBound(static_cast<uLong>(pixels() * 2));
    const std::size_t max_colour = pixels() * 3 * 2 + 65536;  // raw, or a JPEG (never near twice raw)
    long pos = 4;
    for (std::int32_t i = 0; i < count; ++i) {
      const std::string fw = "frame " + std::to_string(i) + " (byte " + std::to_string(pos) + ")";
      unsigned char hdr[16];
      if (!read_exact(file.get(), hdr, 16))
        throw_input_error(path,
                          "truncated: the header says " + std::to_string(count) + " frames, " + fw + " has no header");
      Entry e;
      std::memcpy(&e.t_us, hdr, 8);
      std::memcpy(&e.depth_bytes, hdr + 8, 4);
      std::memcpy(&e.colour_bytes, hdr + 12, 4);
      if (e.depth_bytes <= 0 || static_cast<std::size_t>(e.depth_bytes) > max_depth)
        throw_input_error(path, fw + ": depth size " + std::to_string(e.depth_bytes) + " bytes is impossible for " +
                                    std::to_string(intrinsics.width) + "x" + std::to_string(intrinsics.height) +
                                    " (is source.width/height right?)");
      if (e.colour_bytes < 0 || static_cast<std::size_t>(e.colour_bytes) > max_colour)
        throw_input_error(path, fw + ": colour size " + std::to_string(e.colour_bytes) + " bytes is impossible");
      e.offset = pos + 16;
      const long next = e.offset + e.depth_bytes + e.colour_bytes;
      if (static_cast<std::uintmax_t>(next) > size)
        throw_input_error(path, "truncated: " + fw + " needs " + std::to_string(next) + " bytes, the file has " +
                                    std::to_string(size));
      if (std::fseek(file.get(), next, SEEK_SET) != 0) throw_input_error(path, "cannot seek to " + fw);
      entries.push_back(e);
      pos = next;
    }
    if (static_cast<std::uintmax_t>(pos) != size)
      throw_input_error(path, std::to_string(size - static_cast<std::uintmax_t>(pos)) + " bytes after the " +
                                  std::to_string(count) + " frames the header announces");
  }
};

KlgSource::KlgSource(const std::string& path, const DatasetOptions& options) : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.path = path;
  s.options = options;
  s.intrinsics = klg_default_intrinsics();
  s.intrinsics.width = options.width;
  s.intrinsics.height = options.height;
  options.intrinsics.apply(s.intrinsics);
  validate_intrinsics(s.intrinsics, "source");
  s.depth_scale = options.depth_scale > 0 ? options.depth_scale : 1000.0;
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw_input_error(path, "no such file");
  s.file.reset(std::fopen(path.c_str(), "rb"));
  if (!s.file) throw_input_error(path, "cannot open file");
  s.index_file();
}

KlgSource::~KlgSource() = default;

bool KlgSource::read(Frame& out) {
  Impl& s = *impl_;
  if (s.cursor >= s.entries.size()) return false;
  const std::size_t pos = s.cursor++;
  const Impl::Entry& e = s.entries[pos];
  if (pos > 0 && e.t_us < s.entries[pos - 1].t_us)
    throw_frame_error(s.path, pos,
                      "timestamp " + std::to_string(e.t_us) + " us goes backwards (frame " + std::to_string(pos - 1) +
                          " has " + std::to_string(s.entries[pos - 1].t_us) + " us)");
  const std::size_t px = s.pixels();
  s.depth_buf.resize(static_cast<std::size_t>(e.depth_bytes));
  s.colour_buf.resize(static_cast<std::size_t>(e.colour_bytes));
  if (std::fseek(s.file.get(), e.offset, SEEK_SET) != 0 ||
      !read_exact(s.file.get(), s.depth_buf.data(), s.depth_buf.size()) ||
      !read_exact(s.file.get(), s.colour_buf.data(), s.colour_buf.size()))
    throw_input_error(s.path, "frame " + std::to_string(pos) + ": read failed");

  s.depth_raw.resize(px);
  if (s.depth_buf.size() == px * 2) {
    std::memcpy(s.depth_raw.data(), s.depth_buf.data(), px * 2);
  } else {
    uLongf len = static_cast<uLongf>(px * 2);
    const int rc = uncompress(reinterpret_cast<Bytef*>(s.depth_raw.data()), &len, s.depth_buf.data(),
                              static_cast<uLong>(s.depth_buf.size()));
    const std::string size_hint =
        " (the log does not store its image size: is source.width x height = " + std::to_string(s.intrinsics.width) +
        "x" + std::to_string(s.intrinsics.height) + " right?)";
    if (rc == Z_BUF_ERROR)
      throw_frame_error(s.path, pos,
                        "depth decompresses to more than " + std::to_string(px * 2) + " bytes" + size_hint);
    if (rc != Z_OK) throw_frame_error(s.path, pos, "depth is not valid zlib data");
    if (len != px * 2)
      throw_frame_error(s.path, pos,
                        "depth decompresses to " + std::to_string(len) + " bytes, " +
                            std::to_string(s.intrinsics.width) + "x" + std::to_string(s.intrinsics.height) + " needs " +
                            std::to_string(px * 2) + size_hint);
  }
  if (s.colour_buf.empty()) {
    s.rgb_scratch.assign(px * 3, 0);
  } else if (s.colour_buf.size() == px * 3) {
    s.rgb_scratch.assign(s.colour_buf.begin(), s.colour_buf.end());
  } else {
    int w = 0, h = 0;
    std::string err;
    if (!image_io::decode_jpeg(s.colour_buf.data(), s.colour_buf.size(), s.rgb_scratch, w, h, err))
      throw_frame_error(s.path, pos, err);
    if (w != s.intrinsics.width || h != s.intrinsics.height)
      throw_frame_error(s.path, pos,
                        "colour image is " + std::to_string(w) + "x" + std::to_string(h) + " but depth is " +
                            std::to_string(s.intrinsics.width) + "x" + std::to_string(s.intrinsics.height));
  }
  out.index = pos;
  out.timestamp_ns = e.t_us * 1000;
  out.intrinsics = s.intrinsics;
  out.resize_buffers();
  std::swap(out.rgb, s.rgb_scratch);
  const float inv = static_cast<float>(1.0 / s.depth_scale);
  for (std::size_t i = 0; i < px; ++i) out.depth_m[i] = static_cast<float>(s.depth_raw[i]) * inv;
  out.T_world_camera.reset();
  out.origin = s.path;
  return true;
}

void KlgSource::rewind() { impl_->cursor = 0; }

SourceInfo KlgSource::info() const {
  SourceInfo i;
  i.type = "klg";
  i.description = impl_->path;
  i.intrinsics = impl_->intrinsics;
  const auto& en = impl_->entries;
  i.rate_hz = en.size() > 1 && en.back().t_us > en.front().t_us
                  ? 1e6 * static_cast<double>(en.size() - 1) / static_cast<double>(en.back().t_us - en.front().t_us)
                  : 30.0;
  i.frame_count = en.size();
  return i;
}

KlgWriter::KlgWriter(const std::string& path, int width, int height) : KlgWriter(path, width, height, Options{}) {}

KlgWriter::KlgWriter(const std::string& path, int width, int height, const Options& options)
    : path_(path), width_(width), height_(height), options_(options) {
  if (width <= 0 || height <= 0) throw std::invalid_argument("KlgWriter: image size must be positive");
  if (options.jpeg_quality < 1 || options.jpeg_quality > 100)
    throw std::invalid_argument("KlgWriter: jpeg_quality must be in 1..100");
  file_ = std::fopen(path.c_str(), "wb");
  if (!file_) throw_input_error(path, "cannot create file");
  const std::int32_t zero = 0;
  if (std::fwrite(&zero, 4, 1, file_) != 1) {
    std::fclose(file_);
    file_ = nullptr;
    throw_input_error(path, "write failed");
  }
}

KlgWriter::~KlgWriter() {
  if (file_) {
    try {
      close();
    } catch (...) {
    }
  }
}

void KlgWriter::write(const Frame& f) {
  if (!file_) throw std::logic_error("KlgWriter::write after close");
  if (f.width() != width_ || f.height() != height_ || f.depth_m.size() != f.pixels() || f.rgb.size() != 3 * f.pixels())
    throw std::invalid_argument("KlgWriter::write: frame is not " + std::to_string(width_) + "x" +
                                std::to_string(height_) + " with full buffers");
  if (count_ >= static_cast<std::uint64_t>(std::numeric_limits<std::int32_t>::max()))
    throw_input_error(path_, "too many frames for a .klg log");
  const std::size_t px = f.pixels();
  std::vector<std::uint16_t> mm(px);
  for (std::size_t i = 0; i < px; ++i) {
    const float d = f.depth_m[i];
    const double v = (d > 0.f && std::isfinite(d)) ? std::nearbyint(static_cast<double>(d) * 1000.0) : 0.0;
    mm[i] = v > 65535.0 ? 0 : static_cast<std::uint16_t>(v);
  }
  const unsigned char* depth_ptr = reinterpret_cast<const unsigned char*>(mm.data());
  std::size_t depth_bytes = px * 2;
  if (options_.compress_depth) {
    uLongf len = compressBound(static_cast<uLong>(px * 2));
    scratch_.resize(len);
    if (compress2(scratch_.data(), &len, depth_ptr, static_cast<uLong>(px * 2), Z_BEST_SPEED) != Z_OK)
      throw std::runtime_error("KlgWriter: zlib compress2 failed");
    // A compressed payload of exactly the raw size would read back as raw; it cannot happen for
    // compressible depth, but keep the reader's rule unambiguous.
    if (len != px * 2) {
      depth_ptr = scratch_.data();
      depth_bytes = len;
    }
  }
  std::vector<std::uint8_t> jpeg;
  const std::uint8_t* colour_ptr = f.rgb.data();
  std::size_t colour_bytes = px * 3;
  if (options_.jpeg_colour) {
    std::string err;
    if (!image_io::encode_jpeg(f.rgb.data(), width_, height_, options_.jpeg_quality, jpeg, err))
      throw std::runtime_error("KlgWriter: " + err);
    if (jpeg.size() != px * 3) {
      colour_ptr = jpeg.data();
      colour_bytes = jpeg.size();
    }
  }
  const std::int64_t t_us = (f.timestamp_ns + 500) / 1000;
  const std::int32_t db = static_cast<std::int32_t>(depth_bytes), cb = static_cast<std::int32_t>(colour_bytes);
  if (std::fwrite(&t_us, 8, 1, file_) != 1 || std::fwrite(&db, 4, 1, file_) != 1 ||
      std::fwrite(&cb, 4, 1, file_) != 1 || std::fwrite(depth_ptr, 1, depth_bytes, file_) != depth_bytes ||
      std::fwrite(colour_ptr, 1, colour_bytes, file_) != colour_bytes)
    throw_input_error(path_, "write failed at frame " + std::to_string(count_));
  ++count_;
}

void KlgWriter::close() {
  if (!file_) return;
  std::FILE* f = file_;
  file_ = nullptr;
  const std::int32_t n = static_cast<std::int32_t>(count_);
  const bool ok = std::fseek(f, 0, SEEK_SET) == 0 && std::fwrite(&n, 4, 1, f) == 1;
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) throw_input_error(path_, "cannot finish the .klg header");
}

std::uint64_t export_klg(FrameSource& source, const std::string& path, std::uint64_t n_frames) {
  const Intrinsics k = source.info().intrinsics;
  KlgWriter writer(path, k.width, k.height);
  Frame f;
  std::uint64_t written = 0;
  while ((n_frames == 0 || written < n_frames) && source.read(f)) {
    if (f.width() != k.width || f.height() != k.height)
      throw_frame_error(f.origin.empty() ? path : f.origin, f.index, "frame size differs from the source's");
    writer.write(f);
    ++written;
  }
  writer.close();
  return written;
}

}  // namespace fovea::server::capture
