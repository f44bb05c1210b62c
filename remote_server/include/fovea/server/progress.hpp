#pragma once
// The server's progress line for a person (info level, every pipeline.progress_interval_s):
//   2 operators (op1 F2 29.9 fps, op2 F0 30.0 fps), 4.81 MB/s; map: live, 184301 stable surfels,
//   212 frames fused (29.8/s)
// The JSON statistics stay what the operators receive (and the debug log shows).
#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fovea/server/map_source.hpp"

namespace fovea::server {

/// One operator's counters as the stats timer reads them (totals since the operator connected).
struct OperatorTally {
  std::uint64_t session = 0;
  std::string name, profile;
  std::uint64_t frames = 0, bytes_sent = 0;
};

/// Not thread-safe: the stats timer's thread only.
class ServerProgress {
 public:
  using Clock = std::chrono::steady_clock;
  /// interval_s <= 0: never a line. With no operator and nothing new on the map, a line at most a
  /// minute apart (an idle daemon does not fill the journal).
  ServerProgress(double interval_s, std::shared_ptr<const MapSource> map);

  /// The line when one is due at `now`, else nullopt.
  std::optional<std::string> add(const std::vector<OperatorTally>& operators, Clock::time_point now = Clock::now());

  /// "map: ..." part alone (also logged once when a live source ends).
  std::string map_text(double dt_s);

 private:
  double interval_s_;
  std::shared_ptr<const MapSource> map_;
  std::optional<Clock::time_point> last_, last_idle_;
  std::vector<OperatorTally> before_;
  std::uint64_t fused_before_ = 0, version_before_ = 0;
  bool source_end_told_ = false;
};

}  // namespace fovea::server
