// Codec benchmark on the real Kinect clouds in ../shared/data/pcl: PCL's octree compression at its
// three online profiles (LOW/MED/HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR), and Draco and `fovea` at
// the same geometry step and colour bits as each, plus `fovea` lossless-colour at 1 mm on one and
// on all threads, and `raw`. Prints a table and writes JSON; every figure is measured here.
//
//   build/bin/bench_codec [--repeat N] [--json out.json] [--data DIR] [--cloud NAME]... [--only SUBSTR]
//                         [--spec NAME:k=v,...]... [--no-metrics] [--voxel M]
//   build/bin/bench_codec --frame4x4 [--repeat N] [--region K] [--threads T] [--rounds R]
// --voxel M encodes each cloud as a server's sampled region of voxel size M: the cloud voxel-sampled
// at M (fovea::VoxelSampler) and EncodeContext::voxel_size_m = M (so `fovea` uses its step
// max(step_m, M / voxel_divisor) and sampled_color_bits).
// --only keeps the configurations whose spec contains SUBSTR (or whose level is SUBSTR); --spec
// replaces the list by the given codecs.
// --frame4x4 codes the regions of the F2 frame a server selects from office1 tiled 4 × 4 (4.07 M
// points, fovea::LodSelector with its defaults, one gaze) with F2's codec, one region at a time on
// `threads` (1) tasks: per region its points, bytes, FNV-1a digest of the envelope (to compare
// builds) and the fastest encode and decode CPU time of N; --region K keeps region K only and
// --rounds R repeats the whole measurement (e.g. for perf record).
// Times are the fastest of N encodes (N decodes) of the same cloud after one warm-up call, as the
// machine is shared and slower runs measure other people's jobs; the JSON also has the medians.
// Encode includes the envelope and checksum, decode verifies them. Encoders keep scratch memory
// between calls, as in a frame loop; the JSON's first_encode_ms is the cold first call.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/lod_map.hpp"
#include "fovea/common/metrics.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/common/sampling.hpp"
#include "common/digest.hpp"
#include "fovea_test_data.hpp"
#include "office1_tiles.hpp"

