// TUM RGB-D layout: reader and exporter (see datasets.hpp).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "dataset_common.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "image_io.hpp"
#include "prefetch.hpp"

namespace fovea::server::capture {

namespace fs = std::filesystem;

namespace {

struct Stamped {
  std::int64_t t_ns = 0;
  std::string path;  ///< absolute (dir joined)
  std::size_t line = 0;
};

struct GroundTruth {
  std::int64_t t_ns;
  Eigen::Vector3d t;
  Eigen::Quaterniond q;
};

std::string line_where(const std::string& file, std::size_t line) { return file + ": line " + std::to_string(line); }

/// Lines of a TUM list file without comments and blank lines, with their 1-based numbers.
template <typename F>
void for_each_line(const std::string& path, F&& f) {
  const std::string text = detail::read_text_file(path);
  std::size_t start = 0, number = 0;
  while (start <= text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    ++number;
    std::string_view line(text.data() + start, end - start);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    const auto tok = detail::split_ws(line);
    if (!tok.empty() && tok[0][0] != '#') f(tok, number);
    start = end + 1;
  }
}

std::vector<Stamped> read_image_list(const std::string& dir, const std::string& name) {
  const std::string path = (fs::path(dir) / name).string();
  if (!fs::exists(path)) throw_input_error(path, "missing (a TUM dataset has rgb.txt and depth.txt)");
  std::vector<Stamped> out;
  for_each_line(path, [&](const std::vector<std::string_view>& tok, std::size_t line) {
    if (tok.size() < 2) throw_input_error(line_where(path, line), "expected 'timestamp filename'");
    Stamped s;
    if (!detail::parse_timestamp_ns(tok[0], s.t_ns))
      throw_input_error(line_where(path, line), "'" + std::string(tok[0]) + "' is not a timestamp in seconds");
    if (!out.empty() && s.t_ns < out.back().t_ns)
      throw_input_error(line_where(path, line), "timestamp " + std::string(tok[0]) + " goes backwards (line " +
                                                    std::to_string(out.back().line) + " is later)");
    s.path = (fs::path(dir) / std::string(tok[1])).string();
    s.line = line;
    out.push_back(std::move(s));
  });
  if (out.empty()) throw_input_error(path, "lists no images");
  return out;
}

std::vector<GroundTruth> read_ground_truth(const std::string& path) {
  std::vector<GroundTruth> out;
  std::size_t last_line = 0;
  for_each_line(path, [&](const std::vector<std::string_view>& tok, std::size_t line) {
    if (tok.size() != 8) throw_input_error(line_where(path, line), "expected 'timestamp tx ty tz qx qy qz qw'");
    GroundTruth g;
    if (!detail::parse_timestamp_ns(tok[0], g.t_ns))
      throw_input_error(line_where(path, line), "'" + std::string(tok[0]) + "' is not a timestamp in seconds");
    double v[7];
    for (int i = 0; i < 7; ++i)
      if (!detail::parse_double(tok[i + 1], v[i]))
        throw_input_error(line_where(path, line), "'" + std::string(tok[i + 1]) + "' is not a number");
    if (!out.empty() && g.t_ns < out.back().t_ns)
      throw_input_error(line_where(path, line), "timestamp " + std::string(tok[0]) + " goes backwards (line " +
                                                    std::to_string(last_line) + " is later)");
    g.t = {v[0], v[1], v[2]};
    g.q = Eigen::Quaterniond(v[6], v[3], v[4], v[5]);
    const double n = g.q.norm();
    if (std::abs(n - 1.0) > 1e-3)
      throw_input_error(line_where(path, line),
                        "pose is not a rigid transform: quaternion norm " + std::to_string(n) + " is not 1");
    g.q.normalize();
    out.push_back(g);
    last_line = line;
  });
  return out;
}

}  // namespace

struct TumSource::Impl {
  std::string dir;
  DatasetOptions options;
  struct Item {
    Stamped colour, depth;
    std::optional<Eigen::Isometry3d> pose;
  };
  std::vector<Item> items;
  Intrinsics intrinsics;
  double depth_scale = 5000.0;
  bool has_gt = false;
  std::unique_ptr<detail::Prefetcher> prefetch;

  void load(std::size_t pos, Frame& out) const;

