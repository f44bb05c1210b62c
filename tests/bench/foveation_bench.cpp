// Partition + sampling of a real Kinect cloud (office1, 254,456 points; and office1 tiled 4 x 4,
// 4.07 M points, as fovea_tile_map and bench_stream.sh --tiles 4 make it), the per-frame cost of the
// exact foveation stage without encoding. Run: build/bin/bench_foveation [--benchmark_filter=F2].
#include <benchmark/benchmark.h>

#include <filesystem>
#include <iostream>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/cloud_tiles.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/common/sampling.hpp"
#include "fovea_test_data.hpp"

namespace {

const fovea::Cloud& office1() {
  static const fovea::Cloud cloud = [] {
    const std::string path = fovea::test::data_dir() + "/pcl/office1.pcd";
    if (!std::filesystem::exists(path)) {
      std::cerr << "bench_foveation: missing " << path << "\n";
      std::exit(2);
    }
    return fovea::load_cloud(path);
  }();
  return cloud;
}

const fovea::Cloud& office1_4x4() {
  static const fovea::Cloud cloud = fovea::tile_cloud(office1(), 4, 4);
  return cloud;
}

void run_foveate(benchmark::State& state, const char* profile_name, const fovea::Cloud& map) {
  const fovea::Profile profile =
      fovea::load_profile(fovea::test::source_dir() + "/config/profiles/" + profile_name + ".yaml");
  const fovea::GazeRay ray{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)};
  std::size_t out = 0;
  double part = 0, samp = 0;
  fovea::Foveator foveator;  // reused across frames, as the server's pipeline does
  for (auto _ : state) {
    const fovea::FoveatedFrame& f = foveator.run(map, ray, profile);
    out = f.points_out();
    part += f.partition_ms;
    samp += f.sampling_ms;
    benchmark::DoNotOptimize(f);
  }
  state.counters["points_in"] = static_cast<double>(map.size());
  state.counters["points_out"] = static_cast<double>(out);
  state.counters["partition_ms"] = part / static_cast<double>(state.iterations());
  state.counters["sampling_ms"] = samp / static_cast<double>(state.iterations());
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(map.size()));
}

void BM_Foveate(benchmark::State& state, const char* profile_name) { run_foveate(state, profile_name, office1()); }
void BM_FoveateTiled4x4(benchmark::State& state, const char* profile_name) {
  run_foveate(state, profile_name, office1_4x4());
}

BENCHMARK_CAPTURE(BM_Foveate, F0, "F0")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Foveate, F1, "F1")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Foveate, F2, "F2")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Foveate, F3, "F3")->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_FoveateTiled4x4, F2, "F2")->Unit(benchmark::kMillisecond);

}  // namespace


namespace {
// Voxel-centroid sampling alone on the whole office1 cloud at a fixed voxel size (mm).
void BM_VoxelCentroids(benchmark::State& state) {
  const fovea::Cloud& map = office1();
  const double v = static_cast<double>(state.range(0)) / 1000.0;
  std::size_t out = 0;
  fovea::VoxelSampler sampler;
  fovea::Cloud c;
  for (auto _ : state) {
    sampler.sample(map, v, c);
    out = c.size();
    benchmark::DoNotOptimize(c.data());
  }
  state.counters["points_out"] = static_cast<double>(out);
  state.counters["ns_per_point"] = benchmark::Counter(
      static_cast<double>(state.iterations() * map.size()), benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_VoxelCentroids)->Arg(2)->Arg(10)->Arg(40)->Arg(120)->Unit(benchmark::kMillisecond);
}  // namespace

BENCHMARK_MAIN();
