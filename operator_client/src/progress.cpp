#include "fovea/client/progress.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <nlohmann/json.hpp>

namespace fovea::client {

namespace {

double number(const nlohmann::json& j, const char* key, double fallback = 0) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : fallback;
}

std::string robot_text(const nlohmann::json& r) {
  if (!r.is_object()) return "no state";
  if (r.value("emergency_stop", false)) return "EMERGENCY STOP";
  if (r.value("watchdog_tripped", false)) return "watchdog stop";
  return r.value("holding_control", false) ? "held by this operator" : "not held";
}

std::string ms(double v) { return v < 0 ? std::string("-") : fmt::format("{:.1f}", v); }

}  // namespace

ClientProgress::ClientProgress(double interval_s) : interval_s_(interval_s) {}

std::optional<std::string> ClientProgress::add(const nlohmann::json& j, std::uint64_t complete_total) {
  if (!(interval_s_ > 0)) return std::nullopt;
  const double t = number(j, "t_s");
  dt_ = t - t_last_;
  frames_ += static_cast<std::uint64_t>(number(j, "frames"));
  bytes_ += static_cast<std::uint64_t>(number(j, "bytes"));
  const auto& m2p = j.contains("motion_to_photon_ms") ? j["motion_to_photon_ms"] : nlohmann::json();
  if (m2p.is_object() && m2p.contains("p50") && m2p["p50"].is_number()) p50s_.push_back(m2p["p50"].get<double>());
  if (m2p.is_object() && m2p.contains("p99") && m2p["p99"].is_number()) p99_ = std::max(p99_, m2p["p99"].get<double>());
  if (dt_ + 1e-3 < interval_s_) return std::nullopt;

  std::string line;
  const std::string profile = j.value("profile", std::string());
  if (frames_ == 0) {
    line = fmt::format("no frame in the last {:.0f} s ({})", dt_,
                       profile.empty() ? "not connected" : "connected, profile " + profile);
  } else {
    double p50 = -1;
    if (!p50s_.empty()) {
      std::nth_element(p50s_.begin(), p50s_.begin() + p50s_.size() / 2, p50s_.end());
      p50 = p50s_[p50s_.size() / 2];
    }
    const std::uint64_t complete = complete_total - std::min(complete_total, complete_before_);
    line = fmt::format("{} {:.1f} fps, m2p p50 {} ms p99 {} ms, {:.2f} MB/s, {:.0f}% complete, {} points", profile,
                       frames_ / dt_, ms(p50), ms(p99_), bytes_ / dt_ / 1e6,
                       100.0 * std::min<std::uint64_t>(complete, frames_) / frames_,
                       static_cast<std::uint64_t>(number(j, "points_per_frame")));
  }
  if (j.contains("robot") && !j["robot"].is_null()) line += "; robot: " + robot_text(j["robot"]);
  t_last_ = t;
  frames_ = bytes_ = 0;
  complete_before_ = complete_total;
  p50s_.clear();
  p99_ = -1;
  return line;
}

std::string summary_line(const nlohmann::json& s) {
  const double frames = number(s, "frames");
  const auto& m2p = s.contains("motion_to_photon_ms") ? s["motion_to_photon_ms"] : nlohmann::json();
  auto pct = [&](const char* k) { return m2p.is_object() && m2p.contains(k) && m2p[k].is_number() ? m2p[k].get<double>() : -1.0; };
  return fmt::format("run: {} frames in {:.1f} s ({:.1f} fps), m2p p50 {} ms p99 {} ms, {:.2f} MB/s, {:.0f}% complete",
                     static_cast<std::uint64_t>(frames), number(s, "t_s"), number(s, "fps"), ms(pct("p50")),
                     ms(pct("p99")), number(s, "bandwidth_MBps"),
                     frames > 0 ? 100.0 * number(s, "complete_frames") / frames : 0.0);
}

std::string no_frame_reason(const ClientConfig& cfg, const RunSummary& sum) {
  const std::string refused = "server refused the connection: ";
  if (sum.connects == 0 && sum.last_problem.rfind(refused, 0) == 0)
    return "refused by " + cfg.server + ": " + sum.last_problem.substr(refused.size());
  if (sum.connects == 0) {
    const std::string why = sum.last_problem.empty() ? "no answer" : sum.last_problem;
    return "never connected to " + cfg.server + " (" + why + "; is remote_server running and listening there?)";
  }
  if (sum.gaze_samples == 0)
    return "connected to " + cfg.server + ", but the gaze source " + cfg.gaze +
           " gave no sample (frames are cut around the operator's gaze; is the eye tracker sending?)";
  return "connected to " + cfg.server + " and sent " + std::to_string(sum.gaze_samples) +
         " gaze samples, but no frame was released" +
         (sum.last_problem.empty() ? std::string() : " (last problem: " + sum.last_problem + ")");
}

}  // namespace fovea::client
