// The table of gaze sources: the one place a new gaze source is added (a spec prefix, whether it
// needs the server's scene box, how to make it). See fovea/client/gaze/gaze_source.hpp.
#include <array>
#include <exception>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/common/error.hpp"

namespace fovea::client {

namespace {

struct GazeKind {
  const char* prefix;  ///< the spec is `prefix` alone, or `prefix` + ARG when it ends with ':'
  const char* usage;   ///< for the error listing the sources
  bool needs_scene;    ///< made once the server's welcome tells the scene box
  std::unique_ptr<GazeSource> (*make)(const std::string& arg, const ScriptedGazeConfig& scripted, const std::string& where);
};

unsigned short udp_port(const std::string& arg, const std::string& where) {
  int port = 0;
  try {
    std::size_t used = 0;
    port = std::stoi(arg, &used);
    if (used != arg.size()) port = 0;
  } catch (const std::exception&) {
  }
  if (port < 1 || port > 65535) throw_input_error(where, "bad UDP port in 'udp:" + arg + "' (1-65535)");
  return static_cast<unsigned short>(port);
}

constexpr std::array<GazeKind, 3> kGazeKinds{{
    {"scripted", "scripted", true, [](const std::string&, const ScriptedGazeConfig& s, const std::string&) { return make_scripted_gaze(s); }},
    {"trace:", "trace:FILE", false, [](const std::string& path, const ScriptedGazeConfig&, const std::string&) { return make_trace_gaze(path, true); }},
    {"udp:", "udp:PORT", false,
     [](const std::string& arg, const ScriptedGazeConfig&, const std::string& where) -> std::unique_ptr<GazeSource> {
       const unsigned short port = udp_port(arg, where);
       try {
         return make_udp_gaze(port);
       } catch (const std::exception& e) {  // the port is taken, or not ours to bind
         throw_input_error(where, "cannot listen on udp:" + std::to_string(port) + ": " + e.what());
       }
     }},
}};

const GazeKind& kind_of(const std::string& spec, const std::string& where, std::string& arg) {
  std::string names;
  for (const auto& k : kGazeKinds) {
    const std::string p = k.prefix;
    const bool takes_arg = p.back() == ':';
    if (takes_arg ? spec.rfind(p, 0) == 0 : spec == p) {
      arg = takes_arg ? spec.substr(p.size()) : "";
      return k;
    }
    names += (names.empty() ? "" : ", ") + std::string(k.usage);
  }
  throw_input_error(where, "unknown gaze source '" + spec + "' (" + names + ")");
}

}  // namespace

std::unique_ptr<GazeSource> make_gaze_source(const std::string& spec, const ScriptedGazeConfig& scripted, const std::string& where) {
  std::string arg;
  const GazeKind& k = kind_of(spec, where, arg);
  try {
    return k.make(arg, scripted, where);
  } catch (const InputError& e) {  // "<file>:<line>: ..." of a trace: say which option named the file
    if (std::string(e.what()).rfind(where, 0) == 0) throw;
    throw_input_error(where, e.what());
  }
}

bool gaze_needs_scene(const std::string& spec, const std::string& where) {
  std::string arg;
  return kind_of(spec, where, arg).needs_scene;
}

}  // namespace fovea::client
