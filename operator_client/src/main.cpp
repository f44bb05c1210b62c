// operator_client: the operator-site daemon. Streams from a remote_server (default), or decodes a
// one-shot output directory offline (--decode). Thin: parse options and config, wire, run.
#include <spdlog/spdlog.h>

#include <atomic>
#include <boost/program_options.hpp>
#include <filesystem>
#include <iostream>
#include <thread>

#include "fovea/client/bridge/foxglove_bridge.hpp"
#include "fovea/client/config.hpp"
#include "fovea/client/handoff/shm_handoff.hpp"
#include "fovea/client/latency_stats.hpp"
#include "fovea/client/net/client.hpp"
#include "fovea/client/offline_decode.hpp"
#include "fovea/common/daemon.hpp"
#include "fovea/client/viewer/camera.hpp"
#include "fovea/client/viewer/frame_store.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/version.hpp"
#include "fovea/client/progress.hpp"
#ifdef FOVEA_HAVE_VIEWER
#include "fovea/client/viewer/renderer.hpp"
#include "fovea/client/viewer/window.hpp"
#endif

namespace po = boost::program_options;

namespace {

namespace viewer = fovea::client::viewer;

/// Everything the view needs at exit: the last frame drawn offscreen from the operator's camera.
int write_exit_snapshot(const fovea::client::ClientConfig& cfg, const viewer::FrameStore& store,
                        const viewer::ViewCamera& camera, bool color_regions) {
#ifdef FOVEA_HAVE_VIEWER
  const auto f = store.newer_than(0);
  if (!f) {
    std::cerr << "operator_client: error: no frame was received; snapshot " << cfg.viewer.snapshot << " not written\n";
    return 1;
  }
  viewer::ViewCamera cam = camera;
  cam.width_px = static_cast<int>(cfg.viewer.width_px);
  cam.height_px = static_cast<int>(cfg.viewer.height_px);
  viewer::RenderOptions opt;
  opt.color_regions = color_regions;
  opt.show_robot = cfg.viewer.show_robot;
  opt.splat_scale = cfg.viewer.splat_scale;
  opt.min_splat_px = cfg.viewer.min_splat_px;
  opt.max_splat_px = cfg.viewer.max_splat_px;
  if (cfg.viewer.show_gaze && f->gaze) {
    const Eigen::Vector3d head = fovea::frames::point_O_from_U(f->gaze->head_position_cm);
    opt.gaze_px = cam.project(head + 3.0 * fovea::frames::dir_O_from_U(f->gaze->direction));
  }
  opt.top_lines = {f->profile + "  " + std::to_string(f->points) + " pts  frame " + std::to_string(f->frame.frame_id) +
                   (color_regions ? "  regions" : "")};
  viewer::write_snapshot_png(cfg.viewer.snapshot, *f, cam, opt);
  spdlog::info("snapshot of frame {} ({} points, profile {}) written to {}", f->frame.frame_id, f->points, f->profile,
               cfg.viewer.snapshot);
  return 0;
#else
  (void)cfg, (void)store, (void)camera, (void)color_regions;
  return 1;
#endif
}

int stream(const po::variables_map& vm) {
  return fovea::run_guarded("operator_client", [&] {
    std::vector<std::string> overrides;
    if (vm.count("set")) overrides = vm["set"].as<std::vector<std::string>>();
    const std::pair<const char*, const char*> flags[] = {{"server", "operator.server"}, {"profile", "operator.profile"},
                                                         {"name", "operator.name"}};
    for (const auto& [flag, key] : flags)
      if (vm.count(flag)) overrides.push_back(std::string(key) + "=" + vm[flag].as<std::string>());
    // Paths on the command line are relative to the working directory, not to the config file.
    auto abs = [](const std::string& p) { return std::filesystem::absolute(p).string(); };
    const std::pair<const char*, const char*> paths[] = {
        {"key", "operator.auth_key_file"}, {"stats-out", "output.stats_out"}, {"dump-pcd", "output.dump_pcd_dir"}};
    for (const auto& [flag, key] : paths)
      if (vm.count(flag)) overrides.push_back(std::string(key) + "=" + abs(vm[flag].as<std::string>()));
    if (vm.count("teleop-targets")) overrides.push_back("teleop.targets=" + abs(vm["teleop-targets"].as<std::string>()));
    if (vm.count("controller")) {
      const std::string c = vm["controller"].as<std::string>();
      overrides.push_back("teleop.controller=" + (c.rfind("trace:", 0) == 0 ? "trace:" + abs(c.substr(6)) : c));
    }
    if (vm.count("gaze")) {
      const std::string g = vm["gaze"].as<std::string>();
      overrides.push_back("operator.gaze=" + (g.rfind("trace:", 0) == 0 ? "trace:" + abs(g.substr(6)) : g));
    }
    if (vm.count("duration")) overrides.push_back("operator.duration_s=" + std::to_string(vm["duration"].as<double>()));
    if (vm.count("frames")) overrides.push_back("operator.max_frames=" + vm["frames"].as<std::string>());
    if (vm.count("handoff")) overrides.push_back("handoff.target=" + vm["handoff"].as<std::string>());
    if (vm.count("dump-format")) overrides.push_back("output.dump_format=" + vm["dump-format"].as<std::string>());
    if (vm.count("viewer")) overrides.push_back("viewer.enabled=true");
    if (vm.count("snapshot")) overrides.push_back("viewer.snapshot=" + abs(vm["snapshot"].as<std::string>()));
    if (vm.count("snapshot-regions")) overrides.push_back("viewer.snapshot_regions=true");
    if (vm.count("foxglove")) overrides.push_back("foxglove.port=" + vm["foxglove"].as<std::string>());
    if (vm.count("web")) overrides.push_back("foxglove.web_port=" + vm["web"].as<std::string>());
    const std::string config_path = vm.count("config") ? vm["config"].as<std::string>() : "";
    fovea::client::ClientConfig cfg = fovea::client::load_client_config(config_path, overrides);
    if (!vm["log-level"].defaulted()) cfg.log_level = vm["log-level"].as<std::string>();
    fovea::setup_logging(cfg.log_level, cfg.log_file, vm["log-level"].defaulted() ? "logging.level" : "--log-level");
    spdlog::info("operator_client starting{}", config_path.empty() ? " (no config file)" : " with " + config_path);
    for (const auto& line : fovea::client::describe(cfg)) spdlog::info("  {}", line);
#ifndef FOVEA_HAVE_VIEWER
    if (cfg.viewer.enabled || !cfg.viewer.snapshot.empty())
      fovea::throw_input_error("--viewer/--snapshot", "this build has no viewer (configure with -DFOVEA_WITH_VIEWER=ON)");
#endif
    // The gaze "viewer": the ray from the viewer's camera through the mouse pointer (through
    // viewer.gaze_point without a window). The default gaze with --viewer.
    std::unique_ptr<fovea::client::GazeSource> injected;
    viewer::ViewerGaze* mouse = nullptr;
    const viewer::ViewCamera camera = viewer::camera_from_config(cfg.viewer);
    if (cfg.gaze == "viewer" || (cfg.viewer.enabled && !vm.count("gaze") && cfg.gaze == "scripted")) {
      const double px = cfg.viewer.gaze_point[0] * camera.width_px, py = cfg.viewer.gaze_point[1] * camera.height_px;
      auto g = std::make_unique<viewer::ViewerGaze>(camera.gaze_through(px, py));
      mouse = g.get();
      injected = std::move(g);
      spdlog::info("gaze source: {}", injected->describe());
    }
    std::unique_ptr<fovea::client::handoff::ShmHandoffWriter> handoff;
    if (!cfg.handoff.name.empty()) {
      handoff = std::make_unique<fovea::client::handoff::ShmHandoffWriter>(cfg.handoff, "handoff.target");
      spdlog::info("handoff: shm /{}, {}x{} texels ({} points) x 3 slots, {} bytes", handoff->name(),
                   cfg.handoff.texture_width, handoff->capacity() / cfg.handoff.texture_width, handoff->capacity(),
                   handoff->size());
    }
    const bool view = cfg.viewer.enabled || !cfg.viewer.snapshot.empty();
    viewer::FrameStore store;
    fovea::client::Client client(cfg, std::move(injected));
    std::unique_ptr<fovea::client::bridge::FoxgloveBridge> bridge;
    if (cfg.foxglove.port) {
      cfg.foxglove.view_eye_m = cfg.viewer.eye_m, cfg.foxglove.view_target_m = cfg.viewer.target_m;
      cfg.foxglove.view_up = cfg.viewer.up;
      bridge = std::make_unique<fovea::client::bridge::FoxgloveBridge>(cfg.foxglove);
      spdlog::info("foxglove: ws://{}:{} ({}){}", cfg.foxglove.address, bridge->port(), "foxglove.websocket.v1",
                   bridge->web_port() ? fmt::format(", web view http://{}:{}/", cfg.foxglove.address, bridge->web_port()) : "");
      client.set_stats_callback([&](const std::string& line) { bridge->publish_stats(line); });
    }
    client.set_frame_callback([&](const fovea::client::FrameOut& f) {
      if (handoff) {
        handoff->publish(f);  // Eq. 3 for every point, the one conversion to U
        client.record_conversion_ms(handoff->last_conversion_ms());
      }
      if (view) store.push(f);
      if (bridge) bridge->publish(f);
    });
    fovea::client::RunSummary sum;
    viewer::ViewCamera final_camera = camera;
    bool color_regions = cfg.viewer.snapshot_regions;
    if (cfg.viewer.enabled) {
#ifdef FOVEA_HAVE_VIEWER
      std::atomic<bool> done{false};
      std::exception_ptr client_error;
      std::thread net([&] {
        try {
          sum = client.run();
        } catch (...) {
          client_error = std::current_exception();
        }
        done = true;
      });
      try {
        const auto w = viewer::run_window(cfg.viewer, store, mouse, [&](const std::string& p) { client.request_profile(p); },
                                          [&] { return client.server_profiles(); },
                                          done);
        final_camera = w.camera;
        if (!vm.count("snapshot-regions") && !cfg.viewer.snapshot_regions) color_regions = w.color_regions;
      } catch (const std::runtime_error& e) {  // no display, no OpenGL 3.3: not a bug of ours
        client.stop();
        net.join();
        std::cerr << "operator_client: error: " << e.what() << "\n";
        return 1;
      }
      client.stop();
      net.join();
      if (client_error) std::rethrow_exception(client_error);
#endif
    } else {
      sum = client.run();
    }
    if (handoff && handoff->publications())
      spdlog::info("handoff: {} frames published; conversion to textures per frame: mean {:.3f} ms, p50 {:.3f} ms, "
                   "p99 {:.3f} ms",
                   handoff->publications(), sum.conversion_ms.mean(), sum.conversion_ms.percentile(50),
                   sum.conversion_ms.percentile(99));
    if (bridge) {
      const auto b = bridge->counters();
      const double s = std::max(sum.seconds, 1e-9);
      spdlog::info("foxglove: {} clients; {} of {} frames encoded (cloud {:.3f} ms, {:.0f} kB per frame); {} messages, "
                   "{:.2f} MB sent ({:.1f} messages/s, {:.2f} MB/s); {} replaced by newer ones; {} bad inputs dropped",
                   b.clients, b.frames_encoded, b.frames_in, b.encode_ms_mean, b.cloud_bytes_mean / 1e3, b.messages_sent,
                   b.bytes_sent / 1e6, b.messages_sent / s, b.bytes_sent / 1e6 / s, b.messages_replaced, b.bad_input);
    }
    if (!sum.fatal_error.empty()) {
      std::cerr << "operator_client: error: " << sum.fatal_error << "\n";
      return 2;
    }
    if (sum.frames == 0) {
      std::cerr << "operator_client: error: no frame received: " << fovea::client::no_frame_reason(cfg, sum) << "\n";
      return 1;
    }
    if (!cfg.viewer.snapshot.empty()) return write_exit_snapshot(cfg, store, final_camera, color_regions);
    return 0;
  });
}

}  // namespace

