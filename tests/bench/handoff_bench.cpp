// Conversion of decoded regions into the handoff textures (Eq. 3 per point, splat size, region
// index; RGBA32F + RGBA8), the per-frame cost of the rendering handoff. Target: ≤ 1 ms per 100k
// points (the paper's GPU conversion: 0.7–2 ms per frame). Real points: office1.pcd, cut by the F2
// profile around the camera axis (and whole, as FREF sends it).
// Run: build/bin/bench_handoff [--benchmark_filter=Publish]
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <iostream>

#include "fovea/client/handoff/shm_handoff.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"

namespace {

using namespace fovea::client::handoff;

const fovea::Cloud& office1() {
  static const fovea::Cloud cloud = [] {
    const std::string path = fovea::test::data_dir() + "/pcl/office1.pcd";
    if (!std::filesystem::exists(path)) {
      std::cerr << "bench_handoff: missing " << path << "\n";
      std::exit(2);
    }
    return fovea::load_cloud(path);
  }();
  return cloud;
}

/// The regions of a real F2 frame (the server's output for a gaze along the camera axis).
const fovea::FoveatedFrame& f2_frame() {
  static const fovea::FoveatedFrame f =
      fovea::foveate(office1(), fovea::GazeRay{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)},
                     fovea::load_profile(fovea::test::source_dir() + "/config/profiles/F2.yaml"));
  return f;
}

std::vector<RegionView> views_of(const fovea::FoveatedFrame& f) {
  std::vector<RegionView> v;
  for (const auto& r : f.regions) v.push_back({r.points.data(), r.points.size(), static_cast<float>(r.voxel_size_m)});
  return v;
}

/// Items per second, and the wall time per 100k points (the target's unit) measured around the loop.
void report(benchmark::State& state, std::size_t points, double wall_s) {
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(points));
  state.counters["points"] = static_cast<double>(points);
  state.counters["wall_ms_per_100k"] =
      wall_s * 1e3 / static_cast<double>(state.iterations()) / (static_cast<double>(points) / 1e5);
}

/// Conversion alone into ordinary (warm) memory. Arg 0: the F2 frame; arg 1: the whole cloud (FREF).
void BM_ConvertToTextures(benchmark::State& state) {
  const bool whole = state.range(0) == 1;
  const std::vector<RegionView> regions =
      whole ? std::vector<RegionView>{{office1().data(), office1().size(), 0.f}} : views_of(f2_frame());
  std::size_t n = 0;
  for (const auto& r : regions) n += r.count;
  std::vector<float> pos(4 * n);
  std::vector<std::uint8_t> col(4 * n);
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    const ConversionResult r = convert_to_textures(regions, 0.5f, n, pos.data(), col.data());
    benchmark::DoNotOptimize(r);
    benchmark::ClobberMemory();
  }
  report(state, n, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_ConvertToTextures)->Arg(0)->Arg(1)->ArgNames({"whole_cloud"})->Unit(benchmark::kMicrosecond);

/// The whole publication into the shared-memory segment (seqlock, conversion, clearing, header).
void BM_PublishShm(benchmark::State& state) {
  const bool whole = state.range(0) == 1;
  const std::vector<RegionView> regions =
      whole ? std::vector<RegionView>{{office1().data(), office1().size(), 0.f}} : views_of(f2_frame());
  std::size_t n = 0;
  for (const auto& r : regions) n += r.count;
  HandoffConfig cfg;
  cfg.name = "fovea_bench_" + std::to_string(getpid());
  ShmHandoffWriter w(cfg);
  HandoffFrame f;
  f.profile = whole ? "FREF" : "F2";
  f.regions = regions;
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    ++f.frame_id;
    w.publish(f);
    benchmark::ClobberMemory();
  }
  report(state, n, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_PublishShm)->Arg(0)->Arg(1)->ArgNames({"whole_cloud"})->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
