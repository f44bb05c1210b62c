#include "fovea/server/fusion/fusion_map_source.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <limits>
#include <stdexcept>

#include "fovea/common/error.hpp"
#include "fovea/server/fusion/tracker.hpp"
#include "fovea/server/gaze/live_raycaster.hpp"

namespace fovea::server::fusion {

namespace {

/// The pose of a frame as configured: the source's ground truth (track gt) or frame-to-model ICP
/// (track icp), with the tracking-loss policy. `fuse` is false for a frame that must not be fused.
class PoseEstimator {
 public:
  struct Estimate {
    Eigen::Isometry3d pose;
    bool fuse = true;
  };
  explicit PoseEstimator(const FusionConfig& config) : config_(config) {
    if (config_.track != "gt" && config_.track != "icp")
      throw InputError("fusion.track: '" + config_.track + "' is not gt or icp");
    TrackerConfig t;
    t.threads = config_.threads;
    t.on_loss = config_.on_loss;
    tracker_ = Tracker(t);
  }
  Estimate estimate(const capture::Frame& frame, SurfelMap& map) {
    if (config_.track == "gt") {
      if (!frame.T_world_camera)
        throw InputError(frame.origin + ": frame " + std::to_string(frame.index) +
                         ": no ground-truth pose (fusion.track gt needs a source with poses)");
      return {*frame.T_world_camera, true};
    }
    if (!started_ || map.size() == 0) {
      // The first frame anchors the map: at the source's pose when it has one (so the map frame is
      // the source's world), at the identity otherwise.
      if (!started_) last_good_ = frame.T_world_camera.value_or(Eigen::Isometry3d::Identity());
      started_ = true;
      return {last_good_, true};
    }
    const TrackResult r = tracker_.track(frame, map, last_good_);
    if (!r.lost) {
      last_good_ = r.T_world_camera;
      return {last_good_, true};
    }
    if (config_.on_loss == "reset") {
      spdlog::warn("tracking lost at frame {} ({}): starting a new map at the last good pose", frame.index, r.reason);
      map.clear();
      return {last_good_, true};
    }
    spdlog::warn("tracking lost at frame {} ({}): not fused, relocalizing against the model from the last good pose",
                 frame.index, r.reason);
    return {last_good_, false};
  }

 private:
  FusionConfig config_;
  Tracker tracker_;
  bool started_ = false;
  Eigen::Isometry3d last_good_ = Eigen::Isometry3d::Identity();
};

}  // namespace

std::vector<StampedPose> fuse_source(capture::FrameSource& source, SurfelMap& map, const FusionConfig& config,
                                     std::uint64_t max_frames) {
  PoseEstimator estimator(config);
  std::vector<StampedPose> poses;
  capture::Frame frame;
  while ((max_frames == 0 || poses.size() < max_frames) && source.read(frame)) {
    const auto e = estimator.estimate(frame, map);
    if (e.fuse) map.fuse(frame, e.pose);
    poses.push_back({frame.timestamp_ns, e.pose});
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
    LiveRaycaster caster;
    std::uint64_t version = 0;
    PoseEstimator estimator(config_);
    while (!stop_) {
      const auto t_read = Clock::now();
      if (!source_->read(frame)) break;
      const auto t_fuse = Clock::now();
      const auto e = estimator.estimate(frame, map);
      const Eigen::Isometry3d pose = e.pose;
      const FuseStats st = e.fuse ? map.fuse(frame, pose) : FuseStats{};
      auto snap = std::make_shared<MapSnapshot>();
      snap->points = map.to_cloud(true);
      // The gaze ray caster of this very frame: its stable-set changes committed into the live
      // caster (a few ms), published with the points.
      snap->raycaster = caster.commit(map.take_stable_changes());
      snap->read_ms = std::chrono::duration<float, std::milli>(t_fuse - t_read).count();
      snap->fusion_ms = std::chrono::duration<float, std::milli>(Clock::now() - t_fuse).count();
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
      {
        std::lock_guard<std::mutex> lock(mutex_);
        snapshot_ = std::move(snap);
      }
      ++frames_;
      spdlog::debug("fusion: frame {}: {} surfels ({} stable), +{} ~{} merged {} removed {}+{}; ray caster {} -{} +{} in {:.2f} ms",
                    frame.index, map.size(), map.stable_count(), st.added, st.associated, st.merged,
                    st.removed_unstable, st.removed_free_space, caster.last_commit().discs,
                    caster.last_commit().removed, caster.last_commit().upserted, caster.last_commit().total_ms);
    }
  } catch (const std::exception& e) {
    spdlog::error("fusion: {}", e.what());
    std::lock_guard<std::mutex> lock(mutex_);
    error_ = e.what();
  }
  finished_ = true;
}

}  // namespace fovea::server::fusion