int main(int argc, char** argv) {
  po::options_description desc("operator_client options");
  // clang-format off
  desc.add_options()
    ("help,h", "show this help")
    ("version", "print the version and git commit")
    ("config", po::value<std::string>(), "client config YAML (default: none, built-in defaults)")
    ("set", po::value<std::vector<std::string>>()->composing(), "override a config key: key.path=value (repeatable)")
    ("server", po::value<std::string>(), "HOST:PORT of the remote_server control port")
    ("gaze", po::value<std::string>(), "gaze source: scripted | trace:FILE | udp:PORT | viewer (the mouse; default with --viewer)")
    ("profile", po::value<std::string>(), "profile to request (F0..F3, FREF)")
    ("name", po::value<std::string>(), "operator name")
    ("key", po::value<std::string>(), "pre-shared key file")
    ("duration", po::value<double>(), "exit cleanly after this many seconds")
    ("frames", po::value<std::string>(), "exit cleanly after this many frames (with --duration: whichever comes first)")
    ("stats-out", po::value<std::string>(), "statistics as JSON lines; the last line is the summary")
    ("dump-pcd", po::value<std::string>(), "write every 30th received frame as PCD (or PLY) into this directory")
    ("dump-format", po::value<std::string>(), "format of --dump-pcd: pcd (XYZRGB) | ply (XYZRGB + region index)")
    ("handoff", po::value<std::string>(), "rendering handoff for a game engine: shm:NAME (POSIX shared memory)")
    ("foxglove", po::value<std::string>(), "serve the stream to Foxglove/Lichtblick: ws://127.0.0.1:PORT (foxglove.port)")
    ("web", po::value<std::string>(), "serve the live web view: http://127.0.0.1:PORT/ (foxglove.web_port; needs --foxglove)")
    ("viewer", "open the desktop viewer (mouse as gaze, keys 0-9 switch to the server's profiles)")
    ("snapshot", po::value<std::string>(), "write the operator's view of the last frame as PNG at exit (offscreen)")
    ("snapshot-regions", "the snapshot with regions coloured")
    ("controller", po::value<std::string>(), "drive the robot: trace:FILE | udp:PORT (motion-controller input)")
    ("teleop-targets", po::value<std::string>(), "task targets CSV to score a scripted teleoperation run")
    ("decode", po::value<std::string>(), "decode a one-shot output directory")
    ("reference", po::value<std::string>(), "reference cloud (.pcd/.ply) for the PSNRs")
    ("psnr-radius", po::value<double>(), "radius R of the volumetric density (m); default from stats.json")
    ("metrics-out", po::value<std::string>(), "metrics JSON output")
    ("merged-pcd", po::value<std::string>(), "also write the merged decoded cloud as PCD")
    ("log-level", po::value<std::string>()->default_value("info"), "trace|debug|info|warn|error|off");
  // clang-format on
  po::variables_map vm;
  try {
    po::store(po::parse_command_line(argc, argv, desc), vm);
    po::notify(vm);
  } catch (const po::error& e) {
    std::cerr << "operator_client: " << e.what() << "\n";
    return 2;
  }
  if (vm.count("help")) {
    std::cout << "usage: operator_client [--config FILE] [--server HOST:PORT] [options]   (streams until SIGINT/SIGTERM,\n"
              << "       --duration S or --frames N)\n"
              << "       operator_client --decode DIR --metrics-out FILE [--reference CLOUD]\n"
              << "exit status: 0 done, 1 no frame received or runtime failure (one line says why), 2 bad input\n"
              << "(option, config, file) or refused by the server (authentication, version, profile)\n\n"
              << desc << "\n";
    return 0;
  }
  if (vm.count("version")) {
    std::cout << FOVEA_VERSION_LINE("operator_client") << "\n";
    return 0;
  }
  if (!fovea::is_log_level(vm["log-level"].as<std::string>())) {
    std::cerr << "operator_client: error: --log-level: '" << vm["log-level"].as<std::string>() << "' is not one of "
              << fovea::kLogLevels << "\n";
    return 2;
  }
  if (!vm.count("decode")) return stream(vm);
  spdlog::set_level(spdlog::level::from_str(vm["log-level"].as<std::string>()));
  return fovea::run_guarded("operator_client", [&] {
    fovea::client::DecodeOptions o;
    o.dir = vm["decode"].as<std::string>();
    if (!vm.count("metrics-out")) fovea::throw_input_error("--metrics-out", "required with --decode");
    o.metrics_out = vm["metrics-out"].as<std::string>();
    if (vm.count("reference")) o.reference_path = vm["reference"].as<std::string>();
    if (vm.count("psnr-radius")) {
      o.psnr_radius_m = vm["psnr-radius"].as<double>();
      if (!(*o.psnr_radius_m > 0)) fovea::throw_input_error("--psnr-radius", "must be > 0");
    }
    if (vm.count("merged-pcd")) o.merged_pcd_out = vm["merged-pcd"].as<std::string>();
    const auto s = fovea::client::run_decode(o);
    spdlog::info("decode: {} points in {:.2f} ms", s.points, s.decode_ms);
    return 0;
  });
}
