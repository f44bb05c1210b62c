#include "fovea/server/progress.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>

#include "fovea/server/fusion/fusion_map_source.hpp"

namespace fovea::server {

ServerProgress::ServerProgress(double interval_s, std::shared_ptr<const MapSource> map)
    : interval_s_(interval_s), map_(std::move(map)) {}

std::string ServerProgress::map_text(double dt_s) {
  const auto snap = map_ ? map_->latest() : nullptr;
  const auto* live = dynamic_cast<const fusion::FusionMapSource*>(map_.get());
  if (!live) return fmt::format("map: static, {} points", snap ? snap->points.size() : 0);
  const std::uint64_t fused = live->frames_fused();
  std::string s = fmt::format("map: live, {} stable surfels, {} frames fused", snap ? snap->points.size() : 0, fused);
  if (live->finished()) {
    const std::string err = live->error();
    s += err.empty() ? " (source ended; streaming the last map)" : " (fusion stopped: " + err + ")";
  } else if (dt_s > 0) {
    s += fmt::format(" ({:.1f}/s)", (fused - std::min(fused, fused_before_)) / dt_s);
  }
  if (snap) {  // the map's own counters, as of the snapshot being streamed
    const auto& l = snap->live;
    const double stable_pct = l.surfels ? 100.0 * static_cast<double>(l.stable_surfels) / static_cast<double>(l.surfels) : 0.0;
    s += fmt::format("; {} surfels ({:.0f} % stable), {} frames skipped, tracking {}", l.surfels, stable_pct,
                     l.frames_skipped, l.frames_lost ? fmt::format("lost {} times", l.frames_lost) : std::string("ok"));
  }
  return s;
}

std::optional<std::string> ServerProgress::add(const std::vector<OperatorTally>& ops, Clock::time_point now) {
  if (!(interval_s_ > 0)) return std::nullopt;
  if (!last_) {  // the first call starts the first interval
    last_ = now;
    before_ = ops;
    return std::nullopt;
  }
  const double dt = std::chrono::duration<double>(now - *last_).count();
  if (dt + 1e-3 < interval_s_) return std::nullopt;
  const auto snap = map_ ? map_->latest() : nullptr;
  const std::uint64_t version = snap ? snap->version : 0;
  const auto* live = dynamic_cast<const fusion::FusionMapSource*>(map_.get());
  const bool ended = live && live->finished();
  const bool news = version != version_before_ || (ended && !source_end_told_);
  if (ops.empty() && before_.empty() && !news && last_idle_ &&
      std::chrono::duration<double>(now - *last_idle_).count() < 60)
    return std::nullopt;

  std::string per;
  std::uint64_t bytes = 0;
  for (const auto& o : ops) {
    const auto it = std::find_if(before_.begin(), before_.end(), [&](const OperatorTally& b) { return b.session == o.session; });
    const std::uint64_t f0 = it == before_.end() ? 0 : it->frames, b0 = it == before_.end() ? 0 : it->bytes_sent;
    bytes += o.bytes_sent - std::min(o.bytes_sent, b0);
    per += fmt::format("{}{} {} {:.1f} fps", per.empty() ? "" : ", ", o.name, o.profile, (o.frames - std::min(o.frames, f0)) / dt);
  }
  std::string line = fmt::format("{} operator{}{}, {:.2f} MB/s; {}", ops.size(), ops.size() == 1 ? "" : "s",
                                 per.empty() ? "" : " (" + per + ")", bytes / dt / 1e6, map_text(dt));
  if (ended) source_end_told_ = true;
  if (ops.empty()) last_idle_ = now;
  last_ = now;
  before_ = ops;
  version_before_ = version;
  fused_before_ = live ? live->frames_fused() : 0;
  return line;
}

}  // namespace fovea::server
