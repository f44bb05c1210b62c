// Gaze ray caster benchmarks: the live caster's commit per frame (LiveRaycaster) against the
// full rebuild (GazeRaycaster), and the cost of one gaze ray into each, in the same run.
//
// The map: `n` discs of 8 mm on the walls, floor and ceiling of a 6 × 2.7 × 5 m room (about 1 cm
// apart at 1 M), facing inwards, each with a key. A frame's changes are spatially clustered like a
// camera's: a camera at (0, 1.5, 0) turns by 2° per frame; the changes lie in its view (a cone of
// 30° half-angle, about 1/8 of the room) — `view`: spread over the whole view, `patch`: the
// discs nearest the view's centre (a contiguous patch). Of a frame's changes half are moves (up to
// 3 mm along the normal), a quarter removals and a quarter new discs in the same region, so the map
// keeps its size. Each commit is timed alone (manual time); generating the changes is not timed.
//
//   build/bin/bench_raycaster                                   # everything (a few minutes)
//   build/bin/bench_raycaster --benchmark_filter='LiveCommit/1000000'
//   build/bin/bench_raycaster --benchmark_filter=Memory         # bytes per disc (fresh process)
#include <benchmark/benchmark.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <random>
#include <unistd.h>
#include <vector>

#include "fovea/server/gaze/live_raycaster.hpp"
#include "fovea/server/gaze/raycaster.hpp"
#include "bench_room.hpp"

namespace {

using fovea::server::Disc;
using fovea::server::DiscChanges;
using fovea::server::GazeRaycaster;
using fovea::server::LiveRaycaster;
using fovea::server::LiveRaycasterConfig;

const Eigen::Vector3f kEye(0.f, 1.5f, 0.f);
constexpr float kCosHalfFov = 0.8660254f;  // cos 30°

using fovea::bench::room_disc;

float cos_to(const Eigen::Vector3f& p, const Eigen::Vector3f& dir) { return (p - kEye).normalized().dot(dir); }

/// The keyed disc set as the map holds it, and the frames of changes a camera makes in it.
class Room {
 public:
  explicit Room(std::size_t n) : rng_(7) {
    discs_.reserve(n);
    for (std::size_t i = 0; i < n; ++i) add(room_disc(rng_));
  }
  std::vector<Disc> discs() const {
    std::vector<Disc> d;
    d.reserve(discs_.size());
    for (const auto& [k, disc] : discs_) d.push_back(disc);
    return d;
  }
  DiscChanges everything() const {
    DiscChanges c;
    c.upserted = discs_;
    return c;
  }

  /// The next frame's `count` changes (`patch`: the discs nearest the view centre), already applied
  /// to the set.
  DiscChanges frame(std::size_t count, bool patch) {
    const float yaw = 0.0349066f * static_cast<float>(frame_++);  // 2° per frame
    const Eigen::Vector3f dir(std::sin(yaw), -0.2f, std::cos(yaw));
    const Eigen::Vector3f view = dir.normalized();
    std::vector<std::pair<float, std::uint32_t>> in_view;
    for (std::uint32_t i = 0; i < discs_.size(); ++i) {
      const float c = cos_to(discs_[i].second.center, view);
      if (c >= kCosHalfFov) in_view.push_back({c, i});
    }
    count = std::min(count, in_view.size());
    if (patch) {
      std::nth_element(in_view.begin(), in_view.begin() + static_cast<std::ptrdiff_t>(count), in_view.end(),
                       [](const auto& a, const auto& b) { return a.first > b.first; });
    } else {
      for (std::size_t i = 0; i < count; ++i)
        std::swap(in_view[i], in_view[std::uniform_int_distribution<std::size_t>(i, in_view.size() - 1)(rng_)]);
    }
    in_view.resize(count);
    DiscChanges c;
    std::uniform_real_distribution<float> shift(-0.003f, 0.003f), jitter(-0.01f, 0.01f);
    std::vector<std::uint32_t> removed;
    std::vector<Disc> added;
    for (std::size_t i = 0; i < count; ++i) {
      const std::uint32_t at = in_view[i].second;
      auto& [key, disc] = discs_[at];
      switch (i % 4) {
        case 0:
        case 1:
          disc.center += shift(rng_) * disc.normal;
          c.upserted.push_back({key, disc});
          break;
        case 2:
          c.removed.push_back(key);
          removed.push_back(at);
          break;
        default: {
          Disc d = disc;  // a new disc next to this one, on the same surface
          const Eigen::Vector3f t = d.normal.unitOrthogonal();
          d.center += jitter(rng_) * t + jitter(rng_) * d.normal.cross(t);
          added.push_back(d);
        }
      }
    }
    // Remove (swap with last, highest index first so that the indices stay valid), then add.
    std::sort(removed.begin(), removed.end(), std::greater<>());
    for (std::uint32_t at : removed) {
      discs_[at] = discs_.back();
      discs_.pop_back();
    }
    for (const Disc& d : added) c.upserted.push_back(add(d));
    return c;
  }

