#pragma once
// Hands released frames from the client's network thread to the viewer (window or snapshot):
// latest wins, nothing queues. Keeps the regions' shared pointers, so a push copies no points.
// Also the once-a-second statistics of the on-screen line. Thread-safe.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/client/sync_buffer.hpp"
#include "fovea/common/robot/messages.hpp"

namespace fovea::client {
struct FrameOut;
}

namespace fovea::client::viewer {

struct ViewFrame {
  AssembledFrame frame;  ///< regions: points in O, metres
  std::string profile;
  std::size_t points = 0;
  std::optional<robot::RobotState> robot;  ///< latest joint state
  std::optional<Gaze> gaze;                ///< the gaze the frame was cut for (U)
  std::uint64_t serial = 0;                ///< 1, 2, ... per push; 0 = no frame yet
};

/// Figures of the last complete one-second window.
struct ViewStats {
  double fps = 0;
  double bandwidth_MBps = 0;  ///< wire bytes of the regions that were new in their frame
  double m2p_ms = NAN;        ///< mean motion-to-photon (gaze sent → frame ready)
  double c2r_ms = NAN;        ///< mean capture-to-ready
  std::size_t points = 0;     ///< of the last frame
  std::string profile;
};

/// One line of text for the overlay, e.g. "F2  30.0 fps  3.21 MB/s  m2p 35.1 ms  c2r 40.2 ms  55676 pts".
std::string format_stats(const ViewStats& s);

class FrameStore {
 public:
  /// From the frame callback (network thread).
  void push(const FrameOut& out);
  /// A copy of the newest frame if its serial is above `seen`.
  std::optional<ViewFrame> newer_than(std::uint64_t seen) const;
  ViewStats stats() const;

 private:
  mutable std::mutex m_;
  ViewFrame latest_;
  ViewStats stats_;
  // current window
  std::chrono::steady_clock::time_point window_start_{};
  std::uint64_t w_frames_ = 0, w_bytes_ = 0, w_m2p_n_ = 0, w_c2r_n_ = 0;
  double w_m2p_ = 0, w_c2r_ = 0;
};

}  // namespace fovea::client::viewer
