// 7-Scenes `frames` layout reader (see datasets.hpp).
#include <cmath>
#include <filesystem>
#include <map>
#include <regex>

#include "dataset_common.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "image_io.hpp"
#include "prefetch.hpp"

namespace fovea::server::capture {

namespace fs = std::filesystem;

namespace {

struct Entry {
  std::uint64_t number = 0;  ///< NNNNNN of the file names
  std::string colour, depth, pose;
};

std::string frame_stem(const std::string& dir, std::uint64_t n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "frame-%06llu", static_cast<unsigned long long>(n));
  return (fs::path(dir) / buf).string();
}

Intrinsics read_camera_intrinsics(const std::string& path) {
  const std::string text = detail::read_text_file(path);
  const auto tok = detail::split_ws(text);
  if (tok.size() != 9)
    throw_input_error(path, "expected a 3x3 matrix (9 numbers), found " + std::to_string(tok.size()));
  double K[9];
  for (int i = 0; i < 9; ++i)
    if (!detail::parse_double(tok[i], K[i])) throw_input_error(path, "'" + std::string(tok[i]) + "' is not a number");
  if (std::abs(K[1]) > 1e-9 || std::abs(K[3]) > 1e-9 || std::abs(K[6]) > 1e-9 || std::abs(K[7]) > 1e-9 ||
      std::abs(K[8] - 1.0) > 1e-9)
    throw_input_error(path, "not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1]");
  Intrinsics k;
  k.fx = K[0];
  k.cx = K[2];
  k.fy = K[4];
  k.cy = K[5];
  return k;
}

}  // namespace

struct FramesSource::Impl {
  std::string dir;
  DatasetOptions options;
  std::vector<Entry> entries;
  Intrinsics intrinsics;
  bool has_poses = false;
  double depth_scale = 1000.0;
  Eigen::Isometry3d R_up = Eigen::Isometry3d::Identity();
  std::unique_ptr<detail::Prefetcher> prefetch;

  /// Decodes frame `pos` (thread-safe: called by the prefetch workers).
  void load(std::size_t pos, Frame& out) const;

  void scan() {
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) throw_input_error(dir, "no such directory");
    static const std::regex name_re(R"(frame-(\d{1,12})\.(color\.png|color\.jpg|depth\.png|pose\.txt))");
    std::map<std::uint64_t, Entry> by_number;
    for (const auto& de : fs::directory_iterator(dir, ec)) {
      const std::string name = de.path().filename().string();
      std::smatch m;
      if (!std::regex_match(name, m, name_re)) continue;
      const std::uint64_t n = std::stoull(m[1].str());
      Entry& e = by_number[n];
      e.number = n;
      const std::string kind = m[2].str();
      std::string& slot = kind == "depth.png" ? e.depth : kind == "pose.txt" ? e.pose : e.colour;
      if (!slot.empty())
        throw_input_error(de.path().string(), "frame " + std::to_string(n) + " has two colour images (.png and .jpg)");
      slot = de.path().string();
    }
    if (ec) throw_input_error(dir, "cannot list directory: " + ec.message());
    if (by_number.empty()) throw_input_error(dir, "no frame-NNNNNN.color/.depth files (7-Scenes layout)");
    std::size_t poses = 0;
    std::uint64_t expect = by_number.begin()->first;
    for (auto& [n, e] : by_number) {
      if (n != expect)
        throw_input_error(frame_stem(dir, expect) + ".*", "frame " + std::to_string(expect) + " is missing (frame " +
                                                              std::to_string(expect - 1) + " is followed by " +
                                                              std::to_string(n) + ")");
      ++expect;
      if (e.colour.empty())
        throw_input_error(frame_stem(dir, n) + ".color.{png,jpg}",
                          "missing colour image of frame " + std::to_string(n));
      if (e.depth.empty())
        throw_input_error(frame_stem(dir, n) + ".depth.png", "missing depth image of frame " + std::to_string(n));
      if (!e.pose.empty()) ++poses;
      entries.push_back(e);
    }
    if (poses > 0 && poses < entries.size()) {
      for (const Entry& e : entries)
        if (e.pose.empty())
          throw_input_error(frame_stem(dir, e.number) + ".pose.txt",
                            "missing pose of frame " + std::to_string(e.number) + " (other frames have poses)");
    }
    has_poses = poses > 0;
  }

  Eigen::Isometry3d read_pose(const Entry& e) const {
    std::string text;
    try {
      text = detail::read_text_file(e.pose);
    } catch (const InputError&) {
      throw_frame_error(e.pose, e.number, "cannot read pose file");
    }
    const auto tok = detail::split_ws(text);
    if (tok.size() != 16)
      throw_frame_error(e.pose, e.number, "expected a 4x4 matrix (16 numbers), found " + std::to_string(tok.size()));
    Eigen::Matrix4d m;
    for (int i = 0; i < 16; ++i) {
      double v = 0;
      if (!detail::parse_double(tok[i], v))
        throw_frame_error(e.pose, e.number, "'" + std::string(tok[i]) + "' is not a number");
      m(i / 4, i % 4) = v;
    }
    return R_up * rigid_from_matrix(m, e.pose, e.number);
  }
};

