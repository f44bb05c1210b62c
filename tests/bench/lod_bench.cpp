// The exact foveation path (partition + voxel centroids over the whole map) against the selection
// from the multi-resolution map (lod_map.hpp) on office1 (254,456 points) and office1 tiled 2×2 and
// 4×4 (1.0 M, 4.1 M points), F2, one gaze: per-frame partition + selection time, points, encoded
// bytes, D1 PSNR and acuity error share of the decoded frame against the map (both computed once,
// after the timed loop). Run: build/bin/bench_lod [--benchmark_filter=4x4].
#include <benchmark/benchmark.h>
#include <time.h>

#include <filesystem>
#include <iostream>
#include <map>
#include <tuple>
#include <utility>

#include "fovea/common/acuity_error.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/cloud_tiles.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/lod_map.hpp"
#include "fovea/common/metrics.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/fusion/live_lod.hpp"
#include "fovea/server/fusion/surfel_map.hpp"
#include "common/digest.hpp"
#include "fovea_test_data.hpp"
#include "office1_tiles.hpp"

namespace {

const fovea::Cloud& tiled(int n) { return fovea::bench::office1_tiled(n, "bench_lod"); }

/// The map of office1 tiled n×n; cells: LodMapConfig::level_cells_max × 100 (0: no cell arrays).
const fovea::LodMap& lod_map(int n, std::uint32_t leaf_points, int cells = 50) {
  static std::map<std::tuple<int, std::uint32_t, int>, fovea::LodMap> maps;
  auto it = maps.find({n, leaf_points, cells});
  if (it != maps.end()) return it->second;
  fovea::LodMapConfig cfg;
  cfg.leaf_points = leaf_points;
  cfg.level_cells_max = cells / 100.0;
  fovea::LodMap& m = maps.emplace(std::tuple{n, leaf_points, cells}, fovea::LodMap(cfg)).first->second;
  m.build(tiled(n));
  return m;
}

const fovea::Profile& f2() {
  static const fovea::Profile p = fovea::load_profile(fovea::test::source_dir() + "/config/profiles/F2.yaml");
  return p;
}

const fovea::GazeRay kRay{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)};

/// Encoded bytes, D1 PSNR and acuity error share of a frame's decoded regions against the map.
void quality(benchmark::State& state, const fovea::FoveatedFrame& f, const fovea::Cloud& map) {
  const auto codec = fovea::codec::make_codec(f2().codec, "F2");
  std::size_t bytes = 0;
  fovea::Cloud decoded;
  for (const fovea::FoveatedRegion& r : f.regions) {
    if (r.points.empty()) continue;
    const auto b = fovea::codec::encode(*codec, r.points, fovea::codec::EncodeContext{r.voxel_size_m});
    bytes += b.size();
    const fovea::codec::DecodeResult d = fovea::codec::decode(b);
    decoded.insert(decoded.end(), d.points.begin(), d.points.end());
  }
  state.counters["bytes"] = static_cast<double>(bytes);
  state.counters["d1_db"] = fovea::psnr_d1(map, decoded).psnr_db;
  state.counters["acuity_err"] = fovea::acuity_error_share(map, decoded, kRay, f2().acuity).share;
}

/// FNV-1a of every region's points (bytes, in order) and voxel size: two selections that give the
/// same frame to the bit give the same value (24 bits, the benchmark's label).
double frame_hash(const fovea::FoveatedFrame& f) {
  std::uint64_t h = fovea::test::kFnv1aBasis;
  const auto mix = [&h](const void* p, std::size_t n) { h = fovea::test::fnv1a({static_cast<const std::uint8_t*>(p), n}, h); };
  for (const fovea::FoveatedRegion& r : f.regions) {
    mix(&r.voxel_size_m, sizeof r.voxel_size_m);
    mix(r.points.data(), r.points.size() * sizeof(fovea::Point));
  }
  return static_cast<double>((h ^ (h >> 24) ^ (h >> 48)) & 0xFFFFFF);
}

void count(benchmark::State& state, const fovea::FoveatedFrame& f, double ms) {
  state.SetLabel("frame " + std::to_string(static_cast<std::uint32_t>(frame_hash(f))));
  state.counters["map_points"] = static_cast<double>(f.points_in);
  state.counters["points"] = static_cast<double>(f.points_out());
  state.counters["part_sel_ms"] = ms / static_cast<double>(state.iterations());
  state.counters["d0_m"] = f.d0.d0_m;
  for (std::size_t k = 0; k < f.regions.size(); ++k)
    state.counters["r" + std::to_string(k)] = static_cast<double>(f.regions[k].points.size());
}

