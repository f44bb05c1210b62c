// The `source:` section of server.yaml, the factory, and the wrappers that add skipping, looping and
// realtime pacing to any source.
#include "fovea/server/capture/source_config.hpp"

#include <chrono>
#include <cmath>
#include <sstream>
#include <thread>

#include "fovea/common/config_table.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "fovea/server/capture/openni2.hpp"
#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::capture {

namespace {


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

bool known_scene(const std::string& name) {
  for (const char* n : synth::kSceneNames)
    if (name == n) return true;
  return false;
}

// ---- the source: keys ---------------------------------------------------------------------------

using Table = ConfigTable<SourceConfig>;
#define FOVEA_SOURCE(m) [](SourceConfig & c) -> auto& { return c.m; }

/// A name key: one of `list`, reported as "is 'x', not one of ...".
void name_key(Table& t, const std::string& key, const std::string& help, std::string& (*member)(SourceConfig&),
              bool (*known)(const std::string&), const std::string& list) {
  t.custom(key, "", "one of " + list, help,
           [member, known, list](YamlSection& s, const std::string& leaf, SourceConfig& c) {
             std::string& v = member(c);
             s.get(leaf, v);
             if (!known(v)) s.fail(leaf, "is '" + v + "', not one of " + list);
           },
           [member](const SourceConfig& c) { return member(const_cast<SourceConfig&>(c)); });
}

/// source.intrinsics.<k>: absent = the source's own value; finite, fx and fy > 0.
void intrinsic(Table& t, const char* k, std::optional<double> IntrinsicsOverride::*member, bool focal) {
  t.custom(std::string("source.intrinsics.") + k, "px", focal ? "> 0" : "", focal ? "focal length" : k[0] == 'c' ? "principal point" : "distortion",
           [member, focal](YamlSection& s, const std::string& leaf, SourceConfig& c) {
             const YAML::Node given = s.raw(leaf);
             if (!given || given.IsNull()) return;  // absent (or left empty): the source's own
             double v = 0;
             s.get(leaf, v);
             if (!std::isfinite(v)) s.fail(leaf, "must be a finite number");
             if (focal && !(v > 0)) s.fail(leaf, "must be > 0");
             c.intrinsics.*member = v;
           },
           [member](const SourceConfig& c) {
             const auto& v = c.intrinsics.*member;
             return v ? std::to_string(*v) : std::string("(the source's)");
           });
}

const Table& table() {
  static const Table t = [] {
    Table t;
    name_key(t, "source.type", "capture source", [](SourceConfig& c) -> std::string& { return c.type; },
             [](const std::string& n) { return find_type(n) != nullptr; }, type_list());
    t.add<std::string>("source.path", FOVEA_SOURCE(path), "path", any_value<std::string>(),
                       "dataset directory, .klg file, OpenNI2 URI or .oni file (\"\" = first device)");
    t.add<double>("source.rate_hz", FOVEA_SOURCE(rate_hz), "Hz", above_to(0.0, 1000.0),
                  "synthetic camera, `frames` timestamps, openni2 mode");
    t.add<bool>("source.realtime", FOVEA_SOURCE(realtime), "", any_value<bool>(), "frames at their timestamps' pace");
    t.add<bool>("source.loop", FOVEA_SOURCE(loop), "", any_value<bool>(), "start again at the end");
    t.add<double>("source.depth_scale", FOVEA_SOURCE(depth_scale), "units/m",
                  {">= 0 (0 = the format's default)", [](const double& v) { return v >= 0 && std::isfinite(v); }},
                  "raw depth units per metre of a dataset");
    name_key(t, "source.dataset_up_axis", "dataset world axis that points up (-y: 7-Scenes/KinectFusion style)",
             [](SourceConfig& c) -> std::string& { return c.dataset_up_axis; },
             [](const std::string& a) { return a == "y" || a == "-y" || a == "z"; }, "y, -y, z");
    t.add<int>("source.width", FOVEA_SOURCE(width), "px", in_range(1, 16384), "synthetic renderer, openni2 mode, klg logs");
    t.add<int>("source.height", FOVEA_SOURCE(height), "px", in_range(1, 16384), "image height, as width");
    t.add<bool>("source.skip_bad_frames", FOVEA_SOURCE(skip_bad_frames), "", any_value<bool>(),
                "log a bad frame and go on (false: stop with the error)");
    t.add<double>("source.tum_max_time_difference_s", FOVEA_SOURCE(tum_max_time_difference_s), "s", in_range(0.0, 10.0),
                  "tum: colour/depth association tolerance");
    t.add<int>("source.decode_threads", FOVEA_SOURCE(decode_threads), "threads", in_range(1, 16),
               "frames/tum: threads decoding images ahead");
    intrinsic(t, "fx", &IntrinsicsOverride::fx, true);
    intrinsic(t, "fy", &IntrinsicsOverride::fy, true);
    intrinsic(t, "cx", &IntrinsicsOverride::cx, false);
    intrinsic(t, "cy", &IntrinsicsOverride::cy, false);
    intrinsic(t, "k1", &IntrinsicsOverride::k1, false);
    intrinsic(t, "k2", &IntrinsicsOverride::k2, false);
    intrinsic(t, "p1", &IntrinsicsOverride::p1, false);
    intrinsic(t, "p2", &IntrinsicsOverride::p2, false);
    name_key(t, "source.synthetic.scene", "synthetic scene", [](SourceConfig& c) -> std::string& { return c.synthetic.scene; },
             known_scene, "living_room, office, balloon");
    t.add<std::uint64_t>("source.synthetic.seed", FOVEA_SOURCE(synthetic.seed), "", any_value<std::uint64_t>(),
                         "same seed, same frames");
    t.add<bool>("source.synthetic.noise", FOVEA_SOURCE(synthetic.noise), "", any_value<bool>(),
                "Kinect-like depth noise, quantization and dropouts");
    t.add<std::uint64_t>("source.synthetic.frames", FOVEA_SOURCE(synthetic.frames), "frames", any_value<std::uint64_t>(),
                         "sequence length, 0 = unbounded");
    t.add<int>("source.synthetic.threads", FOVEA_SOURCE(synthetic.threads), "threads", in_range(1, 64), "render threads");
    t.add<double>("source.synthetic.trajectory_period_s", FOVEA_SOURCE(synthetic.trajectory_period_s), "s", above(0.0),
                  "the closed camera path repeats with this period");
    return t;
  }();
  return t;
}
#undef FOVEA_SOURCE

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
  std::uint64_t skip(std::uint64_t n) override { return inner_->skip(n); }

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

/// Hands out frames at their timestamps' pace. With drop_late_frames(true) latest wins: a read that
/// comes late (the caller was busy) takes the newest frame due by the time it will be ready (the
/// last read's own duration ahead) and drops the ones due before it (last_dropped(); the inner
/// source skips them, so a synthetic camera does not render them and a dataset reader does not
/// decode them). A frame more than a second late (without dropping, or one read alone took that
/// long) resynchronizes the clock instead of a burst.
class PacedSource final : public FrameSource {
 public:
  explicit PacedSource(std::unique_ptr<FrameSource> inner) : inner_(std::move(inner)) {
    const SourceInfo info = inner_->info();
    period_ = std::chrono::nanoseconds(std::llround(1e9 / (info.rate_hz > 0 ? info.rate_hz : 30.0)));
    count_ = info.frame_count;
  }
  bool read(Frame& out) override {
    using clock = std::chrono::steady_clock;
    wait_ms_ = 0;
    dropped_ = 0;
    const auto t0 = clock::now();
    if (started_ && drop_) {
      // Frames after the last one that are due by `ready`: the newest is read, the others dropped.
      const auto due_by_ready = (t0 + busy_ - last_due_) / period_;
      std::uint64_t n = due_by_ready > 1 ? static_cast<std::uint64_t>(due_by_ready - 1) : 0;
      if (count_) n = std::min(n, *count_ - std::min(*count_, handed_ + 1));  // the last frame is the newest
      if (n > 0) dropped_ = inner_->skip(n);
      handed_ += dropped_;
    }
    if (!inner_->read(out)) return false;
    ++handed_;
    const auto now = clock::now();
    busy_ = now - t0;
    if (!started_) {
      started_ = true;
      start_ = last_due_ = now;
      ts0_ = out.timestamp_ns;
      return true;
    }
    const auto due = start_ + std::chrono::nanoseconds(out.timestamp_ns - ts0_);
    last_due_ = due;
    if (now > due + std::chrono::seconds(1) || due > now + std::chrono::seconds(10)) {
      start_ = last_due_ = now;
      ts0_ = out.timestamp_ns;
    } else if (due > now) {
      std::this_thread::sleep_until(due);
      wait_ms_ = std::chrono::duration<double, std::milli>(clock::now() - now).count();
    }
    return true;
  }
  double last_wait_ms() const override { return wait_ms_; }
  bool drop_late_frames(bool on) override {
    drop_ = on;
    return true;
  }
  std::uint64_t last_dropped() const override { return dropped_; }
  void rewind() override {
    inner_->rewind();
    started_ = false;
    handed_ = 0;
  }
  SourceInfo info() const override { return inner_->info(); }

