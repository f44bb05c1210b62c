#pragma once
// `handoff:` section of client.yaml (kept light: config.hpp includes it).
#include <string>

namespace fovea::client::handoff {

struct HandoffConfig {
  std::string name;                ///< shm segment name (shm_open("/" + name)); empty = handoff off
  unsigned texture_width = 1024;   ///< texels per row
  unsigned max_points = 524288;    ///< capacity; texture height = ceil(max_points / texture_width)
  float min_splat_size_cm = 0.5f;  ///< splat size of unsampled regions (fovea, FREF), cm
};

/// "shm:NAME" → NAME. Throws InputError naming `where` for another scheme or a bad name (1–200 of
/// [A-Za-z0-9._-]).
std::string parse_handoff_target(const std::string& spec, const std::string& where);

}  // namespace fovea::client::handoff