  /// associate.py: every pair closer than the tolerance, closest first, each image used once.
  void associate(const std::vector<Stamped>& rgb, const std::vector<Stamped>& depth) {
    const std::int64_t tol = static_cast<std::int64_t>(std::llround(options.max_time_difference_s * 1e9));
    struct Cand {
      std::int64_t diff;
      std::size_t d, c;
    };
    std::vector<Cand> cands;
    std::size_t lo = 0;
    for (std::size_t d = 0; d < depth.size(); ++d) {
      while (lo < rgb.size() && rgb[lo].t_ns < depth[d].t_ns - tol) ++lo;
      for (std::size_t c = lo; c < rgb.size() && rgb[c].t_ns < depth[d].t_ns + tol; ++c) {
        const std::int64_t diff = std::llabs(rgb[c].t_ns - depth[d].t_ns);
        if (diff < tol || (tol == 0 && diff == 0)) cands.push_back({diff, d, c});
      }
    }
    std::stable_sort(cands.begin(), cands.end(), [](const Cand& a, const Cand& b) { return a.diff < b.diff; });
    std::vector<char> used_d(depth.size(), 0), used_c(rgb.size(), 0);
    std::vector<std::pair<std::size_t, std::size_t>> pairs;
    for (const Cand& k : cands) {
      if (used_d[k.d] || used_c[k.c]) continue;
      used_d[k.d] = used_c[k.c] = 1;
      pairs.emplace_back(k.d, k.c);
    }
    std::sort(pairs.begin(), pairs.end());
    for (const auto& [d, c] : pairs) items.push_back({rgb[c], depth[d], std::nullopt});
  }

  void attach_ground_truth(const std::vector<GroundTruth>& gt, const Eigen::Isometry3d& R_up) {
    if (gt.empty()) return;
    const std::int64_t tol = static_cast<std::int64_t>(std::llround(options.max_time_difference_s * 1e9));
    for (Item& it : items) {
      const std::int64_t t = it.depth.t_ns;
      if (t < gt.front().t_ns - tol || t > gt.back().t_ns + tol) continue;
      auto hi =
          std::lower_bound(gt.begin(), gt.end(), t, [](const GroundTruth& g, std::int64_t v) { return g.t_ns < v; });
      Eigen::Vector3d p;
      Eigen::Quaterniond q;
      if (hi == gt.begin()) {
        p = hi->t, q = hi->q;
      } else if (hi == gt.end()) {
        p = gt.back().t, q = gt.back().q;
      } else {
        const GroundTruth& a = *(hi - 1);
        const GroundTruth& b = *hi;
        const double s =
            b.t_ns == a.t_ns ? 0.0 : static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
        p = (1 - s) * a.t + s * b.t;
        q = a.q.slerp(s, b.q);
        if (s == 0.0) q = a.q;
        if (s == 1.0) q = b.q;
      }
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = q.toRotationMatrix();
      T.translation() = p;
      it.pose = R_up * T;
      has_gt = true;
    }
  }
};

TumSource::TumSource(const std::string& dir, const DatasetOptions& options) : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.dir = dir;
  s.options = options;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw_input_error(dir, "no such directory");
  if (!(options.max_time_difference_s >= 0)) throw_input_error("source.tum_max_time_difference_s", "must be >= 0");
  const Eigen::Isometry3d R_up = up_axis_rotation(options.up_axis, "source.dataset_up_axis");
  s.depth_scale = options.depth_scale > 0 ? options.depth_scale : 5000.0;
  const auto rgb = read_image_list(dir, "rgb.txt");
  const auto depth = read_image_list(dir, "depth.txt");
  s.associate(rgb, depth);
  if (s.items.empty())
    throw_input_error(dir, "no colour/depth pairs within " + std::to_string(options.max_time_difference_s) +
                               " s of each other (rgb.txt and depth.txt do not overlap in time)");
  const std::string gt_path = (fs::path(dir) / "groundtruth.txt").string();
  if (fs::exists(gt_path)) s.attach_ground_truth(read_ground_truth(gt_path), R_up);

