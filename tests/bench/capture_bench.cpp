// Throughput of the capture sources at 640×480: the Embree synthetic renderer (target ≥ 30 frames/s
// on two cores) and the dataset readers (target ≥ 100 frames/s), in frames per second ("fps").
// Run: build/bin/bench_capture [--benchmark_filter=Synthetic]
#include <benchmark/benchmark.h>

#include <filesystem>
#include <iostream>
#include <random>

#include "fovea/server/capture/datasets.hpp"
#include "fovea/server/capture/synthetic.hpp"
#include "fovea_test_data.hpp"

namespace {

namespace cap = fovea::server::capture;
namespace fs = std::filesystem;

cap::synth::SyntheticOptions options(const char* scene, int threads, bool noise, std::uint64_t frames = 0) {
  cap::synth::SyntheticOptions o;
  o.scene = scene;
  o.threads = threads;
  o.noise.enabled = noise;
  o.frames = frames;
  return o;
}

void BM_Synthetic(benchmark::State& state, const char* scene) {
  const int threads = static_cast<int>(state.range(0));
  const bool noise = state.range(1) != 0;
  cap::synth::SyntheticSource src(options(scene, threads, noise));
  cap::Frame f;
  double trace = 0, noise_ms = 0;
  for (auto _ : state) {
    src.read(f);
    trace += src.last_aux().trace_ms;
    noise_ms += src.last_aux().noise_ms;
    benchmark::DoNotOptimize(f.depth_m.data());
  }
  state.counters["fps"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["trace_ms"] = trace / static_cast<double>(state.iterations());
  state.counters["noise_ms"] = noise_ms / static_cast<double>(state.iterations());
}
BENCHMARK_CAPTURE(BM_Synthetic, living_room, "living_room")
    ->ArgNames({"threads", "noise"})
    ->Args({1, 1})
    ->Args({2, 1})
    ->Args({2, 0})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Synthetic, office, "office")
    ->ArgNames({"threads", "noise"})
    ->Args({2, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK_CAPTURE(BM_Synthetic, balloon, "balloon")
    ->ArgNames({"threads", "noise"})
    ->Args({1, 1})
    ->Args({2, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

/// Reads frames in a loop, rewinding at the end.
void read_loop(benchmark::State& state, cap::FrameSource& src) {
  cap::Frame f;
  for (auto _ : state) {
    if (!src.read(f)) {
      src.rewind();
      src.read(f);
    }
    benchmark::DoNotOptimize(f.depth_m.data());
  }
  state.counters["fps"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_FramesReaderRedKitchen(benchmark::State& state) {
  const std::string dir = fovea::test::data_dir() + "/redkitchen";
  if (!fs::exists(dir + "/frame-000000.color.jpg")) {
    state.SkipWithError(("missing " + dir).c_str());
    return;
  }
  cap::DatasetOptions o;
  o.decode_threads = static_cast<int>(state.range(0));
  cap::FramesSource src(dir, o);
  read_loop(state, src);
}
BENCHMARK(BM_FramesReaderRedKitchen)
    ->ArgName("decode_threads")
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

/// A temporary fixture directory shared by the reader benchmarks (60 synthetic frames, 640×480).
struct Fixture {
  fs::path dir;
  Fixture() {
    std::random_device rd;
    dir = fs::temp_directory_path() / ("fovea_capture_bench_" + std::to_string(rd()));
    fs::create_directories(dir);
    cap::synth::SyntheticSource src(options("living_room", 2, true, 60));
    cap::export_tum_dataset(src, (dir / "tum").string(), 0);
    src.rewind();
    cap::KlgWriter w((dir / "log.klg").string(), 640, 480);
    cap::Frame f;
    while (src.read(f)) w.write(f);
    w.close();
  }
  ~Fixture() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};
Fixture& fixture() {
  static Fixture f;
  return f;
}

void BM_TumReader(benchmark::State& state) {
  cap::DatasetOptions o;
  o.decode_threads = static_cast<int>(state.range(0));
  cap::TumSource src((fixture().dir / "tum").string(), o);
  read_loop(state, src);
}
BENCHMARK(BM_TumReader)->ArgName("decode_threads")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_KlgReader(benchmark::State& state) {
  cap::KlgSource src((fixture().dir / "log.klg").string(), cap::DatasetOptions{});
  read_loop(state, src);
}
BENCHMARK(BM_KlgReader)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthToCloud(benchmark::State& state) {
  cap::synth::SyntheticSource src(options("office", 1, true));
  cap::Frame f;
  src.read(f);
  const int stride = static_cast<int>(state.range(0));
  std::size_t n = 0;
  for (auto _ : state) {
    const fovea::Cloud c = cap::depth_to_cloud(f, *f.T_world_camera, stride);
    n = c.size();
    benchmark::DoNotOptimize(c.data());
  }
  state.counters["points"] = static_cast<double>(n);
}
BENCHMARK(BM_DepthToCloud)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
