#pragma once
// The project version and git commit every tool prints for --version. The values come from the
// header generated at build time (cmake/FoveaVersion.cmake); only macros, so that the handoff
// reader (no Fovea library) can use it too.
#include "fovea/common/version_generated.hpp"

/// "NAME VERSION (git COMMIT)", e.g. "remote_server 0.1.0 (git 88bfa38c1d2e)".
#define FOVEA_VERSION_LINE(name) name " " FOVEA_VERSION " (git " FOVEA_GIT_COMMIT ")"
