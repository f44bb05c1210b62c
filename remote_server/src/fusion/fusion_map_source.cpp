#include "fovea/server/fusion/fusion_map_source.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <limits>
#include <stdexcept>

#include "fovea/common/error.hpp"
#include "fovea/server/fusion/live_lod.hpp"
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
  /// `m` is map.measure(frame) (tracking and fusion share it).
  Estimate estimate(const capture::Frame& frame, const MeasurementMaps& m, SurfelMap& map) {
    track_ms_ = 0;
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
    const auto t0 = std::chrono::steady_clock::now();
    const TrackResult r = tracker_.track(m, map, last_good_);
    track_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (!r.lost) {
      last_good_ = r.T_world_camera;
      return {last_good_, true};
    }
    if (config_.on_loss == "reset") {
      ++lost_;
      spdlog::warn("tracking lost at frame {} ({}): starting a new map at the last good pose", frame.index, r.reason);
      map.clear();
      return {last_good_, true};
    }
    ++lost_;
    spdlog::warn("tracking lost at frame {} ({}): not fused, relocalizing against the model from the last good pose",
                 frame.index, r.reason);
    return {last_good_, false};
  }
  /// Milliseconds the last estimate spent tracking (0 under track gt or for a map's first frame).
  double track_ms() const { return track_ms_; }
  std::uint64_t lost() const { return lost_; }

 private:
  FusionConfig config_;
  Tracker tracker_;
  bool started_ = false;
  double track_ms_ = 0;
  std::uint64_t lost_ = 0;
  Eigen::Isometry3d last_good_ = Eigen::Isometry3d::Identity();
};

}  // namespace