 private:
  std::pair<std::uint64_t, Disc> add(const Disc& d) {
    discs_.push_back({next_key_++, d});
    return discs_.back();
  }
  std::mt19937 rng_;
  std::vector<std::pair<std::uint64_t, Disc>> discs_;
  std::uint64_t next_key_ = 1'000'000'000'000ull;  // beyond 32 bits
  std::uint64_t frame_ = 0;
};

double resident_bytes() {
  std::ifstream statm("/proc/self/statm");
  double pages = 0, resident = 0;
  statm >> pages >> resident;
  return resident * static_cast<double>(sysconf(_SC_PAGESIZE));
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

/// Args: discs, changes per frame, patch (0 = spread over the view, 1 = patch), block size (mm),
/// grid cells along a block's edge (negative: the same on one thread).
void BM_LiveCommit(benchmark::State& state) {
  Room room(static_cast<std::size_t>(state.range(0)));
  const auto changes = static_cast<std::size_t>(state.range(1));
  const bool patch = state.range(2) != 0;
  LiveRaycasterConfig config;
  config.block_size_m = static_cast<float>(state.range(3)) * 1e-3f;
  config.cells_per_block = static_cast<int>(std::abs(state.range(4)));
  config.threads = state.range(4) < 0 ? 1 : 2;
  LiveRaycaster live(config);
  const auto t_initial = std::chrono::steady_clock::now();
  live.commit(room.everything());
  state.counters["initial_ms"] = ms_since(t_initial);
  state.counters["blocks"] = static_cast<double>(live.last_commit().blocks);
  double deltas_rebuilt = 0, delta_discs_rebuilt = 0, delta_discs = 0;
  double blocks_rebuilt = 0, discs_rebuilt = 0, validate = 0, apply = 0, build = 0, top = 0, worst = 0;
  for (auto _ : state) {
    const DiscChanges c = room.frame(changes, patch);
    const auto t0 = std::chrono::steady_clock::now();
    auto view = live.commit(c);
    const double ms = ms_since(t0);
    state.SetIterationTime(ms * 1e-3);
    benchmark::DoNotOptimize(view);
    const auto& st = live.last_commit();
    blocks_rebuilt += static_cast<double>(st.blocks_rebuilt);
    discs_rebuilt += static_cast<double>(st.discs_rebuilt);
    deltas_rebuilt += static_cast<double>(st.deltas_rebuilt);
    delta_discs_rebuilt += static_cast<double>(st.delta_discs_rebuilt);
    delta_discs += static_cast<double>(st.delta_discs);
    validate += st.validate_ms, apply += st.apply_ms, build += st.blocks_ms, top += st.top_ms;
    worst = std::max(worst, ms);
  }
  const double n = static_cast<double>(state.iterations());
  state.counters["blocks_rebuilt"] = blocks_rebuilt / n;
  state.counters["discs_rebuilt"] = discs_rebuilt / n;
  state.counters["deltas_rebuilt"] = deltas_rebuilt / n;
  state.counters["delta_discs_rebuilt"] = delta_discs_rebuilt / n;
  state.counters["delta_discs"] = delta_discs / n;
  state.counters["validate_ms"] = validate / n;
  state.counters["apply_ms"] = apply / n;
  state.counters["build_ms"] = build / n;
  state.counters["top_ms"] = top / n;
  state.counters["max_ms"] = worst;
}
// Per-frame changes at 200 k and 1 M discs (0.5 m blocks of 16³ cells: the defaults).
BENCHMARK(BM_LiveCommit)
    ->ArgNames({"discs", "changes", "patch", "block_mm", "cells"})
    ->ArgsProduct({{200'000, 1'000'000}, {2'000, 20'000, 100'000}, {0, 1}, {500}, {16}})
    ->Iterations(30)->UseManualTime()->Unit(benchmark::kMillisecond);
// Block size and grid resolution at 1 M discs, 20 k changes over the view.
BENCHMARK(BM_LiveCommit)
    ->ArgNames({"discs", "changes", "patch", "block_mm", "cells"})
    ->ArgsProduct({{1'000'000}, {20'000}, {0}, {250, 1000}, {16}})
    ->Args({1'000'000, 20'000, 0, 500, 8})
    ->Args({1'000'000, 20'000, 0, 500, 32})
    ->Args({1'000'000, 20'000, 0, 500, -16})  // one thread
    ->Iterations(30)->UseManualTime()->Unit(benchmark::kMillisecond);

void BM_FullRebuild(benchmark::State& state) {
  const auto discs = Room(static_cast<std::size_t>(state.range(0))).discs();
  for (auto _ : state) {
    GazeRaycaster rc;
    rc.build(discs);
    benchmark::DoNotOptimize(rc.size());
  }
}
BENCHMARK(BM_FullRebuild)->Arg(200'000)->Arg(1'000'000)->Unit(benchmark::kMillisecond)->UseRealTime();

/// One gaze ray, random directions from inside the room (arg 1: 0 = full build, 1 = live view
/// after 30 frames of 20 k changes).
void BM_GazeRay(benchmark::State& state) {
  Room room(static_cast<std::size_t>(state.range(0)));
  std::shared_ptr<const fovea::server::GazeCaster> caster;
  LiveRaycaster live;
  if (state.range(1) == 0) {
    auto full = std::make_shared<GazeRaycaster>();
    full->build(room.discs());
    caster = full;
  } else {
    live.commit(room.everything());
    for (int f = 0; f < 30; ++f) live.commit(room.frame(20'000, false));
    caster = live.view();
  }
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  std::size_t hits = 0;
  for (auto _ : state) {
    const Eigen::Vector3d dir(g(rng), g(rng), g(rng));
    const auto h = caster->cast(Eigen::Vector3d(0.2, 1.5, 0.3), dir);
    hits += h.has_value();
    benchmark::DoNotOptimize(h);
  }
  state.counters["hit_fraction"] = static_cast<double>(hits) / static_cast<double>(state.iterations());
}
BENCHMARK(BM_GazeRay)->ArgNames({"discs", "live"})->ArgsProduct({{1'000'000}, {0, 1}})->Unit(benchmark::kMicrosecond);

/// Resident memory per disc (run alone, in a fresh process: --benchmark_filter=Memory/...).
void BM_Memory(benchmark::State& state) {
  Room room(static_cast<std::size_t>(state.range(0)));
  const DiscChanges all = room.everything();
  const auto discs = room.discs();
  for (auto _ : state) {
    const double before = resident_bytes();
    if (state.range(1) == 0) {
      GazeRaycaster rc;
      rc.build(discs);
      state.counters["bytes_per_disc"] = (resident_bytes() - before) / static_cast<double>(discs.size());
    } else {
      LiveRaycaster live;
      live.commit(all);
      state.counters["bytes_per_disc"] = (resident_bytes() - before) / static_cast<double>(discs.size());
    }
  }
}
BENCHMARK(BM_Memory)->ArgNames({"discs", "live"})->ArgsProduct({{1'000'000}, {0, 1}})->Iterations(1)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