void BM_Exact(benchmark::State& state) {
  const fovea::Cloud& map = tiled(static_cast<int>(state.range(0)));
  fovea::Foveator foveator;
  double ms = 0;
  for (auto _ : state) {
    const fovea::FoveatedFrame& f = foveator.run(map, kRay, f2());
    ms += f.partition_ms + f.sampling_ms;
    benchmark::DoNotOptimize(f);
  }
  const fovea::FoveatedFrame& f = foveator.run(map, kRay, f2());
  count(state, f, ms);
  quality(state, f, map);
}

double cpu_ms(clockid_t clock) {
  timespec t{};
  clock_gettime(clock, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

// BM_Lod/tiles/node_fraction·100/angular/leaf_points/threads/chunks/cells: threads 1 selects on the
// calling thread, more on a WorkerPool of threads − 1 workers and the caller (the server's encoder
// pool is 2 helpers and the pipeline thread). cpu_ms: the process's CPU time a frame (every thread).
void BM_Lod(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const fovea::LodMap& lod = lod_map(n, static_cast<std::uint32_t>(state.range(3)), static_cast<int>(state.range(6)));
  const auto threads = static_cast<unsigned>(state.range(4));
  fovea::WorkerPool pool(threads > 1 ? threads - 1 : 0);
  fovea::LodSelectConfig cfg{state.range(1) / 100.0, state.range(2) != 0};
  cfg.chunks = static_cast<std::uint32_t>(state.range(5));
  fovea::LodSelector selector(cfg, threads > 1 ? pool.executor() : fovea::ParallelFor{});
  double ms = 0;
  const double cpu0 = cpu_ms(CLOCK_PROCESS_CPUTIME_ID);
  for (auto _ : state) {
    const fovea::FoveatedFrame& f = selector.run(lod, kRay, f2());
    ms += f.partition_ms + f.sampling_ms;
    benchmark::DoNotOptimize(f);
  }
  state.counters["cpu_ms"] = (cpu_ms(CLOCK_PROCESS_CPUTIME_ID) - cpu0) / static_cast<double>(state.iterations());
  const fovea::FoveatedFrame& f = selector.run(lod, kRay, f2());
  count(state, f, ms);
  state.counters["nodes_used"] = static_cast<double>(selector.stats().nodes_used);
  state.counters["points_read"] = static_cast<double>(selector.stats().points_read);
  state.counters["visited"] = static_cast<double>(selector.stats().nodes_visited);
  state.counters["classified"] = static_cast<double>(selector.stats().points_classified);
  state.counters["merged"] = static_cast<double>(selector.stats().voxels_merged);
  state.counters["cells_used"] = static_cast<double>(selector.stats().cells_used);
  const fovea::LodMemory mem = lod.memory();
  state.counters["lod_MB"] = static_cast<double>(mem.bytes) / 1e6;
  state.counters["cells_MB"] = static_cast<double>(mem.cell_bytes) / 1e6;
  state.counters["cells"] = static_cast<double>(mem.cells);
  state.counters["nodes"] = static_cast<double>(mem.nodes);
  state.counters["inner"] = static_cast<double>(mem.inner_nodes);
  quality(state, f, tiled(n));
}

// Interleaved so that both see the same machine load.
// BM_Lod/tiles/node_fraction·100/angular/leaf_points/threads/chunks/cells; the defaults are
// 50/0/8/-/16/50; cells 0: a map without cell arrays (the walk down to points);
// node_fraction 0.01 takes only nodes that lie in one voxel of the grid (the exact path's output);
// chunks 1 is one serial walk.
BENCHMARK(BM_Exact)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Lod)->Args({1, 50, 0, 8, 1, 1, 50})->Args({1, 50, 0, 8, 1, 1, 0})->Args({1, 50, 0, 8, 2, 16, 0})->Args({1, 50, 0, 8, 1, 16, 50})->Args({1, 50, 0, 8, 2, 16, 50})->Args({1, 100, 0, 8, 1, 16, 50})->Args({1, 50, 0, 2, 1, 16, 50})->Args({1, 50, 0, 32, 1, 16, 50})->Args({1, 1, 0, 8, 1, 16, 50})->Args({1, 50, 1, 8, 1, 16, 50})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Exact)->Arg(2)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Lod)->Args({2, 50, 0, 8, 1, 1, 50})->Args({2, 50, 0, 8, 1, 1, 0})->Args({2, 50, 0, 8, 2, 16, 0})->Args({2, 50, 0, 8, 1, 16, 50})->Args({2, 50, 0, 8, 2, 16, 50})->Args({2, 100, 0, 8, 1, 16, 50})->Args({2, 1, 0, 8, 1, 16, 50})->Args({2, 50, 1, 8, 1, 16, 50})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Exact)->Arg(4)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Lod)->Args({4, 50, 0, 8, 1, 1, 50})->Args({4, 50, 0, 8, 1, 1, 0})->Args({4, 50, 0, 8, 2, 16, 0})->Args({4, 50, 0, 8, 1, 16, 50})->Args({4, 50, 0, 8, 2, 16, 50})->Args({4, 50, 0, 8, 3, 16, 50})->Args({4, 50, 0, 8, 2, 32, 50})->Args({4, 100, 0, 8, 1, 16, 50})->Args({4, 50, 0, 2, 1, 16, 50})->Args({4, 1, 0, 8, 1, 16, 50})->Args({4, 25, 0, 8, 1, 16, 50})->Args({4, 50, 1, 8, 1, 16, 50})->Args({4, 1, 0, 2, 1, 16, 50})->Unit(benchmark::kMillisecond);
// 16.3 M points (office1 8×8): needs ~2 GB.
BENCHMARK(BM_Exact)->Arg(8)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Lod)->Args({8, 50, 0, 8, 1, 1, 50})->Args({8, 50, 0, 8, 1, 1, 0})->Args({8, 50, 0, 8, 2, 16, 0})->Args({8, 50, 0, 8, 1, 16, 50})->Args({8, 50, 0, 8, 2, 16, 50})->Args({8, 1, 0, 8, 1, 16, 50})->Args({8, 50, 1, 8, 1, 16, 50})->Unit(benchmark::kMillisecond);