FramesSource::FramesSource(const std::string& dir, const DatasetOptions& options) : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.dir = dir;
  s.options = options;
  s.R_up = up_axis_rotation(options.up_axis, "source.dataset_up_axis");
  if (!(options.rate_hz > 0)) throw_input_error("source.rate_hz", "must be > 0");
  s.depth_scale = options.depth_scale > 0 ? options.depth_scale : 1000.0;
  s.scan();
  const std::string kpath = (fs::path(dir) / "camera-intrinsics.txt").string();
  if (fs::exists(kpath)) {
    s.intrinsics = read_camera_intrinsics(kpath);
  } else {
    s.intrinsics.fx = s.intrinsics.fy = 585.0;  // 7-Scenes' published Kinect intrinsics
    s.intrinsics.cx = 320.0;
    s.intrinsics.cy = 240.0;
  }
  options.intrinsics.apply(s.intrinsics);
  // The image size is that of the first depth image; every frame must match it.
  int w = 0, h = 0;
  std::string err;
  std::vector<std::uint16_t> first;
  if (!image_io::read_u16(s.entries.front().depth, first, w, h, err))
    throw_input_error(s.entries.front().depth, "frame " + std::to_string(s.entries.front().number) + ": " + err);
  s.intrinsics.width = w;
  s.intrinsics.height = h;
  validate_intrinsics(s.intrinsics, kpath);
  s.prefetch = std::make_unique<detail::Prefetcher>(s.entries.size(), options.decode_threads,
                                                    [&s](std::size_t pos, Frame& f) { s.load(pos, f); });
}

FramesSource::~FramesSource() = default;

void FramesSource::Impl::load(std::size_t pos, Frame& out) const {
  thread_local std::vector<std::uint16_t> raw_depth;
  thread_local std::vector<std::uint8_t> rgb_scratch;
  const Entry& e = entries[pos];
  int dw = 0, dh = 0, cw = 0, ch = 0;
  std::string err;
  if (!image_io::read_u16(e.depth, raw_depth, dw, dh, err)) throw_frame_error(e.depth, e.number, err);
  if (!image_io::read_rgb(e.colour, rgb_scratch, cw, ch, err)) throw_frame_error(e.colour, e.number, err);
  if (cw != dw || ch != dh)
    throw_frame_error(e.colour, e.number,
                      "colour image is " + std::to_string(cw) + "x" + std::to_string(ch) + " but depth image " +
                          e.depth + " is " + std::to_string(dw) + "x" + std::to_string(dh));
  if (dw != intrinsics.width || dh != intrinsics.height)
    throw_frame_error(e.depth, e.number,
                      "image is " + std::to_string(dw) + "x" + std::to_string(dh) + ", the sequence's is " +
                          std::to_string(intrinsics.width) + "x" + std::to_string(intrinsics.height));
  std::optional<Eigen::Isometry3d> pose;
  if (has_poses) pose = read_pose(e);

  out.index = pos;
  out.timestamp_ns =
      detail::round_to_us(static_cast<std::int64_t>(std::llround(static_cast<double>(pos) * 1e9 / options.rate_hz)));
  out.intrinsics = intrinsics;
  out.resize_buffers();
  std::swap(out.rgb, rgb_scratch);
  const float inv = static_cast<float>(1.0 / depth_scale);
  for (std::size_t i = 0; i < raw_depth.size(); ++i) {
    const std::uint16_t r = raw_depth[i];
    out.depth_m[i] = (r == 0 || r == 65535) ? 0.f : static_cast<float>(r) * inv;
  }
  out.T_world_camera = pose;
  out.origin = e.colour;
}

