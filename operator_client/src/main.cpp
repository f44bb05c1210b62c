// operator_client: the operator-site daemon. Streams from a remote_server (default), or decodes a
// one-shot output directory offline (--decode). Thin: parse options and config, wire, run.
#include <spdlog/spdlog.h>

#include <boost/program_options.hpp>
#include <filesystem>
#include <iostream>

#include "fovea/client/config.hpp"
#include "fovea/client/net/client.hpp"
#include "fovea/client/offline_decode.hpp"
#include "fovea/common/daemon.hpp"
#include "fovea/common/error.hpp"

namespace po = boost::program_options;

namespace {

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
    const std::string config_path = vm.count("config") ? vm["config"].as<std::string>() : "";
    fovea::client::ClientConfig cfg = fovea::client::load_client_config(config_path, overrides);
    if (!vm["log-level"].defaulted()) cfg.log_level = vm["log-level"].as<std::string>();
    fovea::setup_logging(cfg.log_level, cfg.log_file);
    spdlog::info("operator_client starting{}", config_path.empty() ? " (no config file)" : " with " + config_path);
    for (const auto& line : fovea::client::describe(cfg)) spdlog::info("  {}", line);
    fovea::client::Client client(cfg);
    const auto sum = client.run();
    if (!sum.fatal_error.empty()) {
      std::cerr << "operator_client: error: " << sum.fatal_error << "\n";
      return 2;
    }
    return 0;
  });
}

}  // namespace

int main(int argc, char** argv) {
  po::options_description desc("operator_client options");
  // clang-format off
  desc.add_options()
    ("help,h", "show this help")
    ("config", po::value<std::string>(), "client config YAML (default: none, built-in defaults)")
    ("set", po::value<std::vector<std::string>>()->composing(), "override a config key: key.path=value (repeatable)")
    ("server", po::value<std::string>(), "HOST:PORT of the remote_server control port")
    ("gaze", po::value<std::string>(), "gaze source: scripted | trace:FILE | udp:PORT")
    ("profile", po::value<std::string>(), "profile to request (F0..F3, FREF)")
    ("name", po::value<std::string>(), "operator name")
    ("key", po::value<std::string>(), "pre-shared key file")
    ("duration", po::value<double>(), "exit cleanly after this many seconds")
    ("stats-out", po::value<std::string>(), "statistics as JSON lines; the last line is the summary")
    ("dump-pcd", po::value<std::string>(), "write every 30th received frame as PCD into this directory")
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
    std::cout << desc << "\n";
    return 0;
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
