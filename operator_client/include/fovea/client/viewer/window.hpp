#pragma once
// The desktop viewer window (GLFW + OpenGL 3.3 core). Mouse as gaze: the ray from the virtual
// camera through the pointer is sent to the server as the operator's gaze. Keys:
//   0 1 2 3 4   profile F0, F1, F2, F3, FREF          R  colour by region
//   B  robot on/off    G  gaze marker on/off    H  camera home    P  screenshot PNG (working dir)
//   right-drag  orbit the camera about its target     wheel  dolly     Esc / Q  quit
// GLFW headers stay in window.cpp.
#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "fovea/client/viewer/camera.hpp"
#include "fovea/client/viewer/frame_store.hpp"
#include "fovea/client/viewer/viewer_config.hpp"

namespace fovea::client::viewer {

struct WindowResult {
  ViewCamera camera;  ///< the camera when the window closed (for the exit snapshot)
  bool color_regions = false;
  std::uint64_t frames_drawn = 0;
  bool closed_by_user = false;  ///< window closed, Esc or Q (rather than `done`)
};

/// Runs the window on the calling thread (GLFW wants the main thread) until the user closes it or
/// `done` turns true. Frames come from `store`; `gaze` (may be null when another gaze source is
/// in use) receives the pointer's gaze; `request_profile` is called for the profile keys: key k
/// requests the k-th of `profiles()`, the server's profiles (its Welcome; empty before it).
/// Throws std::runtime_error when no window or OpenGL 3.3 context can be opened (no display).
WindowResult run_window(const ViewerConfig& cfg, FrameStore& store, ViewerGaze* gaze,
                        const std::function<void(const std::string&)>& request_profile,
                        const std::function<std::vector<std::string>()>& profiles, const std::atomic<bool>& done);

/// The key help line shown at the bottom of the window, for the server's profiles.
std::string key_help(const std::vector<std::string>& profiles);

}  // namespace fovea::client::viewer
