#include "fovea/server/fusion/fusion_map_source.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <limits>
#include <stdexcept>

#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server::fusion {

FusionMapSource::FusionMapSource(std::unique_ptr<capture::FrameSource> source, FusionConfig config)
    : source_(std::move(source)), config_(std::move(config)) {
  if (!source_) throw std::invalid_argument("FusionMapSource: null source");
  thread_ = std::thread([this] { run(); });
}

FusionMapSource::~FusionMapSource() { stop(); }

void FusionMapSource::stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

std::shared_ptr<const MapSnapshot> FusionMapSource::latest() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return snapshot_;
}

std::string FusionMapSource::error() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return error_;
}

void FusionMapSource::run() {
  using Clock = std::chrono::steady_clock;
  try {
    SurfelMap map(config_);
    capture::Frame frame;
    std::shared_ptr<const GazeRaycaster> caster;
    Clock::time_point last_build{};
    const auto build_period = std::chrono::duration<double>(1.0 / config_.raycaster_rate_hz);
    std::uint64_t version = 0;
    if (config_.track != "gt") throw InputError("fusion.track: '" + config_.track + "' is not available in the live map yet (use gt)");
    while (!stop_) {
      if (!source_->read(frame)) break;
      if (!frame.T_world_camera)
        throw InputError(frame.origin + ": frame " + std::to_string(frame.index) +
                         ": no ground-truth pose (fusion.track: gt needs a source with poses)");
      const Eigen::Isometry3d pose = *frame.T_world_camera;
      const FuseStats st = map.fuse(frame, pose);
      auto snap = std::make_shared<MapSnapshot>();
      snap->points = map.to_cloud(true);
      snap->capture_time_ns =
          std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
      snap->camera = pose;
      snap->version = ++version;
      if (!snap->points.empty()) {
        Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity()), hi = -lo;
        for (const Point& p : snap->points) {
          const Eigen::Vector3f q(p.x, p.y, p.z);
          lo = lo.cwiseMin(q), hi = hi.cwiseMax(q);
        }
        snap->bounds_min = lo, snap->bounds_max = hi;
      }
      const auto now = Clock::now();
      if (!caster || now - last_build >= build_period) {
        auto next = std::make_shared<GazeRaycaster>();
        const auto discs = map.to_discs(true);
        next->build(discs);
        caster = std::move(next);
        last_build = now;
      }
      snap->raycaster = caster;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        snapshot_ = std::move(snap);
      }
      ++frames_;
      spdlog::debug("fusion: frame {}: {} surfels ({} stable), +{} ~{} merged {} removed {}+{}", frame.index,
                    map.size(), map.stable_count(), st.added, st.associated, st.merged, st.removed_unstable,
                    st.removed_free_space);
    }
  } catch (const std::exception& e) {
    spdlog::error("fusion: {}", e.what());
    std::lock_guard<std::mutex> lock(mutex_);
    error_ = e.what();
  }
  finished_ = true;
}

}  // namespace fovea::server::fusion