  const std::string k_path = (fs::path(dir) / "intrinsics.txt").string();
  int w = 0, h = 0;
  std::string err;
  std::vector<std::uint16_t> first;
  if (!image_io::read_u16(s.items.front().depth.path, first, w, h, err))
    throw_input_error(s.items.front().depth.path, "frame 0: " + err);
  s.intrinsics.width = w;
  s.intrinsics.height = h;
  if (fs::exists(k_path)) {
    std::vector<double> v;
    for_each_line(k_path, [&](const std::vector<std::string_view>& tok, std::size_t line) {
      for (auto t : tok) {
        double x = 0;
        if (!detail::parse_double(t, x))
          throw_input_error(line_where(k_path, line), "'" + std::string(t) + "' is not a number");
        v.push_back(x);
      }
    });
    if (v.size() != 10)
      throw_input_error(
          k_path, "expected 'width height fx fy cx cy k1 k2 p1 p2', found " + std::to_string(v.size()) + " numbers");
    if (v[0] != w || v[1] != h)
      throw_input_error(k_path, "image size " + std::to_string(static_cast<long long>(v[0])) + "x" +
                                    std::to_string(static_cast<long long>(v[1])) + " differs from the depth images' " +
                                    std::to_string(w) + "x" + std::to_string(h));
    Intrinsics& k = s.intrinsics;
    k.fx = v[2], k.fy = v[3], k.cx = v[4], k.cy = v[5], k.k1 = v[6], k.k2 = v[7], k.p1 = v[8], k.p2 = v[9];
  }
  options.intrinsics.apply(s.intrinsics);
  validate_intrinsics(s.intrinsics, k_path);
  s.prefetch = std::make_unique<detail::Prefetcher>(s.items.size(), options.decode_threads,
                                                    [&s](std::size_t pos, Frame& f) { s.load(pos, f); });
}

TumSource::~TumSource() = default;

void TumSource::Impl::load(std::size_t pos, Frame& out) const {
  thread_local std::vector<std::uint16_t> raw_depth;
  thread_local std::vector<std::uint8_t> rgb_scratch;
  const Item& it = items[pos];
  int dw = 0, dh = 0, cw = 0, ch = 0;
  std::string err;
  if (!image_io::read_u16(it.depth.path, raw_depth, dw, dh, err)) throw_frame_error(it.depth.path, pos, err);
  if (!image_io::read_rgb(it.colour.path, rgb_scratch, cw, ch, err)) throw_frame_error(it.colour.path, pos, err);
  if (cw != dw || ch != dh)
    throw_frame_error(it.colour.path, pos,
                      "colour image is " + std::to_string(cw) + "x" + std::to_string(ch) + " but depth image " +
                          it.depth.path + " is " + std::to_string(dw) + "x" + std::to_string(dh));
  if (dw != intrinsics.width || dh != intrinsics.height)
    throw_frame_error(it.depth.path, pos,
                      "image is " + std::to_string(dw) + "x" + std::to_string(dh) + ", the sequence's is " +
                          std::to_string(intrinsics.width) + "x" + std::to_string(intrinsics.height));
  out.index = pos;
  out.timestamp_ns = it.depth.t_ns;
  out.intrinsics = intrinsics;
  out.resize_buffers();
  std::swap(out.rgb, rgb_scratch);
  const float inv = static_cast<float>(1.0 / depth_scale);
  for (std::size_t i = 0; i < raw_depth.size(); ++i) out.depth_m[i] = static_cast<float>(raw_depth[i]) * inv;
  out.T_world_camera = it.pose;
  out.origin = it.depth.path;
}

bool TumSource::read(Frame& out) { return impl_->prefetch->next(out); }

void TumSource::rewind() { impl_->prefetch->rewind(); }

SourceInfo TumSource::info() const {
  SourceInfo i;
  i.type = "tum";
  i.description = impl_->dir;
  i.intrinsics = impl_->intrinsics;
  const auto& items = impl_->items;
  i.rate_hz = items.size() > 1 && items.back().depth.t_ns > items.front().depth.t_ns
                  ? 1e9 * static_cast<double>(items.size() - 1) /
                        static_cast<double>(items.back().depth.t_ns - items.front().depth.t_ns)
                  : 30.0;
  i.has_ground_truth = impl_->has_gt;
  i.frame_count = items.size();
  return i;
}

std::uint16_t tum_depth_raw(float depth_m) {
  if (!(depth_m > 0.f) || !std::isfinite(depth_m)) return 0;
  const double raw = std::nearbyint(static_cast<double>(depth_m) * 5000.0);
  return raw > 65535.0 ? 0 : static_cast<std::uint16_t>(raw);
}

