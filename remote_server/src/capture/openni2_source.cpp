// OpenNI2 live capture and .oni playback (see openni2.hpp). Compiled only when libopenni2 is found
// (FOVEA_HAVE_OPENNI2); openni2_stub.cpp stands in otherwise.
#include <OpenNI.h>

#include <cmath>
#include <cstring>
#include <mutex>

#include "fovea/server/capture/openni2.hpp"

namespace fovea::server::capture {

namespace {

std::string oni_error() {
  std::string e = openni::OpenNI::getExtendedError();
  while (!e.empty() && (e.back() == '\n' || e.back() == ' ' || e.back() == '\t')) e.pop_back();
  std::size_t i = 0;
  while (i < e.size() && (e[i] == '\t' || e[i] == ' ' || e[i] == '\n')) ++i;
  return e.empty() ? "no details" : e.substr(i);
}

/// OpenNI2 is a process-wide library: initialize once, never shut down while a source may live.
void ensure_initialized(const std::string& where) {
  static std::once_flag once;
  static openni::Status status = openni::STATUS_OK;
  static std::string message;
  std::call_once(once, [] {
    status = openni::OpenNI::initialize();
    if (status != openni::STATUS_OK) message = oni_error();
  });
  if (status != openni::STATUS_OK) throw_input_error(where, "OpenNI2 initialization failed: " + message);
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

bool openni2_built() { return true; }

struct OpenNI2Source::Impl {
  OpenNI2Options opt;
  std::string where;
  openni::Device device;
  openni::VideoStream depth, colour;
  bool has_colour = false, is_file = false;
  Intrinsics intrinsics;
  std::uint64_t emitted = 0;
  std::int64_t last_ts = 0;

  ~Impl() {
    if (colour.isValid()) {
      colour.stop();
      colour.destroy();
    }
    if (depth.isValid()) {
      depth.stop();
      depth.destroy();
    }
    if (device.isValid()) device.close();
  }

  void choose_mode(openni::VideoStream& s, openni::PixelFormat fmt, const char* what) {
    const auto& modes = s.getSensorInfo().getSupportedVideoModes();
    int best = -1;
    for (int i = 0; i < modes.getSize(); ++i) {
      const auto& m = modes[i];
      if (m.getPixelFormat() == fmt && m.getResolutionX() == opt.width && m.getResolutionY() == opt.height) {
        if (best < 0 || std::abs(m.getFps() - opt.rate_hz) < std::abs(modes[best].getFps() - opt.rate_hz)) best = i;
      }
    }
    if (best < 0)
      throw_input_error(where, std::string("the device has no ") + what + " mode " + std::to_string(opt.width) + "x" +
                                   std::to_string(opt.height));
    if (s.setVideoMode(modes[best]) != openni::STATUS_OK)
      throw_input_error(where, std::string("cannot set the ") + what + " mode: " + oni_error());
  }
};

OpenNI2Source::OpenNI2Source(const OpenNI2Options& options) : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.opt = options;
  s.where = options.uri.empty() ? std::string("openni2 (first device)") : options.uri;
  ensure_initialized(s.where);
  s.is_file = ends_with(options.uri, ".oni");
  const char* uri = options.uri.empty() ? openni::ANY_DEVICE : options.uri.c_str();
  if (s.device.open(uri) != openni::STATUS_OK) throw_input_error(s.where, "cannot open device: " + oni_error());
  if (s.depth.create(s.device, openni::SENSOR_DEPTH) != openni::STATUS_OK)
    throw_input_error(s.where, "no depth stream: " + oni_error());
  s.has_colour =
      s.device.hasSensor(openni::SENSOR_COLOR) && s.colour.create(s.device, openni::SENSOR_COLOR) == openni::STATUS_OK;
  if (!s.is_file) {
    s.choose_mode(s.depth, openni::PIXEL_FORMAT_DEPTH_1_MM, "depth (1 mm)");
    if (s.has_colour) s.choose_mode(s.colour, openni::PIXEL_FORMAT_RGB888, "colour (RGB888)");
    if (s.has_colour && s.device.isImageRegistrationModeSupported(openni::IMAGE_REGISTRATION_DEPTH_TO_COLOR))
      s.device.setImageRegistrationMode(openni::IMAGE_REGISTRATION_DEPTH_TO_COLOR);
    if (s.has_colour) s.device.setDepthColorSyncEnabled(true);
  } else if (openni::PlaybackControl* pc = s.device.getPlaybackControl()) {
    pc->setRepeatEnabled(options.loop);
    pc->setSpeed(options.realtime ? 1.0f : -1.0f);
  }
  if (s.depth.start() != openni::STATUS_OK) throw_input_error(s.where, "cannot start the depth stream: " + oni_error());
  if (s.has_colour && s.colour.start() != openni::STATUS_OK)
    throw_input_error(s.where, "cannot start the colour stream: " + oni_error());
  const openni::VideoMode mode = s.depth.getVideoMode();
  if (options.intrinsics_given) {
    s.intrinsics = options.intrinsics;
  } else {
    s.intrinsics.width = mode.getResolutionX();
    s.intrinsics.height = mode.getResolutionY();
    const float hfov = s.depth.getHorizontalFieldOfView(), vfov = s.depth.getVerticalFieldOfView();
    s.intrinsics.fx = s.intrinsics.width / (2.0 * std::tan(hfov / 2.0));
    s.intrinsics.fy = s.intrinsics.height / (2.0 * std::tan(vfov / 2.0));
    s.intrinsics.cx = (s.intrinsics.width - 1) / 2.0;
    s.intrinsics.cy = (s.intrinsics.height - 1) / 2.0;
  }
  validate_intrinsics(s.intrinsics, s.where);
}

OpenNI2Source::~OpenNI2Source() = default;

bool OpenNI2Source::read(Frame& out) {
  Impl& s = *impl_;
  openni::VideoFrameRef df, cf;
  openni::VideoStream* streams[] = {&s.depth};
  int ready = -1;
  if (openni::OpenNI::waitForAnyStream(streams, 1, &ready, s.opt.timeout_ms) != openni::STATUS_OK) {
    if (s.is_file) return false;  // a recording that stopped sending has ended
    throw_input_error(s.where, "no depth frame for " + std::to_string(s.opt.timeout_ms) + " ms: " + oni_error());
  }
  if (s.depth.readFrame(&df) != openni::STATUS_OK)
    throw_input_error(s.where, "reading a depth frame failed: " + oni_error());
  if (s.has_colour && s.colour.readFrame(&cf) != openni::STATUS_OK)
    throw_input_error(s.where, "reading a colour frame failed: " + oni_error());
  const std::uint64_t idx = s.emitted++;
  if (df.getWidth() != s.intrinsics.width || df.getHeight() != s.intrinsics.height)
    throw_frame_error(s.where, idx,
                      "depth frame is " + std::to_string(df.getWidth()) + "x" + std::to_string(df.getHeight()));
  if (s.has_colour && (cf.getWidth() != df.getWidth() || cf.getHeight() != df.getHeight()))
    throw_frame_error(s.where, idx,
                      "colour frame is " + std::to_string(cf.getWidth()) + "x" + std::to_string(cf.getHeight()) +
                          " but depth " + std::to_string(df.getWidth()) + "x" + std::to_string(df.getHeight()));
  const std::int64_t ts = static_cast<std::int64_t>(df.getTimestamp()) * 1000;
  if (idx > 0 && ts < s.last_ts && !s.is_file) throw_frame_error(s.where, idx, "device timestamp went backwards");
  s.last_ts = ts;
  out.index = idx;
  out.timestamp_ns = ts;
  out.intrinsics = s.intrinsics;
  out.resize_buffers();
  const int W = df.getWidth(), H = df.getHeight();
  const auto* dp = static_cast<const std::uint8_t*>(df.getData());
  const bool mm = df.getVideoMode().getPixelFormat() != openni::PIXEL_FORMAT_DEPTH_100_UM;
  for (int v = 0; v < H; ++v) {
    const auto* row =
        reinterpret_cast<const openni::DepthPixel*>(dp + static_cast<std::size_t>(v) * df.getStrideInBytes());
    for (int u = 0; u < W; ++u)
      out.depth_m[static_cast<std::size_t>(v) * W + u] = static_cast<float>(row[u]) * (mm ? 0.001f : 0.0001f);
  }
  if (s.has_colour && cf.getVideoMode().getPixelFormat() == openni::PIXEL_FORMAT_RGB888) {
    const auto* cp = static_cast<const std::uint8_t*>(cf.getData());
    for (int v = 0; v < H; ++v)
      std::memcpy(out.rgb.data() + static_cast<std::size_t>(v) * W * 3,
                  cp + static_cast<std::size_t>(v) * cf.getStrideInBytes(), static_cast<std::size_t>(W) * 3);
  } else {
    std::fill(out.rgb.begin(), out.rgb.end(), 0);
  }
  out.T_world_camera.reset();
  out.origin = s.where;
  return true;
}

void OpenNI2Source::rewind() {
  Impl& s = *impl_;
  openni::PlaybackControl* pc = s.device.getPlaybackControl();
  if (!pc) throw_input_error(s.where, "a live device cannot rewind");
  if (pc->seek(s.depth, 0) != openni::STATUS_OK) throw_input_error(s.where, "cannot rewind: " + oni_error());
  s.emitted = 0;
}

SourceInfo OpenNI2Source::info() const {
  SourceInfo i;
  i.type = "openni2";
  i.description = impl_->where;
  i.intrinsics = impl_->intrinsics;
  i.rate_hz = impl_->depth.getVideoMode().getFps();
  i.live = true;
  if (impl_->is_file && !impl_->opt.loop) {
    if (openni::PlaybackControl* pc = impl_->device.getPlaybackControl()) {
      const int n = pc->getNumberOfFrames(impl_->depth);
      if (n > 0) i.frame_count = static_cast<std::uint64_t>(n);
    }
  }
  return i;
}

}  // namespace fovea::server::capture
