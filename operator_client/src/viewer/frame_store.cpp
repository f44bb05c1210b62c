#include "fovea/client/viewer/frame_store.hpp"

#include <cmath>
#include <cstdio>

#include "fovea/client/net/client.hpp"

namespace fovea::client::viewer {

std::string format_stats(const ViewStats& s) {
  char buf[256];
  auto ms = [](double v, char* out, std::size_t n) {
    if (std::isfinite(v))
      std::snprintf(out, n, "%.1f ms", v);
    else
      std::snprintf(out, n, "-");
  };
  char m2p[32], c2r[32];
  ms(s.m2p_ms, m2p, sizeof m2p);
  ms(s.c2r_ms, c2r, sizeof c2r);
  std::snprintf(buf, sizeof buf, "%s  %.1f fps  %.2f MB/s  m2p %s  c2r %s  %zu pts",
                s.profile.empty() ? "--" : s.profile.c_str(), s.fps, s.bandwidth_MBps, m2p, c2r, s.points);
  return buf;
}

void FrameStore::push(const FrameOut& out) {
  const auto now = std::chrono::steady_clock::now();
  std::uint64_t bytes = 0;
  for (const auto& r : out.frame->regions)
    if (r && r->frame_id == out.frame->frame_id) bytes += r->wire_bytes;  // not the ones filled from older frames
  std::lock_guard lk(m_);
  latest_.frame = *out.frame;
  latest_.profile = out.profile;
  latest_.points = out.points;
  latest_.robot = out.robot;
  latest_.gaze = out.gaze;
  ++latest_.serial;

  if (window_start_ == std::chrono::steady_clock::time_point{}) window_start_ = now;
  ++w_frames_;
  w_bytes_ += bytes;
  if (std::isfinite(out.motion_to_photon_ms)) w_m2p_ += out.motion_to_photon_ms, ++w_m2p_n_;
  if (std::isfinite(out.capture_to_ready_ms)) w_c2r_ += out.capture_to_ready_ms, ++w_c2r_n_;
  stats_.points = out.points;
  stats_.profile = out.profile;
  const double dt = std::chrono::duration<double>(now - window_start_).count();
  if (dt >= 1.0) {
    stats_.fps = w_frames_ / dt;
    stats_.bandwidth_MBps = w_bytes_ / dt / 1e6;
    stats_.m2p_ms = w_m2p_n_ ? w_m2p_ / w_m2p_n_ : NAN;
    stats_.c2r_ms = w_c2r_n_ ? w_c2r_ / w_c2r_n_ : NAN;
    window_start_ = now;
    w_frames_ = w_bytes_ = w_m2p_n_ = w_c2r_n_ = 0;
    w_m2p_ = w_c2r_ = 0;
  }
}

std::optional<ViewFrame> FrameStore::newer_than(std::uint64_t seen) const {
  std::lock_guard lk(m_);
  if (latest_.serial <= seen) return std::nullopt;
  return latest_;
}

ViewStats FrameStore::stats() const {
  std::lock_guard lk(m_);
  return stats_;
}

}  // namespace fovea::client::viewer
