#pragma once
// The streaming operator client: control session (hello, authentication, gaze out, clock pings),
// one TCP stream per region, parallel decoding, the sync buffer, statistics. Reconnects with
// backoff when the server goes away. Boost.Asio stays in src/net/ (client.cpp lists its parts).
// Frames leave in the map frame O; the output stage converts them to its own frame (the handoff to
// Unreal's U, Eq. 3) and reports that time with record_conversion_ms().
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fovea/client/config.hpp"
#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/client/latency_stats.hpp"
#include "fovea/client/sync_buffer.hpp"
#include "fovea/common/robot/messages.hpp"

namespace fovea::client {

/// A released frame as the output stage sees it.
struct FrameOut {
  const AssembledFrame* frame = nullptr;
  std::string profile;
  std::size_t points = 0;
  double motion_to_photon_ms = 0;  ///< gaze sample sent → this frame (built from it) ready; NaN if unknown
  double capture_to_ready_ms = 0;  ///< map snapshot taken (server clock, offset-corrected) → ready
  std::optional<robot::RobotState> robot;  ///< latest joint state of the remote robot, if any
  std::optional<Gaze> gaze;  ///< head pose and gaze (U) the server cut this frame for, if still known
};

/// Score of one task target of a scripted teleoperation run.
struct TargetResult {
  std::string name;
  double error_mm = 0;  ///< |TCP − target| from the joint state received at the target's time
};

struct RunSummary {
  std::uint64_t frames = 0, complete_frames = 0, bytes = 0;
  std::uint64_t socket_bytes = 0;  ///< what the kernel received on the run's TCP sockets (TCP_INFO)
  double seconds = 0;
  Samples motion_to_photon_ms, capture_to_ready_ms, decode_ms, points_per_frame;
  Samples partition_ms, sampling_ms, encoding_ms;  ///< server side, from the frame manifests
  Samples conversion_ms;                           ///< Eq. 3 on a released frame, by the output stage that needs U
  Samples frame_decode_ms;                         ///< decoding CPU time of a frame's own regions
  Samples frame_bytes;                             ///< encoded bytes of a frame (all regions)
  Samples quality_level;                           ///< rate control's level of each manifest
  std::uint64_t regions_reused = 0;                ///< regions the manifests marked "unchanged since"
  SyncCounters sync;
  unsigned connects = 0;
  std::string profile;
  std::string fatal_error;  ///< set when the run ended on a version or authentication mismatch
  std::string last_problem;  ///< the last connection problem (cannot connect, refused, ...); "" = none
  std::uint64_t gaze_samples = 0;  ///< gaze samples sent to the server
  std::int64_t clock_offset_ns = 0;  ///< operator − server (fovea/common/protocol/clock_offset.hpp)
  Samples command_to_state_ms;       ///< robot command sent → joint state reflecting it received
  std::vector<TargetResult> targets;
  double task_time_s = 0;            ///< first engage → last target (scripted teleoperation)
  bool holding_robot = false;
};

class Client {
 public:
  /// `gaze` overrides cfg.gaze (tests inject their own). Every source and output of cfg is made
  /// here, so that a bad one (gaze, controller, key file, stats output, dump directory) throws
  /// InputError naming its option before anything connects; only the scripted gaze waits for the
  /// server's welcome (it needs the scene box).
  explicit Client(ClientConfig cfg, std::unique_ptr<GazeSource> gaze = nullptr);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  /// Runs until cfg.duration_s elapses (if > 0), stop(), a fatal error, or SIGINT/SIGTERM (when
  /// handle_signals). Writes the stats lines and returns the summary of the whole run. Rethrows
  /// what escaped the run's coroutines (an InputError of a source, say).
  RunSummary run(bool handle_signals = true);
  /// Thread-safe.
  void stop();
  /// Thread-safe: switches the profile on the current (and every later) connection.
  void request_profile(const std::string& name);
  /// Thread-safe: the profiles the server offers (its latest Welcome; empty before the first).
  std::vector<std::string> server_profiles() const;
  /// From the frame callback: how long the output stage took to convert the frame to its frame
  /// (Eq. 3 for the handoff); the summary's components_ms.conversion.
  void record_conversion_ms(double ms);
  /// Called on the client's network thread for every released frame (tests, handoff).
  void set_frame_callback(std::function<void(const FrameOut&)> cb);
  /// Called on the client's network thread with each statistics line (JSON object, as written to
  /// stats_out; the last one is the summary).
  void set_stats_callback(std::function<void(const std::string&)> cb);

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace fovea::client