namespace {

using fovea::Cloud;
namespace codec = fovea::codec;

struct Config {
  std::string precision;  ///< LOW / MED / HIGH (PCL profile it matches) or "lossless"
  std::string spec;       ///< NAME[:k=v,...]
  double step_m;
  int color_bits;
  unsigned decode_threads = 1;
};

struct Result {
  std::string cloud, precision, codec, settings;
  double step_m = 0;
  int color_bits = 8;
  std::size_t points_in = 0, points_out = 0, bytes = 0;
  double first_encode_ms = 0, encode_ms = 0, decode_ms = 0, encode_cpu_ms = 0, decode_cpu_ms = 0, encode_median_ms = 0, decode_median_ms = 0, psnr_d1_db = NAN, psnr_y_db = NAN;
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

/// CPU time of the whole process (all threads), ms.
double cpu_ms() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

std::vector<Config> configs() {
  struct Pcl {
    const char* name;
    const char* profile;
    double step;
    int bits;
    bool merge;
  };
  // pointResolution and colorBitResolution of PCL's compression profiles; LOW_RES voxelizes at
  // the 1 cm octree resolution (one point per occupied voxel, at the voxel's centre), which
  // fovea's merge=true matches, with the point at its voxel's centroid to 5 mm
  // (merge_refine_bits=1).
  const Pcl pcl[] = {{"LOW", "LOW_RES_ONLINE_COMPRESSION_WITH_COLOR", 0.01, 4, true},
                     {"MED", "MED_RES_ONLINE_COMPRESSION_WITH_COLOR", 0.005, 5, false},
                     {"HIGH", "HIGH_RES_ONLINE_COMPRESSION_WITH_COLOR", 0.0001, 7, false}};
  std::vector<Config> out;
  for (const Pcl& p : pcl) {
    char step[32];
    std::snprintf(step, sizeof step, "%g", p.step);
    const std::string common = std::string("step_m=") + step + ",color_bits=" + std::to_string(p.bits);
    out.push_back({p.name, std::string("pcl_octree:profile=") + p.profile, p.step, p.bits});
    out.push_back({p.name, "draco:" + common, p.step, p.bits});
    const std::string merge = p.merge ? ",merge=true,merge_refine_bits=1" : "";
    out.push_back({p.name, "fovea:" + common + merge + ",threads=1", p.step, p.bits});
    out.push_back({p.name, "fovea:" + common + merge, p.step, p.bits, 0});
  }
  out.push_back({"lossless", "fovea:step_m=0.001,color_bits=8,threads=1", 0.001, 8});
  out.push_back({"lossless", "fovea:step_m=0.001,color_bits=8,threads=2", 0.001, 8, 2});
  out.push_back({"lossless", "fovea:step_m=0.001,color_bits=8", 0.001, 8, 0});
  out.push_back({"lossless", "fovea:step_m=0.001,color_bits=8,entropy=zstd,threads=1", 0.001, 8});
  out.push_back({"lossless", "draco:step_m=0.001,color_bits=8", 0.001, 8});
  out.push_back({"lossless", "raw", 0, 8});
  return out;
}

/// --frame4x4: the regions of F2's frame on office1 4 × 4, each encoded and decoded `repeat` times.
int frame4x4(int repeat, int only_region, unsigned threads, int rounds) {
  const fovea::Cloud& map = fovea::bench::office1_tiled(4, "bench_codec");
  fovea::LodMap lod;
  lod.build(map);
  const fovea::Profile f2 = fovea::load_profile(fovea::test::source_dir() + "/config/profiles/F2.yaml");
  const fovea::GazeRay ray{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)};
  fovea::LodSelector selector;
  const fovea::FoveatedFrame& f = selector.run(lod, ray, f2);
  fovea::CodecSpec spec = f2.codec;
  spec.params.emplace_back("threads", std::to_string(threads));
  const auto c = codec::make_codec(spec, "F2");
  std::printf("map %zu points, F2 frame %zu points, codec %s\n", map.size(), f.points_out(), c->settings().c_str());
  std::printf("%6s %8s %9s %9s %16s %9s %9s\n", "region", "voxel_mm", "points", "bytes", "fnv1a", "enc_cpu", "dec_cpu");
  for (int round = 0; round < rounds; ++round)
    for (std::size_t k = 0; k < f.regions.size(); ++k) {
      const fovea::FoveatedRegion& r = f.regions[k];
      if (r.points.empty() || (only_region >= 0 && static_cast<std::size_t>(only_region) != k)) continue;
      codec::EncodeContext ctx;
      ctx.voxel_size_m = r.voxel_size_m;
      std::vector<std::uint8_t> bytes = codec::encode(*c, r.points, ctx);  // warm-up
      double enc = 1e30, dec = 1e30;
      for (int i = 0; i < repeat; ++i) {
        const double c0 = cpu_ms();
        bytes = codec::encode(*c, r.points, ctx);
        enc = std::min(enc, cpu_ms() - c0);
      }
      codec::DecodeLimits limits;
      limits.threads = threads;
      codec::DecodeResult d;
      codec::decode_into(bytes, d, limits);
      if (!d.ok || d.points.size() != r.points.size()) {
        std::fprintf(stderr, "bench_codec: region %zu does not decode: %s\n", k, d.error.c_str());
        return 1;
      }
      for (int i = 0; i < repeat; ++i) {
        const double c0 = cpu_ms();
        codec::decode_into(bytes, d, limits);
        dec = std::min(dec, cpu_ms() - c0);
      }
      const std::uint64_t h = fovea::test::fnv1a(bytes);
      std::printf("%6zu %8.2f %9zu %9zu %016llx %9.3f %9.3f\n", k, r.voxel_size_m * 1e3, r.points.size(), bytes.size(),
                  static_cast<unsigned long long>(h), enc, dec);
      std::fflush(stdout);
    }
  return 0;
}

nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

}  // namespace