 private:
  std::unique_ptr<FrameSource> inner_;
  std::optional<std::uint64_t> count_;  ///< the inner source's length, when it has one
  std::uint64_t handed_ = 0;            ///< frames read or dropped since the start
  bool started_ = false, drop_ = false;
  double wait_ms_ = 0;
  std::uint64_t dropped_ = 0;
  std::chrono::nanoseconds period_{33333333};
  std::chrono::steady_clock::duration busy_{};  ///< the last read's own time (skip + read, no sleep)
  std::chrono::steady_clock::time_point start_, last_due_;
  std::int64_t ts0_ = 0;
};

}  // namespace

const ConfigTable<SourceConfig>& source_table() { return table(); }

SourceConfig parse_source_config(const YAML::Node& node, const std::string& where) {
  SourceConfig c;
  YAML::Node root(YAML::NodeType::Map);
  if (node) root["source"] = node;
  table().load(root, where, c);
  return c;
}

SourceConfig load_source_config(const std::string& path) { return parse_source_config(load_yaml_file(path)["source"], path); }

void apply_overrides(SourceConfig& c, const SourceOverrides& o) {
  if (o.type) {
    if (!find_type(*o.type)) throw_input_error("--source", "unknown source type '" + *o.type + "' (" + type_list() + ")");
    c.type = *o.type;
  }
  if (o.path) c.path = *o.path;
  if (o.scene) {
    if (!known_scene(*o.scene))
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
