// The `source:` section of server.yaml, the factory, and the wrappers that add skipping, looping and
// realtime pacing to any source.
#include "fovea/server/capture/source_config.hpp"

#include <yaml-cpp/yaml.h>

#include <chrono>
#include <cmath>
#include <set>
#include <sstream>
#include <thread>

#include "fovea/server/capture/datasets.hpp"
#include "fovea/server/capture/openni2.hpp"
#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::capture {

namespace {


void check_keys(const YAML::Node& node, const std::set<std::string>& allowed, const std::string& where,
                const std::string& ctx) {
  for (const auto& kv : node) {
    std::string key;
    try {
      key = kv.first.as<std::string>();
    } catch (const YAML::Exception&) {
      throw_input_error(where, "a key under '" + ctx + "' is not a string");
    }
    if (!allowed.count(key)) {
      std::string list;
      for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
      throw_input_error(where, "unknown key '" + ctx + "." + key + "' (known: " + list + ")");
    }
  }
}

template <typename T>
void get(const YAML::Node& node, const std::string& key, T& out, const std::string& where, const std::string& ctx) {
  const YAML::Node v = node[key];
  if (!v) return;
  try {
    if (!v.IsScalar()) throw YAML::Exception(YAML::Mark::null_mark(), "not a scalar");
    out = v.as<T>();
  } catch (const YAML::Exception&) {
    throw_input_error(where, "key '" + ctx + "." + key + "' has the wrong type");
  }
}

void get_opt(const YAML::Node& node, const std::string& key, std::optional<double>& out, const std::string& where,
             const std::string& ctx) {
  if (!node[key]) return;
  double v = 0;
  get(node, key, v, where, ctx);
  if (!std::isfinite(v)) throw_input_error(where, "key '" + ctx + "." + key + "' must be a finite number");
  out = v;
}

[[noreturn]] void range_error(const std::string& where, const std::string& key, const std::string& what) {
  throw_input_error(where, "key 'source." + key + "' " + what);
}

// ---- source types -------------------------------------------------------------------------------

/// source.width x height with the principal point at the image centre (for any size), then the
/// source.intrinsics given.
template <class Intrinsics>
void configured_intrinsics(const SourceConfig& c, Intrinsics& k) {
  k.width = c.width;
  k.height = c.height;
  k.cx = (c.width - 1) / 2.0;
  k.cy = (c.height - 1) / 2.0;
  c.intrinsics.apply(k);
}

std::unique_ptr<FrameSource> make_synthetic(const SourceConfig& c) {
  synth::SyntheticOptions o;
  o.scene = c.synthetic.scene;
  o.seed = c.synthetic.seed;
  o.noise.enabled = c.synthetic.noise;
  configured_intrinsics(c, o.intrinsics);
  o.rate_hz = c.rate_hz;
  o.frames = c.synthetic.frames;
  o.threads = c.synthetic.threads;
  o.trajectory_period_s = c.synthetic.trajectory_period_s;
  return std::make_unique<synth::SyntheticSource>(o, "source");
}

std::unique_ptr<FrameSource> make_openni2(const SourceConfig& c) {
  OpenNI2Options o;
  o.uri = c.path;
  o.width = c.width;
  o.height = c.height;
  o.rate_hz = c.rate_hz;
  o.loop = c.loop;
  o.realtime = c.realtime;
  if (!c.intrinsics.empty()) {
    configured_intrinsics(c, o.intrinsics);
    o.intrinsics_given = true;
  }
  return std::make_unique<OpenNI2Source>(o);
}

/// A recorded dataset (directory or file at source.path).
template <class Source>
std::unique_ptr<FrameSource> make_dataset(const SourceConfig& c) {
  if (c.path.empty()) throw_input_error("source.path", "required for source type '" + c.type + "'");
  DatasetOptions o;
  o.depth_scale = c.depth_scale;
  o.rate_hz = c.rate_hz;
  o.up_axis = c.dataset_up_axis;
  o.intrinsics = c.intrinsics;
  o.width = c.width;
  o.height = c.height;
  o.max_time_difference_s = c.tum_max_time_difference_s;
  o.decode_threads = c.decode_threads;
  return std::make_unique<Source>(c.path, o);
}

/// The capture sources: a new one is one row here (its name for source.type, whether it paces and
/// loops itself, its factory). The type check, the error lists and make_source() come from it.
struct SourceType {
  const char* name;
  bool live;  ///< paces and loops itself (no PacedSource / LoopingSource around it)
  std::unique_ptr<FrameSource> (*make)(const SourceConfig&);
};
const SourceType kSourceTypes[] = {
    {"synthetic", false, make_synthetic},
    {"frames", false, make_dataset<FramesSource>},
    {"tum", false, make_dataset<TumSource>},
    {"klg", false, make_dataset<KlgSource>},
    {"openni2", true, make_openni2},
};

const SourceType* find_type(const std::string& name) {
  for (const SourceType& t : kSourceTypes)
    if (name == t.name) return &t;
  return nullptr;
}

std::string type_list() {
  std::string out;
  for (const SourceType& t : kSourceTypes) out += (out.empty() ? "" : ", ") + std::string(t.name);
  return out;
}

// ---- wrappers ----------------------------------------------------------------------------------

/// Turns FrameErrors into warnings and goes on with the next frame.
class SkippingSource final : public FrameSource {
 public:
  SkippingSource(std::unique_ptr<FrameSource> inner, WarningSink warn)
      : inner_(std::move(inner)), warn_(std::move(warn)) {}
  bool read(Frame& out) override {
    for (int failures = 0;; ++failures) {
      try {
        return inner_->read(out);
      } catch (const FrameError& e) {
        if (warn_) warn_(std::string("skipped: ") + e.what());
        if (failures >= 100000) throw InputError(std::string(e.what()) + " (and every frame before it: giving up)");
      }
    }
  }
  void rewind() override { inner_->rewind(); }
  SourceInfo info() const override { return inner_->info(); }