std::vector<StampedPose> fuse_source(capture::FrameSource& source, SurfelMap& map, const FusionConfig& config,
                                     std::uint64_t max_frames) {
  PoseEstimator estimator(config);
  std::vector<StampedPose> poses;
  capture::Frame frame;
  while ((max_frames == 0 || poses.size() < max_frames) && source.read(frame)) {
    const MeasurementMaps m = map.measure(frame);
    const auto e = estimator.estimate(frame, m, map);
    if (e.fuse) map.fuse(m, e.pose);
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

FusionMapSource::FusionMapSource(std::unique_ptr<capture::FrameSource> source, FusionConfig config,
                                 LiveMapOptions options)
    : source_(std::move(source)), config_(std::move(config)), options_(options) {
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

namespace {

/// The snapshots the fusion thread has published, so that one no reader holds any more is rebuilt
/// in place: its point buffer is reused (a fresh multi-megabyte vector a frame costs its page
/// faults and zeroing, as much as the copy itself). A snapshot is only reused once this pool holds
/// the only reference: it is no longer the latest (snapshot_ holds that) and no pipeline frame
/// still reads it, and as it is no longer published nobody can take a new reference to it.
class SnapshotPool {
 public:
  std::shared_ptr<MapSnapshot> next() {
    std::shared_ptr<MapSnapshot>* free = nullptr;
    for (auto& p : pool_) {
      if (p.use_count() != 1) continue;
      std::atomic_thread_fence(std::memory_order_acquire);  // the last reader's accesses come before ours
      p->raycaster.reset();  // an unused view keeps no blocks alive
      p->lod.reset();        // nor an unused multi-resolution map (LiveLod reuses it)
      if (!free) free = &p;
    }
    if (!free) {
      auto fresh = std::make_shared<MapSnapshot>();
      if (pool_.size() < kSize) pool_.push_back(fresh);
      else pool_[next_evict_++ % kSize] = fresh;  // all held: let one go to its readers
      return fresh;
    }
    Cloud keep = std::move((*free)->points);
    **free = MapSnapshot{};
    (*free)->points = std::move(keep);
    return *free;
  }

 private:
  static constexpr std::size_t kSize = 4;
  std::vector<std::shared_ptr<MapSnapshot>> pool_;
  std::size_t next_evict_ = 0;
};

/// The one-frame slot between the reader thread and the fusion thread.
struct FrameSlot {
  std::mutex m;
  std::condition_variable cv;
  capture::Frame frame;
  bool full = false, ended = false, quit = false;
  std::string error;
  double read_ms = 0;  ///< of the frame in the slot, pacing waits excluded
  std::uint64_t read = 0, skipped = 0;
};

}  // namespace

void FusionMapSource::run() {
  using Clock = std::chrono::steady_clock;
  auto ms = [](Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); };
  FrameSlot slot;
  // A paced source drops the frames that come due while its reader waits (latest wins), so the
  // reader asks for a frame only once fusion has taken the last one: the next frame is read (for a
  // synthetic camera: rendered) while fusion works on this one, and none is read only to be
  // replaced. A live device's frames come anyway: they replace an untaken one in the slot.
  const bool read_when_taken = options_.skip_when_behind && source_->drop_late_frames(true);
  std::thread reader([&] {
    capture::Frame f;
    try {
      for (;;) {
        if (read_when_taken) {
          std::unique_lock<std::mutex> lock(slot.m);
          slot.cv.wait(lock, [&] { return !slot.full || slot.quit; });
          if (slot.quit) break;
        }
        const auto t0 = Clock::now();
        if (!source_->read(f)) break;
        const double read_ms = std::max(0.0, ms(Clock::now() - t0) - source_->last_wait_ms());
        const std::uint64_t dropped = source_->last_dropped();
        std::unique_lock<std::mutex> lock(slot.m);
        if (!options_.skip_when_behind) slot.cv.wait(lock, [&] { return !slot.full || slot.quit; });
        if (slot.quit) break;
        if (slot.full) ++slot.skipped;  // fusion is behind: the newest frame replaces it
        std::swap(slot.frame, f);
        slot.full = true;
        slot.read_ms = read_ms;
        // The source's frames: those dropped while fusion was busy count as read and skipped.
        slot.read += 1 + dropped;
        slot.skipped += dropped;
        slot.cv.notify_all();
      }
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(slot.m);
      slot.error = e.what();
    }
    std::lock_guard<std::mutex> lock(slot.m);
    slot.ended = true;
    slot.cv.notify_all();
  });
  auto stop_reader = [&] {
    {
      std::lock_guard<std::mutex> lock(slot.m);
      slot.quit = true;
    }
    slot.cv.notify_all();
    if (reader.joinable()) reader.join();
  };
  try {
    SurfelMap map(config_);
    capture::Frame frame;
    LiveRaycaster caster;
    std::unique_ptr<LiveLod> lod = options_.lod ? std::make_unique<LiveLod>() : nullptr;
    SnapshotPool pool;
    std::uint64_t version = 0;
    std::shared_ptr<const rate::CellVersions> cells;  // of the last snapshot (region reuse)
    PoseEstimator estimator(config_);
    MapSnapshot::LiveStats sums;  // sums over the frames fused (counters as they are)
    while (!stop_) {
      double read_ms = 0;
      {
        std::unique_lock<std::mutex> lock(slot.m);
        while (!slot.full && !slot.ended && !stop_) slot.cv.wait_for(lock, std::chrono::milliseconds(50));
        if (stop_) break;
        if (!slot.full) {
          if (!slot.error.empty()) throw std::runtime_error(slot.error);
          break;  // the source has ended
        }
        std::swap(frame, slot.frame);
        slot.full = false;
        read_ms = slot.read_ms;
        sums.frames_read = slot.read;
        sums.frames_skipped = slot.skipped;
        slot.cv.notify_all();
      }
      skipped_ = sums.frames_skipped;
      const auto t_fuse = Clock::now();
      const MeasurementMaps m = map.measure(frame);
      const auto e = estimator.estimate(frame, m, map);
      const Eigen::Isometry3d pose = e.pose;
      const FuseStats st = e.fuse ? map.fuse(m, pose) : FuseStats{};
      const auto t_snap = Clock::now();
      std::shared_ptr<MapSnapshot> snap = pool.next();
      map.to_cloud(true, snap->points, snap->bounds_min, snap->bounds_max);
      // The gaze ray caster of this very frame: its stable-set changes committed into the live
      // caster, published with the points (part of snapshot_ms).
      const DiscChanges changes = map.take_stable_changes();
      if (lod) snap->lod = lod->commit(changes);  // the same changes: its points are the caster's discs
      snap->raycaster = caster.commit(changes);
      const auto t_done = Clock::now();
      snap->read_ms = static_cast<float>(read_ms);
      snap->fusion_ms = static_cast<float>(ms(t_done - t_fuse));
      snap->capture_time_ns =
          std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
      snap->camera = pose;
      snap->version = ++version;
      if (options_.cell_versions) snap->cells = cells = rate::CellVersions::next(cells.get(), snap->points, snap->version);
      // Counters and per-stage means over the frames fused so far.
      if (e.fuse) {
        ++sums.frames_fused;
        sums.read_ms += read_ms, sums.track_ms += estimator.track_ms(), sums.measure_ms += m.measure_ms;
        sums.index_ms += st.index_ms, sums.associate_ms += st.associate_ms, sums.update_ms += st.update_ms;
        sums.clean_ms += st.clean_ms, sums.snapshot_ms += ms(t_done - t_snap), sums.fusion_ms += ms(t_done - t_fuse);
        if (lod) sums.lod_ms += lod->last_commit().ms;
      }
      sums.frames_lost = estimator.lost();
      MapSnapshot::LiveStats& live = snap->live;
      live = sums;
      const double n = static_cast<double>(std::max<std::uint64_t>(1, sums.frames_fused));
      for (double* v : {&live.read_ms, &live.track_ms, &live.measure_ms, &live.index_ms, &live.associate_ms,
                        &live.update_ms, &live.clean_ms, &live.snapshot_ms, &live.fusion_ms, &live.lod_ms})
        *v /= n;
      live.surfels = map.size();
      live.stable_surfels = snap->points.size();
      {
        std::lock_guard<std::mutex> lock(mutex_);
        snapshot_ = std::move(snap);
      }
      ++frames_;
      spdlog::debug("fusion: frame {}: {} surfels, +{} ~{} merged {} removed {}+{}, {:.1f} ms; ray caster {} discs -{} +{} in {:.2f} ms",
                    frame.index, map.size(), st.added, st.associated, st.merged, st.removed_unstable,
                    st.removed_free_space, ms(t_done - t_fuse), caster.last_commit().discs,
                    caster.last_commit().removed, caster.last_commit().upserted, caster.last_commit().total_ms);
    }
    stop_reader();
  } catch (const std::exception& e) {
    spdlog::error("fusion: {}", e.what());
    std::lock_guard<std::mutex> lock(mutex_);
    error_ = e.what();
  }
  stop_reader();
  finished_ = true;
}

}  // namespace fovea::server::fusion
