// Live map speed: fusion (and ICP tracking) of 640×480 frames (target ≥ 30 frames/s on two cores),
// the gaze ray cast on a 1-million-surfel map (target ≤ 50 µs per ray) and the ray-caster rebuild
// (target ≤ 10 ms per frame). Frames per second as "fps", per-stage wall times in milliseconds.
// Run: build/bin/bench_fusion [--benchmark_filter=Fusion]
#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <ctime>
#include <filesystem>
#include <limits>
#include <map>
#include <random>
#include <string>

#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/capture/synthetic.hpp"
#include "fovea/server/fusion/fusion_map_source.hpp"
#include "fovea/server/fusion/surfel_map.hpp"
#include "fovea/server/fusion/tracker.hpp"
#include "fovea/server/gaze/raycaster.hpp"
#include "bench_room.hpp"
#include "fovea_test_data.hpp"

namespace {

namespace cap = fovea::server::capture;
namespace fus = fovea::server::fusion;

/// The redkitchen frames, decoded once (decoding is not part of what is measured).
const std::vector<cap::Frame>& redkitchen() {
  static const std::vector<cap::Frame> frames = [] {
    std::vector<cap::Frame> out;
    cap::SourceConfig c;
    c.type = "frames";
    c.path = fovea::test::data_dir() + "/redkitchen";
    c.realtime = false;
    if (!std::filesystem::exists(c.path)) return out;
    auto src = cap::make_source(c);
    cap::Frame f;
    while (src->read(f)) out.push_back(f);
    return out;
  }();
  return frames;
}

void BM_Fusion(benchmark::State& state, bool icp) {
  const auto& frames = redkitchen();
  if (frames.empty()) {
    state.SkipWithError("redkitchen data missing (set FOVEA_DATA_DIR)");
    return;
  }
  fus::FusionConfig cfg;
  cfg.threads = static_cast<int>(state.range(0));
  fus::SurfelMap map(cfg);
  fus::TrackerConfig tc;
  tc.threads = cfg.threads;
  if (state.range(1) > 0) tc.converged_step = static_cast<double>(state.range(1)) * 1e-6;  // µm-scale twist
  const fus::Tracker tracker(tc);
  std::size_t i = 0;
  Eigen::Isometry3d pose = *frames[0].T_world_camera;
  double measure = 0, index = 0, associate = 0, update = 0, clean = 0, track = 0, feed_ms = 0;
  std::size_t surfels = 0, stable = 0, feed = 0, lost = 0, icp_iterations = 0;
  std::vector<Eigen::Isometry3d> estimate, truth;  // of the last pass over the frames
  for (auto _ : state) {
    if (i == frames.size()) {  // start again with an empty map
      i = 0;
      map.clear();
      pose = *frames[0].T_world_camera;
    }
    const cap::Frame& f = frames[i];
    const fus::MeasurementMaps m = map.measure(f);  // shared by tracking and fusion
    if (icp && map.size() > 0) {
      const auto t0 = std::chrono::steady_clock::now();
      const auto r = tracker.track(m, map, pose);
      track += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      if (!r.lost) pose = r.T_world_camera;
      lost += r.lost, icp_iterations += static_cast<std::size_t>(r.iterations);
    } else if (!icp) {
      pose = *f.T_world_camera;
    }
    const auto st = map.fuse(m, pose);
    if (i == 0) estimate.clear(), truth.clear();
    estimate.push_back(pose), truth.push_back(*f.T_world_camera);
    measure += st.measure_ms, index += st.index_ms, associate += st.associate_ms, update += st.update_ms,
        clean += st.clean_ms;
    const auto t1 = std::chrono::steady_clock::now();
    const auto changes = map.take_stable_changes();  // the ray caster's feed, every frame
    feed_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
    feed += changes.upserted.size() + changes.removed.size();
    surfels += map.size();
    ++i;
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["fps"] = benchmark::Counter(n, benchmark::Counter::kIsRate);
  state.counters["measure_ms"] = measure / n;
  state.counters["index_ms"] = index / n;
  state.counters["associate_ms"] = associate / n;
  state.counters["update_ms"] = update / n;
  state.counters["clean_ms"] = clean / n;
  state.counters["track_ms"] = track / n;
  if (icp) {
    state.counters["icp_iterations"] = static_cast<double>(icp_iterations) / n;
    state.counters["lost"] = static_cast<double>(lost);
    if (estimate.size() >= 3) state.counters["ate_mm"] = 1000 * fus::ate_rmse(estimate, truth);
  }
  state.counters["surfels"] = static_cast<double>(surfels) / n;
  state.counters["feed_changes"] = static_cast<double>(feed) / n;
  state.counters["feed_ms"] = feed_ms / n;
  for (const auto& s : map.surfels()) stable += map.stable(s);
  state.counters["stable_end"] = static_cast<double>(stable);
  state.counters["surfels_end"] = static_cast<double>(map.size());
}
BENCHMARK_CAPTURE(BM_Fusion, gt, false)->Args({1, 0})->Args({2, 0})->Unit(benchmark::kMillisecond)->Iterations(100)->UseRealTime();
// icp/T/S: T threads, S the tracker's converged_step in 1e-6 (0: its default; 500 was the default
// before the living-room sweep showed its drift).
BENCHMARK_CAPTURE(BM_Fusion, icp, true)->Args({1, 0})->Args({2, 0})->Args({2, 500})->Unit(benchmark::kMillisecond)->Iterations(100)->UseRealTime();

/// ICP accuracy guard on the synthetic living room (Kinect noise, ICP, not ground truth): noise
/// seeds 1–6, 60 frames each, two threads, tracked like fuse_source (a lost frame is not fused and
/// the next one is tracked from the last good pose). Arguments: converged_step in 1e-6 (0 = the
/// default); the start of the iterations: 0 the last pose, 1 a constant-velocity prediction with the
/// model rendered there, 2 the same prediction against the view the last fuse left at the last pose;
/// the threads of fusion and tracking (the sums' order, so a small perturbation of the numbers);
/// the weak-direction prior: TrackerConfig::weak_ratio in 1e-3 (-1 = the default, 0 = off) and its
/// pull (0 toward the last pose, 1 toward the start pose).
/// ATE RMSE per seed, mean and worst; track time and Gauss–Newton steps per tracked frame; the
/// smallest conditioning (λmin/λmax) of a frame's last step. One iteration; the rendering is not timed.
void BM_LivingRoomIcpSeeds(benchmark::State& state) {
  fus::FusionConfig cfg;
  cfg.threads = static_cast<int>(state.range(2));
  fus::TrackerConfig tc;
  tc.threads = cfg.threads;
  if (state.range(0) > 0) tc.converged_step = static_cast<double>(state.range(0)) * 1e-6;
  if (state.range(3) >= 0) tc.weak_ratio = static_cast<double>(state.range(3)) * 1e-3;
  tc.weak_prior = state.range(4) == 1 ? "start" : "guess";
  const fus::Tracker tracker(tc);
  double min_conditioning = 1;
  double track = 0, sum_ate = 0, worst = 0;
  std::size_t tracked = 0, steps = 0, lost = 0;
  for (auto _ : state) {
    for (std::uint64_t seed = 1; seed <= 6; ++seed) {
      fovea::server::capture::synth::SyntheticOptions o;
      o.scene = "living_room";
      o.frames = 60;
      o.seed = seed;
      fovea::server::capture::synth::SyntheticSource source(o);
      fus::SurfelMap map(cfg);
      std::vector<Eigen::Isometry3d> estimate, truth;
      Eigen::Isometry3d pose = Eigen::Isometry3d::Identity(), motion = Eigen::Isometry3d::Identity();
      cap::Frame f;
      while (source.read(f)) {
        const fus::MeasurementMaps m = map.measure(f);
        bool fuse = true;
        if (estimate.empty()) {
          pose = *f.T_world_camera;
        } else {
          const auto t0 = std::chrono::steady_clock::now();
          const Eigen::Isometry3d predicted = pose * motion;
          const auto r = state.range(1) == 0   ? tracker.track(m, map, pose)
                         : state.range(1) == 1 ? tracker.track(m, map, predicted)
                                               : tracker.track(m, map, pose, predicted);
          track += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
          ++tracked, steps += static_cast<std::size_t>(r.iterations), lost += r.lost;
          min_conditioning = std::min(min_conditioning, r.conditioning);
          if (r.lost) fuse = false;
          else motion = pose.inverse() * r.T_world_camera, pose = r.T_world_camera;
        }
        if (fuse) map.fuse(m, pose);
        estimate.push_back(pose), truth.push_back(*f.T_world_camera);
      }
      const double ate = 1000 * fus::ate_rmse(estimate, truth);
      state.counters["ate_mm_seed" + std::to_string(seed)] = ate;
      sum_ate += ate, worst = std::max(worst, ate);
    }
  }
  const double runs = 6.0 * static_cast<double>(state.iterations());
  state.counters["ate_mm_mean"] = sum_ate / runs;
  state.counters["ate_mm_worst"] = worst;
  state.counters["track_ms"] = track / static_cast<double>(std::max<std::size_t>(tracked, 1));
  state.counters["icp_iterations"] = static_cast<double>(steps) / static_cast<double>(std::max<std::size_t>(tracked, 1));
  state.counters["lost"] = static_cast<double>(lost);
  state.counters["conditioning_min"] = min_conditioning;
}
BENCHMARK(BM_LivingRoomIcpSeeds)
    ->ArgNames({"step", "start", "threads", "weak", "pull"})
    ->ArgsProduct({{0}, {0}, {1, 2}, {0, 2, 5, 10, 20}, {0}})
    ->ArgsProduct({{0}, {2}, {1, 2}, {5, 10}, {1}})
    ->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

/// ICP accuracy on the real redkitchen frames 0–99 (fuse_source's tracking: a lost frame is not
/// fused), every frame or only every `every`-th (a fusion thread that falls behind a 30 Hz camera):
/// ATE RMSE, track time per frame, frames lost. Arguments: every; weak_ratio in 1e-3 (-1 = the
/// default, 0 = off); threads. One iteration; decoding is not timed.
void BM_RedkitchenIcp(benchmark::State& state) {
  const auto& frames = redkitchen();
  if (frames.empty()) {
    state.SkipWithError("redkitchen data missing (set FOVEA_DATA_DIR)");
    return;
  }
  const std::size_t every = static_cast<std::size_t>(state.range(0));
  fus::FusionConfig cfg;
  cfg.threads = static_cast<int>(state.range(2));
  fus::TrackerConfig tc;
  tc.threads = cfg.threads;
  if (state.range(1) >= 0) tc.weak_ratio = static_cast<double>(state.range(1)) * 1e-3;
  const fus::Tracker tracker(tc);
  double track = 0, ate = 0, min_conditioning = 1;
  std::size_t tracked = 0, lost = 0;
  for (auto _ : state) {
    fus::SurfelMap map(cfg);
    std::vector<Eigen::Isometry3d> estimate, truth;
    Eigen::Isometry3d pose = *frames[every - 1].T_world_camera;
    for (std::size_t i = every - 1; i < frames.size(); i += every) {
      const fus::MeasurementMaps m = map.measure(frames[i]);
      bool fuse = true;
      if (!estimate.empty()) {
        const auto t0 = std::chrono::steady_clock::now();
        const auto r = tracker.track(m, map, pose);
        track += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        ++tracked, lost += r.lost;
        min_conditioning = std::min(min_conditioning, r.conditioning);
        if (r.lost) fuse = false;
        else pose = r.T_world_camera;
      }
      if (fuse) map.fuse(m, pose);
      estimate.push_back(pose), truth.push_back(*frames[i].T_world_camera);
    }
    ate = 1000 * fus::ate_rmse(estimate, truth);
  }
  state.counters["ate_mm"] = ate;
  state.counters["track_ms"] = track / static_cast<double>(std::max<std::size_t>(tracked, 1));
  state.counters["lost"] = static_cast<double>(lost);
  state.counters["conditioning_min"] = min_conditioning;
}
BENCHMARK(BM_RedkitchenIcp)
    ->ArgNames({"every", "weak", "threads"})
    ->ArgsProduct({{1, 3}, {0, 2, 5, 10}, {2}})
    ->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

/// The live map's snapshot of the stable cloud and its bounds (FusionMapSource, every frame), on the
/// map of redkitchen 0–99 fused with ground-truth poses (argument 1: the frames fused 4 times over
/// with the poses shifted by 2 m each time, a map 4× larger). Argument 0: 0 the previous code
/// (map.to_cloud(true) into a fresh vector, then a loop over it for the bounds), 1 SurfelMap::to_cloud into
/// a buffer reused from frame to frame (one pass for both). Milliseconds per snapshot; the map
/// building is not timed.
void BM_LiveSnapshot(benchmark::State& state) {
  const auto& frames = redkitchen();
  if (frames.empty()) {
    state.SkipWithError("redkitchen data missing (set FOVEA_DATA_DIR)");
    return;
  }
  static std::map<int, fus::SurfelMap> maps;  // built once per size
  const int copies = static_cast<int>(state.range(1));
  if (!maps.count(copies)) {
    fus::SurfelMap map;
    for (int c = 0; c < copies; ++c)
      for (const cap::Frame& f : frames) {
        Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
        T.translation().x() = 2.0 * c;
        map.fuse(f, T * *f.T_world_camera);
      }
    maps.emplace(copies, std::move(map));
  }
  const fus::SurfelMap& map = maps.at(copies);
  fovea::Cloud reused;
  std::size_t points = 0;
  for (auto _ : state) {
    if (state.range(0) == 0) {
      fovea::Cloud c = map.to_cloud(true);
      Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity()), hi = -lo;
      for (const fovea::Point& p : c) {
        const Eigen::Vector3f q(p.x, p.y, p.z);
        lo = lo.cwiseMin(q), hi = hi.cwiseMax(q);
      }
      benchmark::DoNotOptimize(lo), benchmark::DoNotOptimize(hi);
      points = c.size();
    } else {
      Eigen::Vector3f lo, hi;
      map.to_cloud(true, reused, lo, hi);
      benchmark::DoNotOptimize(lo), benchmark::DoNotOptimize(hi);
      points = reused.size();
    }
  }
  state.counters["surfels"] = static_cast<double>(map.size());
  state.counters["stable"] = static_cast<double>(points);
}
BENCHMARK(BM_LiveSnapshot)->ArgNames({"reuse", "copies"})->ArgsProduct({{0, 1}, {1, 4}})->Unit(benchmark::kMillisecond)->UseRealTime();

/// Memory bound over a whole loop of the synthetic living room's camera path (900 frames, 30 s, GT
/// poses, Kinect noise): surfels at the end (stable / unstable), the largest map on the way, and
/// what the memory cap evicted (argument: max_surfels, 0 = the default) — of that, how many
/// surfels the frame itself had updated or added (what the camera sees: should be none). One
/// iteration; the rendering is not timed.
void BM_LivingRoomMemory(benchmark::State& state) {
  fovea::server::capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = 900;
  fus::FusionConfig cfg;
  if (state.range(0) > 0) cfg.max_surfels = static_cast<std::size_t>(state.range(0));
  std::size_t max_size = 0, evicted = 0, evicted_current = 0, frames = 0, stable = 0;
  double fuse_ms = 0;
  fus::SurfelMap map(cfg);
  for (auto _ : state) {
    fovea::server::capture::synth::SyntheticSource source(o);
    map.clear();
    cap::Frame f;
    while (source.read(f)) {
      const auto st = map.fuse(f, *f.T_world_camera);
      fuse_ms += st.total_ms();
      evicted += st.evicted, evicted_current += st.evicted_current;
      max_size = std::max(max_size, map.size());
      ++frames;
    }
  }
  stable = map.stable_count();
  state.counters["frames"] = static_cast<double>(frames);
  state.counters["fuse_ms"] = fuse_ms / static_cast<double>(std::max<std::size_t>(frames, 1));
  state.counters["stable_end"] = static_cast<double>(stable);
  state.counters["unstable_end"] = static_cast<double>(map.size() - stable);
  state.counters["surfels_max"] = static_cast<double>(max_size);
  state.counters["max_surfels"] = static_cast<double>(cfg.max_surfels);
  state.counters["evicted"] = static_cast<double>(evicted);
  state.counters["evicted_current"] = static_cast<double>(evicted_current);
}
BENCHMARK(BM_LivingRoomMemory)->Arg(0)->Arg(150'000)->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

/// CPU time of this thread (with fusion.threads 1 all of fusion's work runs here), milliseconds.
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e3 * static_cast<double>(ts.tv_sec) + 1e-6 * static_cast<double>(ts.tv_nsec);
}

/// Fusion cost as the map grows: the synthetic living room (GT poses, Kinect noise), argument 0 the
/// frames, argument 1 fusion.threads. CPU time of measure + fuse per frame on this thread (the
/// rendering of the frames is left out), over the first and the last 100 frames and in all, the
/// stages' wall times over the last 100 frames, the compactions into voxel order, and the map at
/// the end (size, stable / unstable).
void BM_LivingRoomFusion(benchmark::State& state) {
  fovea::server::capture::synth::SyntheticOptions o;
  o.scene = "living_room";
  o.frames = static_cast<std::uint64_t>(state.range(0));
  fus::FusionConfig cfg;
  cfg.threads = static_cast<int>(state.range(1));
  fus::SurfelMap map(cfg);
  double cpu = 0, cpu_first = 0, cpu_last = 0;
  std::array<double, 5> stages_last{};  // measure, index, associate, update, clean
  std::size_t frames = 0, projected_last = 0, size_last = 0, compactions = 0;
  const std::size_t n = static_cast<std::size_t>(o.frames);
  for (auto _ : state) {
    fovea::server::capture::synth::SyntheticSource source(o);
    map.clear();
    cap::Frame f;
    for (std::size_t k = 0; source.read(f); ++k) {
      const double c0 = thread_cpu_ms();
      const fus::FuseStats st = map.fuse(f, *f.T_world_camera);
      const double dc = thread_cpu_ms() - c0;
      if (k + 100 >= n) {
        projected_last += st.projected, size_last += map.size();
        const double ms[5] = {st.measure_ms, st.index_ms, st.associate_ms, st.update_ms, st.clean_ms};
        for (int j = 0; j < 5; ++j) stages_last[static_cast<std::size_t>(j)] += ms[j];
      }
      compactions += st.compacted > 0;
      cpu += dc;
      if (k < 100) cpu_first += dc;
      if (k + 100 >= n) cpu_last += dc;
      ++frames;
    }
  }
  const double it = static_cast<double>(state.iterations());
  state.counters["cpu_ms"] = cpu / static_cast<double>(std::max<std::size_t>(frames, 1));
  state.counters["cpu_ms_first100"] = cpu_first / (100 * it);
  state.counters["cpu_ms_last100"] = cpu_last / (100 * it);
  state.counters["surfels_end"] = static_cast<double>(map.size());
  state.counters["stable_end"] = static_cast<double>(map.stable_count());
  state.counters["compactions"] = static_cast<double>(compactions) / it;
  const char* names[5] = {"measure", "index", "associate", "update", "clean"};
  for (int j = 0; j < 5; ++j)
    state.counters[std::string(names[j]) + "_ms_last100"] = stages_last[static_cast<std::size_t>(j)] / (100 * it);
  // Of the map, the share the projection visited in the last 100 frames (the voxels in view).
  state.counters["projected_last100"] = static_cast<double>(projected_last) / static_cast<double>(std::max<std::size_t>(size_last, 1));
}
BENCHMARK(BM_LivingRoomFusion)->Args({900, 1})->Iterations(1)->Unit(benchmark::kSecond)->UseRealTime();

/// `n` discs of 8 mm on the walls, floor and ceiling of a 6 × 2.7 × 5 m room (about 1 cm apart at
/// 1 M), facing inwards.
std::vector<fovea::server::Disc> room_discs(std::size_t n) {
  std::mt19937 rng(7);
  std::vector<fovea::server::Disc> d(n);
  for (auto& disc : d) disc = fovea::bench::room_disc(rng);
  return d;
}

void BM_GazeRayCast(benchmark::State& state) {
  const auto discs = room_discs(static_cast<std::size_t>(state.range(0)));
  fovea::server::GazeRaycaster rc;
  rc.build(discs);
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  std::size_t hits = 0;
  for (auto _ : state) {
    const Eigen::Vector3d dir(g(rng), g(rng), g(rng));
    const auto h = rc.cast(Eigen::Vector3d(0.2, 1.5, 0.3), dir);
    hits += h.has_value();
    benchmark::DoNotOptimize(h);
  }
  state.counters["hit_fraction"] = static_cast<double>(hits) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_GazeRayCast)->Arg(1'000'000)->Unit(benchmark::kMicrosecond);

void BM_RaycasterBuild(benchmark::State& state) {
  const auto discs = room_discs(static_cast<std::size_t>(state.range(0)));
  for (auto _ : state) {
    fovea::server::GazeRaycaster rc;
    rc.build(discs);
    benchmark::DoNotOptimize(rc.size());
  }
}
BENCHMARK(BM_RaycasterBuild)->Arg(200'000)->Arg(1'000'000)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
