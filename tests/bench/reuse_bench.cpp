// The server's region reuse planning per operator-frame (docs/RATE.md "Region reuse", "What the
// planning costs"): frame_d0_m (d0 before deciding reuse) and reuse_keep_inner (the points the
// rebuilt regions come from), the one-pass forms against the algorithms they replaced
// (tests/remote_server/rate/reuse_reference.hpp: partition() with one region; the map copied and
// partitioned once per reused region), on office1 (254,456 points) and office1 tiled 4×4 (4.1 M),
// F2, eye at the camera, gaze (0.1, 0.05, 1); each region's anchor 0.3° further along a saccade.
// Run: build/bin/bench_reuse [--benchmark_filter=KeepInner]. Args: tiles, k (first reused region).
#include <benchmark/benchmark.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "../remote_server/rate/reuse_reference.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/rate/reuse.hpp"
#include "fovea_test_data.hpp"
#include "office1_tiles.hpp"

namespace {

const fovea::Cloud& tiled(int n) { return fovea::bench::office1_tiled(n, "bench_reuse"); }

const fovea::Profile& f2() {
  static const fovea::Profile p = fovea::load_profile(fovea::test::source_dir() + "/config/profiles/F2.yaml");
  return p;
}

fovea::GazeRay ray_at(double deg) {  // the gaze turned by deg about the y axis
  const Eigen::Vector3d d(0.1, 0.05, 1.0);
  const double a = deg * std::numbers::pi / 180;
  return {Eigen::Vector3d::Zero(), {d.x() * std::cos(a) + d.z() * std::sin(a), d.y(), -d.x() * std::sin(a) + d.z() * std::cos(a)}};
}

std::vector<fovea::rate::RegionAnchor> anchors() {
  std::vector<fovea::rate::RegionAnchor> a(f2().regions.size());
  for (std::size_t r = 0; r < a.size(); ++r) a[r] = {true, r, 1, ray_at(0.3 * static_cast<double>(r)), 2.0};
  return a;
}

template <bool kOld>
void BM_FrameD0(benchmark::State& state) {
  const fovea::Cloud& map = tiled(static_cast<int>(state.range(0)));
  const fovea::GazeRay ray = ray_at(0);
  double d0 = 0;
  for (auto _ : state) {
    d0 = kOld ? fovea::rate::reference::frame_d0_m(map, ray, nullptr) : fovea::rate::frame_d0_m(map, ray, nullptr);
    benchmark::DoNotOptimize(d0);
  }
  state.counters["map_points"] = static_cast<double>(map.size());
  state.counters["d0_m"] = d0;
}

template <bool kOld>
void BM_KeepInner(benchmark::State& state) {
  const fovea::Cloud& map = tiled(static_cast<int>(state.range(0)));
  const auto k = static_cast<std::size_t>(state.range(1));
  const auto a = anchors();
  fovea::Cloud keep;  // kept across frames, as the pipeline's keep_ is
  for (auto _ : state) {
    if (kOld)
      fovea::rate::reference::reuse_keep_inner(map, f2(), a, k, keep);
    else
      fovea::rate::reuse_keep_inner(map, f2(), a, k, keep);
    benchmark::DoNotOptimize(keep.data());
  }
  state.counters["map_points"] = static_cast<double>(map.size());
  state.counters["kept"] = static_cast<double>(keep.size());
}

void args(benchmark::internal::Benchmark* b) {
  for (int tiles : {1, 4})
    for (int k : {4, 2, 1}) b->Args({tiles, k});
}

}  // namespace

BENCHMARK(BM_FrameD0<true>)->Name("BM_FrameD0_old")->Arg(1)->Arg(4)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_FrameD0<false>)->Name("BM_FrameD0_new")->Arg(1)->Arg(4)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KeepInner<true>)->Name("BM_KeepInner_old")->Apply(args)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KeepInner<false>)->Name("BM_KeepInner_new")->Apply(args)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