int main(int argc, char** argv) {
  int repeat = 5;
  std::string json_path, data = fovea::test::data_dir(), only;
  std::vector<std::string> clouds, specs;
  bool metrics = true;
  double voxel = 0;
  bool frame = false;
  int region = -1, rounds = 1;
  unsigned frame_threads = 1;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "bench_codec: " << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--repeat")
      repeat = std::max(1, std::stoi(next()));
    else if (a == "--json")
      json_path = next();
    else if (a == "--data")
      data = next();
    else if (a == "--cloud")
      clouds.push_back(next());
    else if (a == "--only")
      only = next();
    else if (a == "--no-metrics")
      metrics = false;
    else if (a == "--voxel")
      voxel = std::stod(next());
    else if (a == "--frame4x4")
      frame = true;
    else if (a == "--region")
      region = std::stoi(next());
    else if (a == "--threads")
      frame_threads = static_cast<unsigned>(std::stoi(next()));
    else if (a == "--rounds")
      rounds = std::max(1, std::stoi(next()));
    else if (a == "--spec")
      specs.push_back(next());
    else {
      std::cerr << "usage: bench_codec [--repeat N] [--json FILE] [--data DIR] [--cloud NAME]... [--only SUBSTR] "
                   "[--spec NAME:k=v,...]... [--no-metrics] [--voxel M]\n"
                   "       bench_codec --frame4x4 [--repeat N] [--region K] [--threads T] [--rounds R]\n";
      return 2;
    }
  }
  if (frame) return frame4x4(repeat, region, frame_threads, rounds);
  if (clouds.empty()) clouds = {"office1", "five_people", "table_scene_mug_stereo_textured", "milk_cartoon_all_small_clorox"};

  std::vector<Result> results;
  std::printf("%-13s %-8s %-52s %8s %3s %8s %9s %7s %8s %8s %8s %8s %7s %7s %7s\n", "cloud", "level", "codec", "step_m",
              "cb", "pts_out", "bytes", "bit/pt", "enc_ms", "dec_ms", "enc_cpu", "dec_cpu", "D1_dB", "Y_dB", "Mpt/s");
  for (const std::string& name : clouds) {
    const std::string path = data + "/pcl/" + name + ".pcd";
    if (!std::filesystem::exists(path)) {
      std::cerr << "bench_codec: missing " << path << " (set --data or FOVEA_DATA_DIR)\n";
      return 2;
    }
    Cloud cloud = fovea::load_cloud(path);
    if (voxel > 0) {
      Cloud sampled;
      fovea::VoxelSampler().sample(cloud, voxel, sampled);
      cloud = std::move(sampled);
    }
    codec::EncodeContext ctx;
    ctx.voxel_size_m = voxel;
    std::vector<Config> todo = configs();
    if (!specs.empty()) {  // --spec: just these, step and colour bits from their settings
      todo.clear();
      for (const std::string& sp : specs) {
        const fovea::CodecSpec cs = fovea::parse_codec_spec(sp, "--spec");
        Config c{"custom", sp, 0, 8};
        for (const auto& [k, v] : cs.params) {
          if (k == "step_m") c.step_m = std::stod(v);
          if (k == "color_bits") c.color_bits = std::stoi(v);
          if (k == "threads" && v == "0") c.decode_threads = 0;
        }
        todo.push_back(c);
      }
    }
    for (const Config& cfg : todo) {
      if (!only.empty() && cfg.spec.find(only) == std::string::npos && cfg.precision != only) continue;
      const auto c = codec::make_codec(fovea::parse_codec_spec(cfg.spec, "bench"), "bench");
      const auto t_first = std::chrono::steady_clock::now();
      std::vector<std::uint8_t> bytes = codec::encode(*c, cloud, ctx);  // warm-up
      const double first_ms = ms_since(t_first);
      std::vector<double> enc, dec, enc_cpu, dec_cpu;
      for (int r = 0; r < repeat; ++r) {
        const double c0 = cpu_ms();
        const auto t0 = std::chrono::steady_clock::now();
        bytes = codec::encode(*c, cloud, ctx);
        enc.push_back(ms_since(t0));
        enc_cpu.push_back(cpu_ms() - c0);
      }
      codec::DecodeLimits limits;
      limits.threads = cfg.decode_threads;
      codec::DecodeResult d;  // reused, as a client's frame loop does
      codec::decode_into(bytes, d, limits);
      if (!d.ok) {
        std::cerr << "bench_codec: " << cfg.spec << " on " << name << " does not decode: " << d.error << "\n";
        return 1;
      }
      for (int r = 0; r < repeat; ++r) {
        const double c0 = cpu_ms();
        const auto t0 = std::chrono::steady_clock::now();
        codec::decode_into(bytes, d, limits);
        dec.push_back(ms_since(t0));
        dec_cpu.push_back(cpu_ms() - c0);
      }
      Result res;
      res.cloud = name;
      res.precision = cfg.precision;
      res.codec = codec::to_string(c->id());
      res.settings = c->settings();
      res.step_m = cfg.step_m;
      res.color_bits = cfg.color_bits;
      res.points_in = cloud.size();
      res.points_out = d.points.size();
      res.bytes = bytes.size();
      res.encode_ms = *std::min_element(enc.begin(), enc.end());
      res.decode_ms = *std::min_element(dec.begin(), dec.end());
      res.encode_cpu_ms = *std::min_element(enc_cpu.begin(), enc_cpu.end());
      res.decode_cpu_ms = *std::min_element(dec_cpu.begin(), dec_cpu.end());
      res.encode_median_ms = median(enc);
      res.first_encode_ms = first_ms;
      res.decode_median_ms = median(dec);
      if (metrics && !d.points.empty()) {
        res.psnr_d1_db = fovea::psnr_d1(cloud, d.points).psnr_db;
        res.psnr_y_db = fovea::psnr_y(cloud, d.points).psnr_db;
      }
      results.push_back(res);
      const std::string label = cfg.spec.substr(0, 52);
      std::printf("%-13.13s %-8s %-52s %8g %3d %8zu %9zu %7.2f %8.2f %8.2f %8.2f %8.2f %7.2f %7.2f %7.1f\n",
                  name.c_str(), cfg.precision.c_str(), label.c_str(), cfg.step_m, cfg.color_bits, res.points_out,
                  res.bytes, 8.0 * res.bytes / res.points_in, res.encode_ms, res.decode_ms, res.encode_cpu_ms,
                  res.decode_cpu_ms, res.psnr_d1_db, res.psnr_y_db, res.points_in / (res.encode_ms * 1e3));
      std::fflush(stdout);
    }
  }

  // The targets per cloud and PCL profile: fovea's bytes and D1 against PCL's, and how many times
  // faster it encodes and decodes: wall time with its default threads (x_wall) and CPU time on one
  // thread (x_cpu1, robust to other jobs on a shared machine; PCL runs on one thread).
  auto find = [&](const Result& p, const char* threads) -> const Result* {
    for (const Result& f : results)
      if (f.codec == "fovea" && f.cloud == p.cloud && f.precision == p.precision &&
          f.settings.find(threads) != std::string::npos)
        return &f;
    return nullptr;
  };
  std::printf("\nfovea vs PCL at each PCL profile's precision:\n");
  std::printf("%-13s %-5s %10s %10s %7s %7s %9s %9s %9s %9s %6s\n", "cloud", "level", "bytes_pcl", "bytes_fv", "dD1_dB",
              "dY_dB", "enc_xwall", "dec_xwall", "enc_xcpu1", "dec_xcpu1", "ok");
  for (const Result& p : results) {
    if (p.codec != "pcl_octree") continue;
    const Result* f = find(p, "threads=0");
    const Result* f1 = find(p, "threads=1");
    if (!f || !f1) continue;
    const double ew = p.encode_ms / f->encode_ms, dw = p.decode_ms / f->decode_ms;
    const double ec = p.encode_cpu_ms / f1->encode_cpu_ms, dc = p.decode_cpu_ms / f1->decode_cpu_ms;
    const bool ok = f->bytes <= p.bytes && !(f->psnr_d1_db < p.psnr_d1_db) && std::max(ew, ec) >= 10 && std::max(dw, dc) >= 10;
    std::printf("%-13.13s %-5s %10zu %10zu %7.2f %7.2f %9.1f %9.1f %9.1f %9.1f %6s\n", p.cloud.c_str(), p.precision.c_str(),
                p.bytes, f->bytes, f->psnr_d1_db - p.psnr_d1_db, f->psnr_y_db - p.psnr_y_db, ew, dw, ec, dc,
                ok ? "yes" : "SHORT");
  }
  std::printf("\nfovea lossless colour at 1 mm, one thread (target 40 Mpoints/s):\n");
  for (const Result& r : results)
    if (r.codec == "fovea" && r.precision == "lossless" && r.settings.find("threads=1") != std::string::npos &&
        r.settings.find("entropy=rans") != std::string::npos)
      std::printf("%-13.13s %8zu points  encode %6.2f ms wall = %5.1f Mpoints/s, %6.2f ms CPU = %5.1f Mpoints/s\n",
                  r.cloud.c_str(), r.points_in, r.encode_ms, r.points_in / (r.encode_ms * 1e3), r.encode_cpu_ms,
                  r.points_in / (r.encode_cpu_ms * 1e3));

  if (!json_path.empty()) {
    nlohmann::json j = nlohmann::json::array();
    for (const Result& r : results)
      j.push_back({{"cloud", r.cloud},
                   {"precision", r.precision},
                   {"codec", r.codec},
                   {"settings", r.settings},
                   {"geometry_step_m", r.step_m},
                   {"color_bits", r.color_bits},
                   {"points_in", r.points_in},
                   {"points_out", r.points_out},
                   {"bytes", r.bytes},
                   {"bits_per_point", 8.0 * r.bytes / r.points_in},
                   {"encode_ms", r.encode_ms},
                   {"decode_ms", r.decode_ms},
                   {"encode_median_ms", r.encode_median_ms},
                   {"first_encode_ms", r.first_encode_ms},
                   {"encode_cpu_ms", r.encode_cpu_ms},
                   {"decode_cpu_ms", r.decode_cpu_ms},
                   {"decode_median_ms", r.decode_median_ms},
                   {"encode_mpoints_per_s", r.points_in / (r.encode_ms * 1e3)},
                   {"psnr_d1_db", number_or_null(r.psnr_d1_db)},
                   {"psnr_y_db", number_or_null(r.psnr_y_db)}});
    std::ofstream out(json_path);
    out << j.dump(2) << "\n";
    if (!out) {
      std::cerr << "bench_codec: cannot write " << json_path << "\n";
      return 1;
    }
  }
  return 0;
}