std::uint64_t export_tum_dataset(FrameSource& source, const std::string& dir, std::uint64_t n_frames) {
  const fs::path root(dir);
  std::error_code ec;
  if (fs::exists(root / "rgb.txt"))
    throw_input_error(dir, "already holds a dataset (rgb.txt); choose an empty directory");
  fs::create_directories(root / "rgb", ec);
  if (!ec) fs::create_directories(root / "depth", ec);
  if (ec) throw_input_error(dir, "cannot create directory: " + ec.message());

  std::string rgb_txt = "# color images\n# file: 'fovea export'\n# timestamp filename\n";
  std::string depth_txt = "# depth maps\n# file: 'fovea export'\n# timestamp filename\n";
  std::string gt_txt = "# ground truth trajectory\n# file: 'fovea export'\n# timestamp tx ty tz qx qy qz qw\n";
  std::string intrinsics_txt;
  bool any_pose = false;
  std::int64_t last_us = -1;
  std::vector<std::uint16_t> raw;
  Frame f;
  std::uint64_t written = 0;
  while ((n_frames == 0 || written < n_frames) && source.read(f)) {
    const std::int64_t us = detail::round_to_us(f.timestamp_ns) / 1000;
    if (us <= last_us)
      throw_frame_error(f.origin.empty() ? dir : f.origin, f.index,
                        "timestamp " + detail::format_timestamp_us(f.timestamp_ns) +
                            " s does not increase (export needs distinct microsecond timestamps)");
    if (f.timestamp_ns < 0) throw_frame_error(dir, f.index, "negative timestamp");
    last_us = us;
    const std::string stamp = detail::format_timestamp_us(f.timestamp_ns);
    const std::string rgb_rel = "rgb/" + stamp + ".png", depth_rel = "depth/" + stamp + ".png";
    std::string err;
    if (f.rgb.size() != 3 * f.pixels() || f.depth_m.size() != f.pixels())
      throw_frame_error(dir, f.index, "frame buffers do not match its image size");
    if (!image_io::write_rgb_png((root / rgb_rel).string(), f.rgb.data(), f.width(), f.height(), err))
      throw_input_error((root / rgb_rel).string(), err);
    raw.resize(f.pixels());
    for (std::size_t i = 0; i < raw.size(); ++i) raw[i] = tum_depth_raw(f.depth_m[i]);
    if (!image_io::write_u16_png((root / depth_rel).string(), raw.data(), f.width(), f.height(), err))
      throw_input_error((root / depth_rel).string(), err);
    rgb_txt += stamp + " " + rgb_rel + "\n";
    depth_txt += stamp + " " + depth_rel + "\n";
    if (f.T_world_camera) {
      any_pose = true;
      const Eigen::Vector3d t = f.T_world_camera->translation();
      const Eigen::Quaterniond q(f.T_world_camera->linear());
      char buf[256];
      std::snprintf(buf, sizeof buf, "%s %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", stamp.c_str(), t.x(), t.y(), t.z(),
                    q.x(), q.y(), q.z(), q.w());
      gt_txt += buf;
    }
    if (written == 0) {
      const Intrinsics& k = f.intrinsics;
      char buf[512];
      std::snprintf(buf, sizeof buf,
                    "# width height fx fy cx cy k1 k2 p1 p2 (pixels; depth PNGs: 5000 units per metre)\n"
                    "%d %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n",
                    k.width, k.height, k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.p1, k.p2);
      intrinsics_txt = buf;
    }
    ++written;
  }
  if (written == 0) throw_input_error(dir, "the source gave no frames to export");
  // The lists last: a directory without rgb.txt is not a dataset, so a failed export leaves none.
  auto write = [&](const char* name, const std::string& text) {
    const std::string path = (root / name).string();
    std::ofstream out(path, std::ios::binary);
    out << text;
    out.close();
    if (!out) throw_input_error(path, "cannot write file");
  };
  write("intrinsics.txt", intrinsics_txt);
  if (any_pose) write("groundtruth.txt", gt_txt);
  write("depth.txt", depth_txt);
  write("rgb.txt", rgb_txt);
  return written;
}

}  // namespace fovea::server::capture
