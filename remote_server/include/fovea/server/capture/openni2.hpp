#pragma once
// Live capture from an OpenNI2 device (PrimeSense/Kinect-class sensors through Debian's
// libopenni2), or playback of an .oni recording. Built when libopenni2-dev is present; otherwise
// the constructor throws InputError saying so.
#include <memory>
#include <string>

#include "fovea/server/capture/frame.hpp"

namespace fovea::server::capture {

/// True when this build has OpenNI2 support.
bool openni2_built();

struct OpenNI2Options {
  std::string uri;                ///< "" = first device; a path ending in .oni plays a recording
  int width = 640, height = 480;  ///< requested mode of both streams
  double rate_hz = 30.0;          ///< requested frame rate
  bool loop = false;              ///< .oni playback: repeat at the end
  bool realtime = true;           ///< .oni playback: at the recorded pace (false: as fast as possible)
  Intrinsics intrinsics;          ///< used when intrinsics_given (else from the device's field of view)
  bool intrinsics_given = false;
  int timeout_ms = 2000;  ///< a device that sends nothing this long is lost (InputError)
};

/// Depth registered to colour where the device supports it, colour/depth synchronized, depth in
/// millimetres → metres, timestamps from the device (µs → ns). Frames have no ground truth.
/// Not thread-safe.
class OpenNI2Source final : public FrameSource {
 public:
  /// Opens the device or file; throws InputError naming the URI when it cannot (no device, no
  /// such file, unsupported mode) or when OpenNI2 support was not built.
  explicit OpenNI2Source(const OpenNI2Options& options);
  ~OpenNI2Source() override;
  bool read(Frame& out) override;
  void rewind() override;  ///< recordings only; a live device throws InputError
  SourceInfo info() const override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fovea::server::capture
