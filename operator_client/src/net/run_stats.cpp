// The operator client's statistics lines. See run_stats.hpp.
#include "run_stats.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "fovea/common/error.hpp"

namespace fovea::client::net {

namespace {

nlohmann::json pct(const Samples& s) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"mean", s.empty() ? nlohmann::json(nullptr) : num(s.mean())},
          {"p50", num(s.percentile(50))},
          {"p95", num(s.percentile(95))},
          {"p99", num(s.percentile(99))}};
}

nlohmann::json mean(const Samples& x) { return x.empty() ? nlohmann::json(nullptr) : nlohmann::json(x.mean()); }

nlohmann::json robot_json(const std::optional<robot::RobotState>& robot) {
  if (!robot) return nullptr;
  const auto& st = *robot;
  return {{"holding_control", bool(st.flags & robot::state_flags::kHoldingControl)},
          {"watchdog_tripped", bool(st.flags & robot::state_flags::kWatchdogTripped)},
          {"emergency_stop", bool(st.flags & robot::state_flags::kEmergencyStop)},
          {"q_rad", st.q_rad},
          {"gripper_width_m", st.gripper_width_m},
          {"clamped", st.clamped_count},
          {"dropped_stale", st.dropped_stale_count},
          {"dropped_out_of_order", st.dropped_out_of_order_count}};
}

}  // namespace

RunStats::RunStats(const ClientConfig& cfg) : progress_(cfg.progress_interval_s) {
  if (!cfg.stats_out.empty()) {
    file_.open(cfg.stats_out);
    if (!file_) throw_input_error("output.stats_out", "cannot open '" + cfg.stats_out + "' for writing");
  }
}

void RunStats::manifest(const protocol::FrameManifest& fm) {
  sum.partition_ms.add(fm.partition_ms);
  sum.sampling_ms.add(fm.sampling_ms);
  sum.encoding_ms.add(fm.encoding_ms);
  double bytes = 0;
  for (const auto& reg : fm.regions) {
    bytes += reg.bytes;
    if (reg.unchanged_since) ++sum.regions_reused, ++i_reused_;
  }
  sum.frame_bytes.add(bytes);
  quality_level_ = fm.quality_level;
  rate_estimate_MBps_ = fm.rate_estimate_MBps;
  sum.quality_level.add(fm.quality_level);
  i_level_.add(fm.quality_level);
}

void RunStats::server_statistics(const std::string& json) {
  spdlog::debug("server stats: {}", json);
  const auto j = nlohmann::json::parse(json, nullptr, /*allow_exceptions=*/false);
  if (j.is_object() && j.contains("stages_ms") && j["stages_ms"].is_object()) server_stages_ = j["stages_ms"];
  if (j.is_object() && j.contains("live_map") && j["live_map"].is_object()) server_live_map_ = j["live_map"];
  if (j.is_object() && j.contains("part_cache") && j["part_cache"].is_object()) server_part_cache_ = j["part_cache"];
}

void RunStats::frame(const FrameOut& out, double decode_ms, bool complete) {
  sum.frame_decode_ms.add(decode_ms);
  ++sum.frames;
  const auto now = std::chrono::steady_clock::now();
  if (sum.frames > 1) {
    const double gap_ms = std::chrono::duration<double, std::milli>(now - (sum.frames == 2 ? first_frame_ : last_frame_)).count();
    i_max_gap_ms_ = std::max(i_max_gap_ms_, gap_ms);
    max_gap_ms_ = std::max(max_gap_ms_, gap_ms);
  }
  (sum.frames == 1 ? first_frame_ : last_frame_) = now;
  if (complete) ++sum.complete_frames, ++i_complete_;
  ++i_frames_;
  sum.motion_to_photon_ms.add(out.motion_to_photon_ms);
  sum.capture_to_ready_ms.add(out.capture_to_ready_ms);
  sum.points_per_frame.add(static_cast<double>(out.points));
  i_m2p_.add(out.motion_to_photon_ms);
  i_c2r_.add(out.capture_to_ready_ms);
  last_points_ = out.points;
  sum.profile = out.profile;
}