/// Building the pyramid of a static map once (what the server does at load).
/// BM_LodBuild/tiles/cells (level_cells_max × 100; 0: no cell arrays).
void BM_LodBuild(benchmark::State& state) {
  const fovea::Cloud& map = tiled(static_cast<int>(state.range(0)));
  fovea::LodMapConfig cfg;
  cfg.level_cells_max = static_cast<double>(state.range(1)) / 100.0;
  fovea::LodMemory mem;
  for (auto _ : state) {
    fovea::LodMap m(cfg);
    m.build(map);
    mem = m.memory();
    benchmark::DoNotOptimize(m.size());
  }
  state.counters["MB"] = static_cast<double>(mem.bytes) / 1e6;
  state.counters["cells_MB"] = static_cast<double>(mem.cell_bytes) / 1e6;
  state.counters["B_a_point"] = static_cast<double>(mem.bytes) / static_cast<double>(map.size());
  state.counters["cell_B_a_point"] = static_cast<double>(mem.cell_bytes) / static_cast<double>(map.size());
}
BENCHMARK(BM_LodBuild)->Args({1, 0})->Args({1, 50})->Args({2, 0})->Args({2, 50})->Args({4, 0})->Args({4, 50})->Args({8, 0})->Args({8, 50})->Unit(benchmark::kMillisecond)->Iterations(2);

