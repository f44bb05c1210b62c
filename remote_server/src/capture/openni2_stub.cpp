// Stands in for openni2_source.cpp in builds without libopenni2: the source exists but cannot be
// opened, and says why.
#include "fovea/server/capture/openni2.hpp"

namespace fovea::server::capture {

bool openni2_built() { return false; }

struct OpenNI2Source::Impl {};

OpenNI2Source::OpenNI2Source(const OpenNI2Options& options) {
  throw_input_error(options.uri.empty() ? std::string("openni2") : options.uri,
                    "this build has no OpenNI2 support (install libopenni2-dev and reconfigure)");
}
OpenNI2Source::~OpenNI2Source() = default;
bool OpenNI2Source::read(Frame&) { return false; }
void OpenNI2Source::rewind() {}
SourceInfo OpenNI2Source::info() const { return {}; }

}  // namespace fovea::server::capture
