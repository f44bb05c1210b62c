#pragma once
// What a person reads from operator_client at the default log level: one line every
// output.progress_interval_s,
//   F2 29.9 fps, m2p p50 38.1 ms p99 52.0 ms, 3.42 MB/s, 98% complete, 55676 points; robot: not held
// a summary line at the end, and — when a run received no frame — one line saying why. The JSON
// statistics (one line per output.stats_interval_s) go to --stats-out as before.
#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "fovea/client/config.hpp"
#include "fovea/client/net/client.hpp"

namespace fovea::client {

class ClientProgress {
 public:
  /// interval_s <= 0: never a line.
  explicit ClientProgress(double interval_s);
  /// One stats interval (the JSON line --stats-out gets) and the run's complete frames so far; the
  /// line once interval_s has passed since the previous one (the p50 is the median of the
  /// intervals' p50s, the p99 the worst interval's), else nullopt.
  std::optional<std::string> add(const nlohmann::json& interval, std::uint64_t complete_frames_total);

 private:
  double interval_s_;
  double t_last_ = 0, dt_ = 0;
  std::uint64_t frames_ = 0, bytes_ = 0, complete_before_ = 0;
  std::vector<double> p50s_;
  double p99_ = -1;
};

/// The end-of-run line from the summary JSON: frames, fps, m2p, MB/s, complete share.
std::string summary_line(const nlohmann::json& summary);

/// Why a run that received no frame got none: never connected (and the last problem), refused,
/// or connected but no gaze sample to cut a frame around.
std::string no_frame_reason(const ClientConfig& cfg, const RunSummary& sum);

}  // namespace fovea::client