nlohmann::json RunStats::line(double dt, bool summary, const StatsContext& ctx) {
  const Samples& m2p = summary ? sum.motion_to_photon_ms : i_m2p_;
  const Samples& c2r = summary ? sum.capture_to_ready_ms : i_c2r_;
  const std::uint64_t frames = summary ? sum.frames : i_frames_, bytes = summary ? sum.bytes : i_bytes_;
  nlohmann::json regions = nlohmann::json::array();
  for (const auto& r : ctx.regions) regions.push_back({{"points", r.points}, {"bytes", r.bytes}, {"voxel_size_m", r.voxel_size_m}});
  const auto& sc = ctx.sync;
  nlohmann::json j = {{"t_s", std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()},
                      {"frames", frames},
                      {"fps", dt > 0 ? frames / dt : 0.0},
                      {"bytes", bytes},
                      {"bandwidth_MBps", dt > 0 ? bytes / dt / 1e6 : 0.0},
                      {"motion_to_photon_ms", pct(m2p)},
                      {"capture_to_ready_ms", pct(c2r)},
                      {"points_per_frame", last_points_},
                      {"regions", regions},
                      {"late_chunks", sc.late_chunks},
                      {"out_of_order_chunks", sc.out_of_order_chunks},
                      {"dropped_frames", sc.dropped_frames},
                      {"filled_regions", sc.filled_regions},
                      {"decode_dropped", ctx.decode_dropped},
                      {"profile", ctx.profile},
                      {"clock_offset_ms", ctx.clock_offset_ns / 1e6},
                      {"robot", robot_json(ctx.robot)},
                      {"connects", sum.connects}};
  if (ctx.teleop) j["cmd_to_state_ms"] = pct(summary ? sum.command_to_state_ms : i_cmd_to_state_);
  j["complete_frames"] = summary ? sum.complete_frames : i_complete_;
  // Rate control (docs/RATE.md): the level and the server's estimate of the newest manifest, the
  // mean level and the regions sent as "unchanged" over the line's frames, the share of complete frames.
  j["quality_level"] = quality_level_;
  j["rate_estimate_MBps"] = rate_estimate_MBps_;
  j["dispersion_MBps"] = dispersion_MBps_;
  j["probe_MBps"] = probe_MBps_;
  j["probe_trains"] = probe_trains_;
  // The longest stall: time between two released frames over the line (the run for the summary).
  j["max_frame_gap_ms"] = summary ? max_gap_ms_ : i_max_gap_ms_;
  const Samples& levels = summary ? sum.quality_level : i_level_;
  j["mean_quality_level"] = levels.empty() ? 0.0 : levels.mean();
  j["regions_reused"] = summary ? sum.regions_reused : i_reused_;
  j["complete_share"] = frames ? static_cast<double>(summary ? sum.complete_frames : i_complete_) / static_cast<double>(frames) : 0.0;
  if (!summary) return j;
  sum.socket_bytes = ctx.socket_bytes;
  j["summary"] = true;
  j["socket_bytes"] = sum.socket_bytes;
  j["decode_ms"] = pct(sum.decode_ms);
  j["components_ms"] = {{"partition", mean(sum.partition_ms)}, {"sampling", mean(sum.sampling_ms)},
                        {"encoding", mean(sum.encoding_ms)},   {"decoding", mean(sum.frame_decode_ms)},
                        {"conversion", mean(sum.conversion_ms)}};
  for (const char* k : {"read", "fusion", "ray_cast"})
    j["components_ms"][k] = server_stages_.is_object() && server_stages_.contains(k) && server_stages_[k].is_number()
                                ? server_stages_[k]
                                : nlohmann::json(nullptr);
  j["live_map"] = server_live_map_;  // frames fused / skipped / lost and per-stage means since the map started
  j["part_cache"] = server_part_cache_;  // the server's, since it started: hits, misses, bytes held (docs/LOD.md "Parts")
  j["bytes_per_frame"] = mean(sum.frame_bytes);
  // The rate while frames flow (first to last frame), without the connection's set-up.
  const double flow_s = sum.frames > 1 ? std::chrono::duration<double>(last_frame_ - first_frame_).count() : 0;
  j["streaming_fps"] = flow_s > 0 ? nlohmann::json((sum.frames - 1) / flow_s) : nlohmann::json(nullptr);
  j["mean_points_per_frame"] = sum.points_per_frame.empty() ? 0.0 : sum.points_per_frame.mean();
  if (ctx.teleop) {
    nlohmann::json t = nlohmann::json::array();
    for (const auto& r : sum.targets) t.push_back({{"name", r.name}, {"error_mm", r.error_mm}});
    j["teleop"] = {{"targets", t},
                   {"task_time_s", sum.task_time_s},
                   {"cmd_to_state_ms", pct(sum.command_to_state_ms)},
                   {"cmd_to_state_p99_ms", sum.command_to_state_ms.empty() ? nlohmann::json(nullptr)
                                                                           : nlohmann::json(sum.command_to_state_ms.percentile(99))}};
  }
  if (!sum.fatal_error.empty()) j["error"] = sum.fatal_error;
  return j;
}

void RunStats::write(double dt, bool summary, const StatsContext& ctx) {
  const nlohmann::json j = line(dt, summary, ctx);
  const std::string text = j.dump();
  if (file_.is_open()) {
    file_ << text << "\n";
    file_.flush();
  }
  if (on_line) on_line(text);
  spdlog::debug("{}", summary ? "summary " + text : text);
  if (summary)
    spdlog::info("{}", summary_line(j));
  else if (const auto human = progress_.add(j, sum.complete_frames))
    spdlog::info("{}", *human);
  i_frames_ = i_bytes_ = i_complete_ = i_reused_ = 0;
  i_max_gap_ms_ = 0;
  i_level_.clear();
  i_cmd_to_state_.clear();
  i_m2p_.clear();
  i_c2r_.clear();
}

}  // namespace fovea::client::net