 private:
  std::unique_ptr<FrameSource> inner_;
  WarningSink warn_;
};

/// Starts again at the end; timestamps and indices go on increasing across passes.
class LoopingSource final : public FrameSource {
 public:
  explicit LoopingSource(std::unique_ptr<FrameSource> inner) : inner_(std::move(inner)) {
    const double rate = inner_->info().rate_hz;
    period_ns_ = static_cast<std::int64_t>(std::llround(1e9 / (rate > 0 ? rate : 30.0)));
  }
  bool read(Frame& out) override {
    for (int attempt = 0; attempt < 2; ++attempt) {
      if (inner_->read(out)) {
        if (pass_frames_ == 0) first_ts_ = out.timestamp_ns;
        last_ts_ = out.timestamp_ns;
        ++pass_frames_;
        out.timestamp_ns += ts_offset_;
        out.index = emitted_++;
        return true;
      }
      if (pass_frames_ == 0) return false;  // an empty pass: nothing to loop over
      ts_offset_ += (last_ts_ - first_ts_) + period_ns_;
      pass_frames_ = 0;
      inner_->rewind();
    }
    return false;
  }
  void rewind() override {
    inner_->rewind();
    ts_offset_ = 0;
    pass_frames_ = 0;
    emitted_ = 0;
  }
  SourceInfo info() const override {
    SourceInfo i = inner_->info();
    i.frame_count.reset();
    return i;
  }

 private:
  std::unique_ptr<FrameSource> inner_;
  std::int64_t period_ns_ = 33333333, ts_offset_ = 0, first_ts_ = 0, last_ts_ = 0;
  std::uint64_t pass_frames_ = 0, emitted_ = 0;
};

/// Hands out frames at their timestamps' pace. A consumer that falls more than a second behind
/// resynchronizes instead of receiving a burst.
class PacedSource final : public FrameSource {
 public:
  explicit PacedSource(std::unique_ptr<FrameSource> inner) : inner_(std::move(inner)) {}
  bool read(Frame& out) override {
    wait_ms_ = 0;
    if (!inner_->read(out)) return false;
    using clock = std::chrono::steady_clock;
    const auto now = clock::now();
    if (!started_) {
      started_ = true;
      start_ = now;
      ts0_ = out.timestamp_ns;
      return true;
    }
    const auto due = start_ + std::chrono::nanoseconds(out.timestamp_ns - ts0_);
    if (now > due + std::chrono::seconds(1) || due > now + std::chrono::seconds(10)) {
      start_ = now;
      ts0_ = out.timestamp_ns;
    } else if (due > now) {
      std::this_thread::sleep_until(due);
      wait_ms_ = std::chrono::duration<double, std::milli>(clock::now() - now).count();
    }
    return true;
  }
  double last_wait_ms() const override { return wait_ms_; }
  void rewind() override {
    inner_->rewind();
    started_ = false;
  }
  SourceInfo info() const override { return inner_->info(); }

