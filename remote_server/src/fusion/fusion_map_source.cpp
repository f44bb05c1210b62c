#include "fovea/server/fusion/fusion_map_source.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <limits>
#include <stdexcept>

#include "fovea/common/error.hpp"
#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::server::fusion {

namespace {

/// The pose of a frame as configured: the source's ground truth (track gt) or the tracker's estimate.
class PoseEstimator {
 public:
  explicit PoseEstimator(const FusionConfig& config) : config_(config) {
    if (config_.track != "gt")
      throw InputError("fusion.track: '" + config_.track + "' is not available yet (use gt)");
  }
  Eigen::Isometry3d estimate(const capture::Frame& frame, const SurfelMap& /*map*/) {
    if (!frame.T_world_camera)
      throw InputError(frame.origin + ": frame " + std::to_string(frame.index) +
                       ": no ground-truth pose (fusion.track gt needs a source with poses)");
    return *frame.T_world_camera;
  }

 private:
  FusionConfig config_;
};

}  // namespace

std::vector<StampedPose> fuse_source(capture::FrameSource& source, SurfelMap& map, const FusionConfig& config,
                                     std::uint64_t max_frames) {
  PoseEstimator estimator(config);
  std::vector<StampedPose> poses;
  capture::Frame frame;
  while ((max_frames == 0 || poses.size() < max_frames) && source.read(frame)) {
    const Eigen::Isometry3d pose = estimator.estimate(frame, map);
    map.fuse(frame, pose);
    poses.push_back({frame.timestamp_ns, pose});
  }
  return poses;
}

void write_tum_trajectory(const std::string& path, const std::vector<StampedPose>& poses) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(path + ": cannot open for writing");
  out << "# timestamp tx ty tz qx qy qz qw\n";
  char line[256];
  for (const StampedPose& p : poses) {
    const Eigen::Quaterniond q(p.T_world_camera.linear());
    const Eigen::Vector3d t = p.T_world_camera.translation();
    std::snprintf(line, sizeof line, "%.6f %.6f %.6f %.6f %.7f %.7f %.7f %.7f\n",
                  static_cast<double>(p.timestamp_ns) * 1e-9, t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
    out << line;
  }
  if (!out) throw std::runtime_error(path + ": write failed");
}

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
    PoseEstimator estimator(config_);
    bool caster_current = true;
    while (!stop_) {
      if (!source_->read(frame)) break;
      const Eigen::Isometry3d pose = estimator.estimate(frame, map);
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
      if (!caster || caster->size() == 0 || now - last_build >= build_period) {
        auto next = std::make_shared<GazeRaycaster>();
        const auto discs = map.to_discs(true);
        next->build(discs);
        caster = std::move(next);
        last_build = now;
      }
      snap->raycaster = caster;
      caster_current = last_build == now;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        snapshot_ = std::move(snap);
      }
      ++frames_;
      spdlog::debug("fusion: frame {}: {} surfels ({} stable), +{} ~{} merged {} removed {}+{}", frame.index,
                    map.size(), map.stable_count(), st.added, st.associated, st.merged, st.removed_unstable,
                    st.removed_free_space);
    }
    if (!caster_current) {
      // The source has ended: the final map gets a ray caster in step with it (same points, same version).
      auto snap = std::make_shared<MapSnapshot>(*latest());
      auto next = std::make_shared<GazeRaycaster>();
      next->build(map.to_discs(true));
      snap->raycaster = std::move(next);
      std::lock_guard<std::mutex> lock(mutex_);
      snapshot_ = std::move(snap);
    }
  } catch (const std::exception& e) {
    spdlog::error("fusion: {}", e.what());
    std::lock_guard<std::mutex> lock(mutex_);
    error_ = e.what();
  }
  finished_ = true;
}

}  // namespace fovea::server::fusion
