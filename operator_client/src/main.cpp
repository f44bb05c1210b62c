// operator_client: the operator-site daemon. Today it runs the offline decode of one-shot output
// (--decode); the streaming client arrives with the daemons work.
#include <spdlog/spdlog.h>

#include <boost/program_options.hpp>
#include <iostream>

#include "fovea/client/offline_decode.hpp"
#include "fovea/common/error.hpp"

namespace po = boost::program_options;

int main(int argc, char** argv) {
  po::options_description desc("operator_client options");
  // clang-format off
  desc.add_options()
    ("help,h", "show this help")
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
  spdlog::set_level(spdlog::level::from_str(vm["log-level"].as<std::string>()));
  if (!vm.count("decode")) {
    std::cerr << "operator_client: only the offline decode (--decode DIR) exists yet; the streaming client is not built\n";
    return 2;
  }
  try {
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
  } catch (const fovea::InputError& e) {
    std::cerr << "operator_client: error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "operator_client: internal error: " << e.what() << "\n";
    return 1;
  }
}
