#include "fovea/common/daemon.hpp"

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <iostream>
#include <system_error>

#include "fovea/common/error.hpp"

namespace po = boost::program_options;

namespace fovea {

bool is_log_level(const std::string& level) {
  for (const char* l : {"trace", "debug", "info", "warn", "error", "critical", "off"})
    if (level == l) return true;
  return false;
}

void setup_logging(const std::string& level, const std::string& file, const std::string& where) {
  if (!is_log_level(level)) throw_input_error(where, "log level '" + level + "' is not one of " + kLogLevels);
  std::vector<spdlog::sink_ptr> sinks{std::make_shared<spdlog::sinks::stderr_color_sink_mt>()};
  if (!file.empty()) sinks.push_back(std::make_shared<spdlog::sinks::basic_file_sink_mt>(file));
  auto logger = std::make_shared<spdlog::logger>("fovea", sinks.begin(), sinks.end());
  spdlog::set_default_logger(logger);
  spdlog::set_level(spdlog::level::from_str(level));
}

int run_guarded(const std::string& program, const std::function<int()>& body) {
  try {
    return body();
  } catch (const InputError& e) {
    std::cerr << program << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::system_error& e) {  // e.g. a port in use
    std::cerr << program << ": error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << program << ": internal error: " << e.what() << "\n";
    return 1;
  }
}

DaemonCommandLine::DaemonCommandLine(std::string program, std::string usage, std::string version_line)
    : program_(std::move(program)), usage_(std::move(usage)), version_line_(std::move(version_line)),
      desc_(program_ + " options") {
  // clang-format off
  desc_.add_options()
    ("help,h", "show this help")
    ("version", "print the version and git commit")
    ("config", po::value<std::string>(), "config YAML (default: none, built-in defaults)")
    ("set", po::value<std::vector<std::string>>()->composing(), "override a config key: key.path=value (repeatable)");
  // clang-format on
}

void DaemonCommandLine::add_info_flag(const char* name, const char* help, std::function<void()> print) {
  desc_.add_options()(name, help);
  info_flags_.emplace_back(name, std::move(print));
}

std::optional<int> DaemonCommandLine::parse(int argc, char** argv) {
  desc_.add_options()("log-level", po::value<std::string>()->default_value("info"), "trace|debug|info|warn|error|off");
  try {
    po::store(po::parse_command_line(argc, argv, desc_), vm_);
    po::notify(vm_);
  } catch (const po::error& e) {
    std::cerr << program_ << ": " << e.what() << "\n";
    return 2;
  }
  if (vm_.count("help")) {
    std::cout << usage_ << "\n" << desc_ << "\n";
    return 0;
  }
  if (vm_.count("version")) {
    std::cout << version_line_ << "\n";
    return 0;
  }
  for (const auto& [name, print] : info_flags_)
    if (vm_.count(name)) {
      print();
      return 0;
    }
  const std::string level = vm_["log-level"].as<std::string>();
  if (!is_log_level(level)) {
    std::cerr << program_ << ": error: --log-level: '" << level << "' is not one of " << kLogLevels << "\n";
    return 2;
  }
  spdlog::set_level(spdlog::level::from_str(level));
  return std::nullopt;
}

std::string DaemonCommandLine::config_path() const { return has("config") ? vm_["config"].as<std::string>() : ""; }

std::vector<std::string> DaemonCommandLine::overrides() const {
  return has("set") ? vm_["set"].as<std::vector<std::string>>() : std::vector<std::string>{};
}

void DaemonCommandLine::start_logging(std::string& config_level, const std::string& config_file,
                                      const std::vector<std::string>& describe, bool one_shot) const {
  const bool from_command_line = !vm_["log-level"].defaulted();
  if (from_command_line) config_level = vm_["log-level"].as<std::string>();
  setup_logging(config_level, config_file, from_command_line ? "--log-level" : "logging.level");
  const std::string config = config_path();
  const auto level = one_shot ? spdlog::level::debug : spdlog::level::info;
  spdlog::log(level, "{} starting{}", program_, config.empty() ? " (no config file)" : " with " + config);
  for (const auto& line : describe) spdlog::log(level, "  {}", line);
}

}  // namespace fovea
