#pragma once
// Profile YAML (config/profiles/*.yaml): the one place that parses it.
#include <string>

#include "fovea/common/foveation.hpp"

namespace fovea {

/// Reads and validates a profile file. Throws InputError "<path>: <problem>" for a missing or
/// unreadable file, bad YAML, an unknown key, a wrong type or a value out of range.
Profile load_profile(const std::string& path);

/// Same, from YAML text; `where` names the source in error messages.
Profile parse_profile(const std::string& yaml_text, const std::string& where);

/// Parses "NAME[:key=value,...]" (the --codec override). Throws InputError naming `where`.
CodecSpec parse_codec_spec(const std::string& text, const std::string& where);

}  // namespace fovea
