#pragma once
// What both daemons' main() share: the command line every daemon has (--help, --version, --config,
// --set, --log-level and the info flags that print and exit), logging set-up and the mapping of
// errors to exit statuses. A daemon's main adds its own options, calls parse() and dispatches.
#include <boost/program_options.hpp>

#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace fovea {

/// The log levels both daemons accept (spdlog's names).
inline constexpr const char* kLogLevels = "trace, debug, info, warn, error, critical, off";
bool is_log_level(const std::string& level);

/// spdlog to stderr (and to `file` when not empty) at `level` (trace … off). Throws InputError
/// naming `where` for an unknown level (spdlog would silently turn it into "off").
void setup_logging(const std::string& level, const std::string& file, const std::string& where = "logging.level");

/// Runs `body` and turns what escapes it into one line on stderr prefixed with `program`: bad input
/// (InputError, a port already taken) exits 2, anything else 1. Returns body's status otherwise.
int run_guarded(const std::string& program, const std::function<int()>& body);

/// A daemon's command line: the common options first, the daemon's own after, --log-level last.
class DaemonCommandLine {
 public:
  /// `usage`: the lines --help prints before the options; `version_line`: what --version prints.
  DaemonCommandLine(std::string program, std::string usage, std::string version_line);

  /// The daemon's own options.
  boost::program_options::options_description_easy_init options() { return desc_.add_options(); }
  /// A flag that prints `print()` to stdout and exits 0 (like --help).
  void add_info_flag(const char* name, const char* help, std::function<void()> print);

  /// Parses argv. Returns the exit status when main should return at once: 0 after --help,
  /// --version or an info flag, 2 for a bad option or --log-level. Sets spdlog's level from
  /// --log-level otherwise (until start_logging()).
  std::optional<int> parse(int argc, char** argv);

  const boost::program_options::variables_map& vm() const { return vm_; }
  bool has(const char* option) const { return vm_.count(option) > 0; }
  const std::string& program() const { return program_; }
  /// --config, or "" (built-in defaults).
  std::string config_path() const;
  /// The --set assignments in command-line order.
  std::vector<std::string> overrides() const;

  /// The config's logging, --log-level given on the command line winning over `config_level`;
  /// then "<program> starting with <config>" and `describe` (every effective setting) in the log,
  /// at info level (`one_shot`: at debug, for a mode whose output is its result and one error line).
  void start_logging(std::string& config_level, const std::string& config_file,
                     const std::vector<std::string>& describe, bool one_shot = false) const;

  /// run_guarded under this program's name.
  int guarded(const std::function<int()>& body) const { return run_guarded(program_, body); }

 private:
  std::string program_, usage_, version_line_;
  boost::program_options::options_description desc_;
  std::vector<std::pair<std::string, std::function<void()>>> info_flags_;
  boost::program_options::variables_map vm_;
};

}  // namespace fovea
