// remote_server: the remote-site daemon. Streams foveated regions to operators (default), runs the
// one-shot offline mode (--once), exports a capture source as a dataset (--export-dataset,
// --export-klg), or fuses it once into a map and trajectory (--export-map, --export-trajectory).
// Thin: parse options and config, wire objects, run.
#include <spdlog/spdlog.h>

#include <boost/program_options.hpp>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <sstream>

#include "fovea/common/daemon.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/common/version.hpp"
#include "fovea/server/config.hpp"
#include "fovea/server/net/server.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/fusion/fusion_map_source.hpp"
#include "fovea/server/oneshot.hpp"

namespace po = boost::program_options;

namespace {

Eigen::Vector3d parse_vec3(const std::string& text, const std::string& what) {
  std::stringstream ss(text);
  std::string item;
  double v[3];
  int n = 0;
  while (std::getline(ss, item, ',')) {
    if (n == 3) fovea::throw_input_error(what, "expected X,Y,Z, got '" + text + "'");
    try {
      std::size_t used = 0;
      v[n] = std::stod(item, &used);
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      fovea::throw_input_error(what, "'" + item + "' is not a number in '" + text + "'");
    }
    if (!std::isfinite(v[n])) fovea::throw_input_error(what, "value '" + item + "' is not finite");
    ++n;
  }
  if (n != 3) fovea::throw_input_error(what, "expected X,Y,Z, got '" + text + "'");
  return {v[0], v[1], v[2]};
}

/// The config file (defaults without one) with --set, then the options that stand for keys:
/// --port, --map, --profile (streaming), --track (fusion.track), --source/--path/--scene (source.*).
/// Every mode reads its settings from here (--once too).
fovea::server::ServerConfig server_config(const fovea::DaemonCommandLine& cli, bool streaming) {
  namespace cap = fovea::server::capture;
  const po::variables_map& vm = cli.vm();
  std::vector<std::string> overrides = cli.overrides();
  if (vm.count("port")) overrides.push_back("server.port=" + std::to_string(vm["port"].as<int>()));
  // Paths on the command line are relative to the working directory, not to the config file.
  if (vm.count("map")) overrides.push_back("map.path=" + std::filesystem::absolute(vm["map"].as<std::string>()).string());
  if (streaming && vm.count("profile")) overrides.push_back("pipeline.profile=" + vm["profile"].as<std::string>());
  if (vm.count("track")) overrides.push_back("fusion.track=" + vm["track"].as<std::string>());
  fovea::server::ServerConfig cfg = fovea::server::load_server_config(cli.config_path(), overrides);
  cap::SourceOverrides o;
  if (vm.count("source")) o.type = vm["source"].as<std::string>();
  if (vm.count("path")) o.path = vm["path"].as<std::string>();
  if (vm.count("scene")) o.scene = vm["scene"].as<std::string>();
  cap::apply_overrides(cfg.source, o);
  return cfg;
}

void log_source(const fovea::server::capture::SourceConfig& config) {
  std::istringstream lines(fovea::server::capture::describe(config));
  for (std::string line; std::getline(lines, line);) spdlog::info("  {}", line);
}

/// --export-map FILE / --export-trajectory FILE: fuses the source once (as fast as it goes), writes
/// the stable surfels (.ply/.pcd) and/or the TUM trajectory and exits.
int export_fused(const fovea::DaemonCommandLine& cli) {
  namespace cap = fovea::server::capture;
  namespace fus = fovea::server::fusion;
  const po::variables_map& vm = cli.vm();
  return cli.guarded([&] {
    const fovea::server::ServerConfig cfg = server_config(cli, false);
    cap::SourceConfig config = cfg.source;
    config.realtime = false;
    if (config.loop && !vm.count("frames")) fovea::throw_input_error("source.loop", "a looping source never ends; give --frames N");
    const fus::FusionConfig& fcfg = cfg.fusion;
    log_source(config);
    auto source = cap::make_source(config, [](std::string_view w) { spdlog::warn("{}", w); });
    fus::SurfelMap map(fcfg);
    const std::uint64_t n = vm.count("frames") ? vm["frames"].as<std::uint64_t>() : 0;
    const auto t0 = std::chrono::steady_clock::now();
    const auto poses = fus::fuse_source(*source, map, fcfg, n);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    spdlog::info("fusion: {} frames in {:.2f} s ({:.1f} frames/s, reading included), {} surfels ({} stable), track {}",
                 poses.size(), s, s > 0 ? static_cast<double>(poses.size()) / s : 0.0, map.size(), map.stable_count(),
                 fcfg.track);
    if (vm.count("export-map")) {
      const std::string out = vm["export-map"].as<std::string>();
      map.save(out);
      spdlog::info("map: {} stable surfels written to {}", map.stable_count(), out);
    }
    if (vm.count("export-trajectory")) {
      const std::string out = vm["export-trajectory"].as<std::string>();
      fus::write_tum_trajectory(out, poses);
      spdlog::info("trajectory: {} poses written to {}", poses.size(), out);
    }
    return 0;
  });
}

int serve(const fovea::DaemonCommandLine& cli) {
  return cli.guarded([&] {
    fovea::server::ServerConfig cfg = server_config(cli, true);
    if (cfg.profiles_dir.empty()) cfg.profiles_dir = fovea::server::find_profiles_dir(cli.config_path());
    cli.start_logging(cfg.log_level, cfg.log_file, fovea::server::describe(cfg));
    if (cfg.auth_key_file.empty() && !cfg.tls.enabled() && !fovea::server::is_loopback_address(cfg.listen_address))
      spdlog::warn("{}", fovea::server::security_summary(cfg));
    else
      spdlog::info("{}", fovea::server::security_summary(cfg));
    std::shared_ptr<fovea::server::MapSource> map;
    if (cfg.map_path.empty()) {
      // No static map: the live map, fused from the configured capture source.
      fovea::server::fusion::LiveMapOptions live;
      live.lod = cfg.sampling == "lod";
      if (live.lod) spdlog::info("sampling: lod, the live multi-resolution map follows the fused map's change feed");
      live.cell_versions = cfg.rate_control == "auto";  // per-region reuse reads them
      const auto& source_cfg = cfg.source;
      const auto& fusion_cfg = cfg.fusion;
      spdlog::info("live map from the capture source (track {}, at most {} surfels)", fusion_cfg.track,
                   fusion_cfg.max_surfels);
      auto source = fovea::server::capture::make_source(source_cfg, [](std::string_view w) { spdlog::warn("{}", w); });
      // A paced or live source never waits for fusion: fusion takes the newest frame, counting skips.
      live.skip_when_behind = source_cfg.realtime || source->info().live;
      map = std::make_shared<fovea::server::fusion::FusionMapSource>(std::move(source), fusion_cfg, live);
    } else {
      const bool lod = cfg.sampling == "lod";
      const auto t0 = std::chrono::steady_clock::now();
      auto file_map = std::make_shared<fovea::server::StaticMapSource>(cfg.map_path, cfg.gaze_hit_radius_m, lod);
      spdlog::info("map {}: {} points", cfg.map_path, file_map->latest()->points.size());
      if (lod) {
        const fovea::LodMemory m = file_map->latest()->lod->memory();
        spdlog::info("sampling: lod, multi-resolution map of {} nodes, {:.1f} MB, built with the map in {:.0f} ms",
                     m.nodes, static_cast<double>(m.bytes) / 1e6,
                     std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      }
      map = file_map;
    }
    fovea::server::Server server(cfg, map);
    server.run();
    spdlog::info("remote_server stopped");
    return 0;
  });
}

/// --export-dataset DIR / --export-klg FILE with --frames N: runs the configured source (as fast as it
/// goes) into a TUM dataset or a .klg log.
int export_source(const fovea::DaemonCommandLine& cli) {
  namespace cap = fovea::server::capture;
  const po::variables_map& vm = cli.vm();
  return cli.guarded([&] {
    const bool tum = vm.count("export-dataset") > 0;
    if (tum && vm.count("export-klg")) fovea::throw_input_error("--export-klg", "give either --export-dataset or --export-klg");
    const std::string what = tum ? "--export-dataset" : "--export-klg";
    if (!vm.count("frames")) fovea::throw_input_error("--frames", "required with " + what);
    const std::uint64_t n = vm["frames"].as<std::uint64_t>();
    if (n == 0) fovea::throw_input_error("--frames", "must be >= 1");
    cap::SourceConfig config = server_config(cli, false).source;
    config.realtime = false;
    log_source(config);
    auto source = cap::make_source(config, [](std::string_view w) { spdlog::warn("{}", w); });
    const std::string out = vm[tum ? "export-dataset" : "export-klg"].as<std::string>();
    const std::uint64_t written = tum ? cap::export_tum_dataset(*source, out, n) : cap::export_klg(*source, out, n);
    if (written < n) spdlog::warn("export: the source ended after {} of {} frames", written, n);
    spdlog::info("export: {} frames of {} written to {}", written, source->info().description, out);
    return 0;
  });
}

/// --once: the regions of one eye/gaze on a static map, as files. Its settings come from the same
/// config path as the daemon's (file, --set, --map = map.path); the options --codec and
/// --gaze-hit-radius, when given, win over pipeline.codec and pipeline.gaze_hit_radius_m.
int once(const fovea::DaemonCommandLine& cli) {
  const po::variables_map& vm = cli.vm();
  fovea::server::ServerConfig cfg = server_config(cli, false);
  cli.start_logging(cfg.log_level, cfg.log_file, fovea::server::describe_once(cfg), /*one_shot=*/true);
  fovea::server::OnceOptions o;
  if (cfg.map_path.empty()) fovea::throw_input_error("--map", "required with --once (or map.path)");
  for (const char* required : {"profile", "eye", "gaze", "dump"})
    if (!vm.count(required)) fovea::throw_input_error(std::string("--") + required, "required with --once");
  o.map_path = cfg.map_path;
  o.profile_path = vm["profile"].as<std::string>();
  o.eye_m = parse_vec3(vm["eye"].as<std::string>(), "--eye");
  o.gaze = parse_vec3(vm["gaze"].as<std::string>(), "--gaze");
  if (o.gaze.norm() == 0) fovea::throw_input_error("--gaze", "gaze direction is the zero vector");
  o.dump_dir = vm["dump"].as<std::string>();
  o.dump_pcd = vm.count("dump-pcd") > 0;
  if (vm.count("codec")) o.codec_override = fovea::parse_codec_spec(vm["codec"].as<std::string>(), "--codec");
  else if (!cfg.codec.empty()) {
    o.codec_override = fovea::parse_codec_spec(cfg.codec, "pipeline.codec");
    o.codec_origin = "pipeline.codec";
  }
  o.gaze_hit_radius_m = cfg.gaze_hit_radius_m;
  if (!vm["gaze-hit-radius"].defaulted()) {
    o.gaze_hit_radius_m = vm["gaze-hit-radius"].as<float>();
    if (!(o.gaze_hit_radius_m > 0)) fovea::throw_input_error("--gaze-hit-radius", "must be > 0");
  }
  o.sampling = cfg.sampling;
  o.encode_threads = cfg.encode_threads;
  o.part_cache_mb = cfg.part_cache_mb;
  o.part_min_points = cfg.part_min_points;
  const auto s = fovea::server::run_once(o);
  spdlog::info("once: {} -> {} points, {} bytes, d0 = {:.3f} m, written to {}", s.points_in, s.points_out, s.bytes, s.d0_m,
               o.dump_dir);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  fovea::DaemonCommandLine cli(
      "remote_server",
      "usage: remote_server [--config FILE] [options]   (streams to operators until SIGINT/SIGTERM)\n"
      "       remote_server --once --map FILE --profile FILE --eye X,Y,Z --gaze X,Y,Z --dump DIR [--set key=value]\n"
      "       remote_server --export-map FILE | --export-dataset DIR --frames N | --export-klg FILE --frames N\n"
      "exit status: 0 done, 1 runtime failure, 2 bad input (option, config, file, port taken)\n",
      FOVEA_VERSION_LINE("remote_server"));
  cli.add_info_flag("help-config", "list every config key (--set key=value): unit, range, meaning", [] {
    std::cout << "remote_server config keys (config/server.yaml, --set key=value)\n"
              << fovea::server::config_help();
  });
  // clang-format off
  cli.options()
    ("port", po::value<int>(), "control port BASE; region streams on BASE+1.. (= --set server.port=BASE)")
    ("once", "one-shot offline mode: foveate a static map for one eye/gaze and dump the regions")
    ("map", po::value<std::string>(), "static map (.pcd or .ply), map frame, metres")
    ("profile", po::value<std::string>(), "--once: profile YAML file; streaming: default profile name (F0..F3, FREF)")
    ("eye", po::value<std::string>(), "eye position H as X,Y,Z (map frame, metres)")
    ("gaze", po::value<std::string>(), "gaze direction L as DX,DY,DZ (map frame)")
    ("dump", po::value<std::string>(), "output directory for region_<k>.bin and stats.json")
    ("dump-pcd", "also write decoded region_<k>.pcd and all.pcd")
    ("codec", po::value<std::string>(), "--once: override the profile's codec: NAME[:key=value,...] (wins over pipeline.codec)")
    ("gaze-hit-radius", po::value<float>()->default_value(0.005f, "0.005"),
     "--once: disc radius of map points for the gaze ray cast (m); not given: pipeline.gaze_hit_radius_m")
    ("source", po::value<std::string>(), "capture source type: synthetic|frames|tum|klg|openni2 (overrides server.yaml)")
    ("path", po::value<std::string>(), "capture source path: dataset directory, .klg file, OpenNI2 URI or .oni")
    ("scene", po::value<std::string>(), "synthetic scene: living_room|office|balloon")
    ("export-dataset", po::value<std::string>(), "write the source's frames as a TUM RGB-D dataset into DIR and exit")
    ("export-klg", po::value<std::string>(), "write the source's frames as an ElasticFusion .klg log FILE and exit")
    ("frames", po::value<std::uint64_t>(), "number of frames for --export-dataset / --export-klg (--export-map: at most)")
    ("track", po::value<std::string>(), "live map camera pose: gt (source ground truth) | icp (overrides fusion.track)")
    ("export-map", po::value<std::string>(), "fuse the source once, write the stable surfels to FILE (.ply/.pcd) and exit")
    ("export-trajectory", po::value<std::string>(), "fuse the source once, write the camera poses to FILE (TUM format) and exit");
  // clang-format on
  if (const auto status = cli.parse(argc, argv)) return *status;
  if (cli.has("export-dataset") || cli.has("export-klg")) return export_source(cli);
  if (cli.has("export-map") || cli.has("export-trajectory")) return export_fused(cli);
  if (!cli.has("once")) return serve(cli);
  return cli.guarded([&] { return once(cli); });
}