 private:
  std::unique_ptr<FrameSource> inner_;
  bool started_ = false;
  double wait_ms_ = 0;
  std::chrono::steady_clock::time_point start_;
  std::int64_t ts0_ = 0;
};

}  // namespace

SourceConfig parse_source_config(const YAML::Node& node, const std::string& where) {
  SourceConfig c;
  if (!node || node.IsNull()) return c;
  if (!node.IsMap()) throw_input_error(where, "key 'source' must be a mapping");
  const std::string ctx = "source";
  check_keys(node,
             {"type", "path", "rate_hz", "realtime", "loop", "depth_scale", "dataset_up_axis", "width", "height",
              "intrinsics", "skip_bad_frames", "tum_max_time_difference_s", "decode_threads", "synthetic"},
             where, ctx);
  get(node, "type", c.type, where, ctx);
  get(node, "path", c.path, where, ctx);
  get(node, "rate_hz", c.rate_hz, where, ctx);
  get(node, "realtime", c.realtime, where, ctx);
  get(node, "loop", c.loop, where, ctx);
  get(node, "depth_scale", c.depth_scale, where, ctx);
  get(node, "dataset_up_axis", c.dataset_up_axis, where, ctx);
  get(node, "width", c.width, where, ctx);
  get(node, "height", c.height, where, ctx);
  get(node, "skip_bad_frames", c.skip_bad_frames, where, ctx);
  get(node, "tum_max_time_difference_s", c.tum_max_time_difference_s, where, ctx);
  get(node, "decode_threads", c.decode_threads, where, ctx);
  if (const YAML::Node k = node["intrinsics"]) {
    if (!k.IsMap()) throw_input_error(where, "key 'source.intrinsics' must be a mapping");
    const std::string kc = "source.intrinsics";
    check_keys(k, {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"}, where, kc);
    auto& o = c.intrinsics;
    get_opt(k, "fx", o.fx, where, kc);
    get_opt(k, "fy", o.fy, where, kc);
    get_opt(k, "cx", o.cx, where, kc);
    get_opt(k, "cy", o.cy, where, kc);
    get_opt(k, "k1", o.k1, where, kc);
    get_opt(k, "k2", o.k2, where, kc);
    get_opt(k, "p1", o.p1, where, kc);
    get_opt(k, "p2", o.p2, where, kc);
    if ((o.fx && !(*o.fx > 0)) || (o.fy && !(*o.fy > 0)))
      throw_input_error(where, "key 'source.intrinsics.fx/fy' must be > 0");
  }
  if (const YAML::Node s = node["synthetic"]) {
    if (!s.IsMap()) throw_input_error(where, "key 'source.synthetic' must be a mapping");
    const std::string sc = "source.synthetic";
    check_keys(s, {"scene", "seed", "noise", "frames", "threads", "trajectory_period_s"}, where, sc);
    get(s, "scene", c.synthetic.scene, where, sc);
    get(s, "seed", c.synthetic.seed, where, sc);
    get(s, "noise", c.synthetic.noise, where, sc);
    get(s, "frames", c.synthetic.frames, where, sc);
    get(s, "threads", c.synthetic.threads, where, sc);
    get(s, "trajectory_period_s", c.synthetic.trajectory_period_s, where, sc);
  }
  // Ranges.
  if (!find_type(c.type)) range_error(where, "type", "is '" + c.type + "', not one of " + type_list());
  if (!(c.rate_hz > 0) || !(c.rate_hz <= 1000)) range_error(where, "rate_hz", "must be in (0, 1000]");
  if (!(c.depth_scale >= 0) || !std::isfinite(c.depth_scale))
    range_error(where, "depth_scale", "must be >= 0 (0 = the format's default)");
  if (c.dataset_up_axis != "y" && c.dataset_up_axis != "-y" && c.dataset_up_axis != "z")
    range_error(where, "dataset_up_axis", "is '" + c.dataset_up_axis + "', not one of y, -y, z");
  if (c.width < 1 || c.width > 16384) range_error(where, "width", "must be in 1..16384");
  if (c.height < 1 || c.height > 16384) range_error(where, "height", "must be in 1..16384");
  if (!(c.tum_max_time_difference_s >= 0) || !(c.tum_max_time_difference_s <= 10))
    range_error(where, "tum_max_time_difference_s", "must be in [0, 10]");
  if (c.decode_threads < 1 || c.decode_threads > 16) range_error(where, "decode_threads", "must be in 1..16");
  bool known_scene = false;
  for (const char* n : synth::kSceneNames) known_scene |= c.synthetic.scene == n;
  if (!known_scene)
    range_error(where, "synthetic.scene", "is '" + c.synthetic.scene + "', not one of living_room, office, balloon");
  if (c.synthetic.threads < 1 || c.synthetic.threads > 64) range_error(where, "synthetic.threads", "must be in 1..64");
  if (!(c.synthetic.trajectory_period_s > 0) || !std::isfinite(c.synthetic.trajectory_period_s))
    range_error(where, "synthetic.trajectory_period_s", "must be > 0");
  return c;
}

SourceConfig load_source_config(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw_input_error(path, "cannot read file");
  } catch (const YAML::Exception& e) {
    throw_input_error(path, std::string("invalid YAML: ") + e.what());
  }
  if (!root || root.IsNull()) return {};
  if (!root.IsMap()) throw_input_error(path, "must be a YAML mapping");
  return parse_source_config(root["source"], path);
}

void apply_overrides(SourceConfig& c, const SourceOverrides& o) {
  if (o.type) {
    if (!find_type(*o.type)) throw_input_error("--source", "unknown source type '" + *o.type + "' (" + type_list() + ")");
    c.type = *o.type;
  }
  if (o.path) c.path = *o.path;
  if (o.scene) {
    bool known = false;
    for (const char* n : synth::kSceneNames) known |= *o.scene == n;
    if (!known)
      throw_input_error("--scene", "unknown synthetic scene '" + *o.scene + "' (living_room, office, balloon)");
    c.synthetic.scene = *o.scene;
  }
}

std::unique_ptr<FrameSource> make_source(const SourceConfig& c, WarningSink warn) {
  const SourceType* type = find_type(c.type);
  if (!type) throw_input_error("source.type", "unknown source type '" + c.type + "' (" + type_list() + ")");
  std::unique_ptr<FrameSource> src = type->make(c);
  const bool live = type->live;
  if (c.skip_bad_frames) src = std::make_unique<SkippingSource>(std::move(src), warn);
  if (c.loop && !live) src = std::make_unique<LoopingSource>(std::move(src));
  if (c.realtime && !live) src = std::make_unique<PacedSource>(std::move(src));
  return src;
}

std::string describe(const SourceConfig& c) {
  std::ostringstream s;
  s << "source.type = " << c.type << "\n";
  if (c.type != "synthetic") s << "source.path = " << c.path << "\n";
  s << "source.rate_hz = " << c.rate_hz << "\nsource.realtime = " << (c.realtime ? "true" : "false")
    << "\nsource.loop = " << (c.loop ? "true" : "false") << "\nsource.width x height = " << c.width << " x " << c.height
    << "\n";
  if (c.type == "frames" || c.type == "tum" || c.type == "klg")
    s << "source.depth_scale = " << c.depth_scale << (c.depth_scale == 0 ? " (format default)" : "")
      << "\nsource.dataset_up_axis = " << c.dataset_up_axis << "\n";
  if (c.type == "tum") s << "source.tum_max_time_difference_s = " << c.tum_max_time_difference_s << "\n";
  if (c.type == "frames" || c.type == "tum") s << "source.decode_threads = " << c.decode_threads << "\n";
  s << "source.skip_bad_frames = " << (c.skip_bad_frames ? "true" : "false") << "\n";
  const auto& k = c.intrinsics;
  if (!k.empty()) {
    s << "source.intrinsics =";
    auto item = [&](const char* n, const std::optional<double>& v) {
      if (v) s << " " << n << "=" << *v;
    };
    item("fx", k.fx), item("fy", k.fy), item("cx", k.cx), item("cy", k.cy);
    item("k1", k.k1), item("k2", k.k2), item("p1", k.p1), item("p2", k.p2);
    s << "\n";
  }
  if (c.type == "synthetic")
    s << "source.synthetic = scene " << c.synthetic.scene << ", seed " << c.synthetic.seed << ", noise "
      << (c.synthetic.noise ? "on" : "off") << ", frames " << c.synthetic.frames
      << (c.synthetic.frames == 0 ? " (unbounded)" : "") << ", threads " << c.synthetic.threads
      << ", trajectory period " << c.synthetic.trajectory_period_s << " s\n";
  std::string out = s.str();
  if (!out.empty() && out.back() == '\n') out.pop_back();
  return out;
}

}  // namespace fovea::server::capture
