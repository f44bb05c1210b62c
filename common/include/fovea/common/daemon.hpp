#pragma once
// What both daemons' main() share: logging set-up and the mapping of errors to exit statuses.
#include <functional>
#include <string>

namespace fovea {

/// spdlog to stderr (and to `file` when not empty) at `level` (trace … off).
void setup_logging(const std::string& level, const std::string& file);

/// Runs `body` and turns what escapes it into one line on stderr prefixed with `program`: bad input
/// (InputError, a port already taken) exits 2, anything else 1. Returns body's status otherwise.
int run_guarded(const std::string& program, const std::function<int()>& body);

}  // namespace fovea