/// The live map's pyramid: the redkitchen frames 0–99 fused with ground-truth poses (FusionConfig
/// defaults, 2 threads), the pyramid following each frame's change feed as the server's fusion
/// thread does (the map published last stays held, as the newest snapshot holds it, so each frame
/// goes into the other map: a frame's changes are applied about twice). Per fused frame: fusion's
/// CPU (process, both threads) and the pyramid's commit CPU (thread), the feed's changes; then the
/// last frame's F2 selection against the exact path over the same stable surfels (eye at the last
/// camera, gaze at the map's centroid): CPU ms, points and D1 of lod's frame against exact's.
void BM_LiveLod(benchmark::State& state) {
  namespace cap = fovea::server::capture;
  namespace fus = fovea::server::fusion;
  cap::SourceConfig sc;
  sc.type = "frames";
  sc.path = fovea::test::data_dir() + "/redkitchen";
  sc.realtime = false;
  if (!std::filesystem::exists(sc.path)) {
    state.SkipWithError("redkitchen data missing (set FOVEA_DATA_DIR)");
    return;
  }
  std::vector<cap::Frame> frames;
  {
    auto src = cap::make_source(sc);
    cap::Frame f;
    while (src->read(f)) frames.push_back(f);
  }
  double fuse_cpu = 0, lod_cpu = 0, lod_max = 0, changes = 0, applied = 0, copies = 0, compact_ms = 0;
  std::size_t n = 0;
  fus::SurfelMap map{fus::FusionConfig{}};
  std::shared_ptr<const fovea::LodMap> held;
  std::unique_ptr<fus::LiveLod> lod;
  for (auto _ : state) {
    map = fus::SurfelMap{fus::FusionConfig{}};
    lod = std::make_unique<fus::LiveLod>();
    held.reset();
    for (const cap::Frame& f : frames) {
      const double c0 = cpu_ms(CLOCK_PROCESS_CPUTIME_ID);
      map.fuse(f, *f.T_world_camera);
      const double c1 = cpu_ms(CLOCK_PROCESS_CPUTIME_ID);
      const fovea::server::DiscChanges c = map.take_stable_changes();
      const double t0 = cpu_ms(CLOCK_THREAD_CPUTIME_ID);
      held = lod->commit(c);
      const double t1 = cpu_ms(CLOCK_THREAD_CPUTIME_ID);
      fuse_cpu += c1 - c0, lod_cpu += t1 - t0, lod_max = std::max(lod_max, t1 - t0);
      changes += static_cast<double>(c.removed.size() + c.upserted.size());
      applied += static_cast<double>(lod->last_commit().frames_applied);
      copies += lod->last_commit().copied;
      compact_ms += lod->last_commit().compact_ms;
      ++n;
    }
  }
  const double fn = static_cast<double>(std::max<std::size_t>(n, 1));
  state.counters["fuse_cpu_ms"] = fuse_cpu / fn;
  state.counters["lod_cpu_ms"] = lod_cpu / fn;
  state.counters["lod_cpu_max_ms"] = lod_max;
  state.counters["compact_ms"] = compact_ms / fn;  // wall, part of lod_cpu_ms
  state.counters["lod_share"] = lod_cpu / std::max(fuse_cpu, 1e-9);
  state.counters["changes"] = changes / fn;
  state.counters["frames_applied"] = applied / fn;
  state.counters["copies"] = copies;
  state.counters["stable"] = static_cast<double>(held->size());
  state.counters["lod_MB"] = static_cast<double>(lod->memory_bytes()) / 1e6;
  // The last frame, lod against exact over the same stable surfels.
  const fovea::Cloud live = map.to_cloud();
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const fovea::Point& p : live) mean += Eigen::Vector3d(p.x, p.y, p.z);
  mean /= static_cast<double>(std::max<std::size_t>(live.size(), 1));
  const Eigen::Vector3d eye = frames.back().T_world_camera->translation();
  const fovea::GazeRay ray{eye, (mean - eye).normalized()};
  fovea::Foveator exact;
  fovea::LodSelector sel;
  double e_ms = 0, l_ms = 0;
  constexpr int kReps = 5;
  for (int i = 0; i < kReps; ++i) {
    const double a = cpu_ms(CLOCK_THREAD_CPUTIME_ID);
    benchmark::DoNotOptimize(exact.run(live, ray, f2()));
    const double b = cpu_ms(CLOCK_THREAD_CPUTIME_ID);
    benchmark::DoNotOptimize(sel.run(*held, ray, f2()));
    const double c = cpu_ms(CLOCK_THREAD_CPUTIME_ID);
    e_ms += b - a, l_ms += c - b;
  }
  const fovea::FoveatedFrame& e = exact.run(live, ray, f2());
  const fovea::FoveatedFrame& l = sel.run(*held, ray, f2());
  fovea::Cloud pe, pl;
  for (const auto& r : e.regions) pe.insert(pe.end(), r.points.begin(), r.points.end());
  for (const auto& r : l.regions) pl.insert(pl.end(), r.points.begin(), r.points.end());
  state.counters["exact_sel_cpu_ms"] = e_ms / kReps;
  state.counters["lod_sel_cpu_ms"] = l_ms / kReps;
  state.counters["exact_points"] = static_cast<double>(e.points_out());
  state.counters["lod_points"] = static_cast<double>(l.points_out());
  state.counters["d1_lod_vs_exact_db"] = fovea::psnr_d1(pe, pl).psnr_db;
  state.counters["d1_exact_db"] = fovea::psnr_d1(live, pe).psnr_db;
  state.counters["d1_lod_db"] = fovea::psnr_d1(live, pl).psnr_db;
}
BENCHMARK(BM_LiveLod)->Unit(benchmark::kMillisecond)->Iterations(1);

}  // namespace

BENCHMARK_MAIN();
