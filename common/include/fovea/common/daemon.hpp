#pragma once
// What both daemons' main() share: logging set-up and the mapping of errors to exit statuses.
#include <functional>
#include <string>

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

}  // namespace fovea
