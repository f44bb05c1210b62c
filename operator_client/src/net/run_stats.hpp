#pragma once
// The operator client's figures: the run's summary (RunSummary) and this interval's, written as
// one JSON object a line (output.stats_out, the stats callback, the log's progress line); the last
// line of a run is the summary (`"summary": true`). The fields are documented in docs/ (stats
// lines); this file is the one place they are written.
// Not thread-safe: the client's io thread.
#include <chrono>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "fovea/client/config.hpp"
#include "fovea/client/net/client.hpp"
#include "fovea/client/progress.hpp"
#include "fovea/common/protocol/messages.hpp"

namespace fovea::client::net {

/// What a stats line reports that the other parts of the client own.
struct StatsContext {
  const SyncCounters& sync;
  std::uint64_t decode_dropped = 0;
  std::string profile;
  const std::vector<protocol::RegionSummary>& regions;
  std::int64_t clock_offset_ns = 0;
  const std::optional<robot::RobotState>& robot;
  bool teleop = false;
  std::uint64_t socket_bytes = 0;  ///< the run's, for the summary
};

class RunStats {
 public:
  /// Opens cfg.stats_out (throws InputError naming output.stats_out when it cannot).
  explicit RunStats(const ClientConfig& cfg);

  RunSummary sum;
  std::function<void(const std::string&)> on_line;
  std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();

  void add_bytes(std::size_t n) {
    sum.bytes += n;
    i_bytes_ += n;
  }
  void manifest(const protocol::FrameManifest& fm);
  /// The server's once-a-second Statistics: its stage means go into the summary's components, its
  /// live map's counters and stage means (when it streams a live map) into the summary's live_map,
  /// its part cache's counters (pipeline.part_cache_mb) into the summary's part_cache.
  void server_statistics(const std::string& json);
  void command_round_trip(double ms) {
    sum.command_to_state_ms.add(ms);
    i_cmd_to_state_.add(ms);
  }
  /// The dispersion measure sent with a rate feedback (bytes per second; 0: none).
  /// A capacity probe train received (its measure in bytes per second; 0: it could not be timed).
  void probe(double Bps) {
    ++probe_trains_;
    if (Bps > 0) probe_MBps_ = Bps / 1e6;
  }
  void dispersion(double Bps) {
    if (Bps > 0) dispersion_MBps_ = Bps / 1e6;
  }
  /// A released frame; `decode_ms` is the CPU time of its own regions.
  void frame(const FrameOut& out, double decode_ms, bool complete);
  /// One line: this interval's figures (then reset), or the run's summary.
  void write(double dt, bool summary, const StatsContext& ctx);

 private:
  nlohmann::json line(double dt, bool summary, const StatsContext& ctx);

  std::ofstream file_;
  ClientProgress progress_;
  nlohmann::json server_stages_;  ///< the server's latest read / fusion / ray-cast means (ms)
  nlohmann::json server_live_map_;  ///< the server's latest live_map object (null: a static map)
  nlohmann::json server_part_cache_;  ///< the server's latest part_cache object (null: off)
  std::chrono::steady_clock::time_point first_frame_, last_frame_;
  std::uint64_t i_frames_ = 0, i_bytes_ = 0, i_complete_ = 0, i_reused_ = 0;
  Samples i_level_;
  int quality_level_ = 0;
  double rate_estimate_MBps_ = 0;
  double dispersion_MBps_ = 0;                   ///< the newest measure sent
  double probe_MBps_ = 0;                        ///< the newest probe train's measure
  std::uint64_t probe_trains_ = 0;               ///< probe trains received
  double i_max_gap_ms_ = 0, max_gap_ms_ = 0;     ///< longest time between two released frames
  Samples i_m2p_, i_c2r_, i_cmd_to_state_;
  std::size_t last_points_ = 0;
};

}  // namespace fovea::client::net