bool FramesSource::read(Frame& out) { return impl_->prefetch->next(out); }

std::uint64_t FramesSource::skip(std::uint64_t n) { return impl_->prefetch->skip(n); }

void FramesSource::rewind() { impl_->prefetch->rewind(); }

SourceInfo FramesSource::info() const {
  SourceInfo i;
  i.type = "frames";
  i.description = impl_->dir;
  i.intrinsics = impl_->intrinsics;
  i.rate_hz = impl_->options.rate_hz;
  i.has_ground_truth = impl_->has_poses;
  i.frame_count = impl_->entries.size();
  return i;
}

std::uint64_t export_frames_dataset(FrameSource& source, const std::string& dir, std::uint64_t n_frames) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw_input_error(dir, "cannot create directory: " + ec.message());
  Frame f;
  std::vector<std::uint16_t> mm;
  std::uint64_t written = 0;
  auto write_text = [](const std::string& path, const std::string& text) {
    std::FILE* fp = std::fopen(path.c_str(), "wb");
    if (!fp) throw_input_error(path, "cannot create file");
    const bool ok = std::fwrite(text.data(), 1, text.size(), fp) == text.size();
    if (std::fclose(fp) != 0 || !ok) throw_input_error(path, "write failed");
  };
  while ((n_frames == 0 || written < n_frames) && source.read(f)) {
    if (f.intrinsics.has_distortion())
      throw_input_error(
          dir, "frame " + std::to_string(f.index) + " has lens distortion, which the 7-Scenes layout cannot hold");
    const std::string stem = frame_stem(dir, written);
    std::string err;
    if (!image_io::write_rgb_png(stem + ".color.png", f.rgb.data(), f.width(), f.height(), err))
      throw_input_error(stem + ".color.png", err);
    mm.resize(f.pixels());
    for (std::size_t i = 0; i < mm.size(); ++i) {
      const float d = f.depth_m[i];
      const double v = (d > 0.f && std::isfinite(d)) ? std::nearbyint(static_cast<double>(d) * 1000.0) : 0.0;
      mm[i] = v >= 65535.0 ? 0 : static_cast<std::uint16_t>(v);
    }
    if (!image_io::write_u16_png(stem + ".depth.png", mm.data(), f.width(), f.height(), err))
      throw_input_error(stem + ".depth.png", err);
    if (f.T_world_camera) {
      const Eigen::Matrix4d m = f.T_world_camera->matrix();
      std::string text;
      char buf[64];
      for (int r = 0; r < 4; ++r) {
        for (int c = 0; c < 4; ++c) {
          std::snprintf(buf, sizeof buf, "%.17g%c", m(r, c), c == 3 ? '\n' : ' ');
          text += buf;
        }
      }
      write_text(stem + ".pose.txt", text);
    }
    if (written == 0) {
      const Intrinsics& k = f.intrinsics;
      char buf[256];
      std::snprintf(buf, sizeof buf, "%.17g 0 %.17g\n0 %.17g %.17g\n0 0 1\n", k.fx, k.cx, k.fy, k.cy);
      write_text((fs::path(dir) / "camera-intrinsics.txt").string(), buf);
    }
    ++written;
  }
  return written;
}

}  // namespace fovea::server::capture
