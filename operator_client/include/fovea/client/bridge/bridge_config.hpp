#pragma once
// `foxglove:` section of client.yaml (kept light: config.hpp includes it).
#include <array>
#include <string>

namespace fovea::client::bridge {

struct BridgeConfig {
  unsigned port = 0;                   ///< Foxglove WebSocket port (foxglove.websocket.v1); 0 = off
  std::string address = "127.0.0.1";   ///< listen address; loopback unless asked (no authentication)
  unsigned web_port = 0;               ///< HTTP port of the live web view; 0 = off (needs port)
  std::string web_root;                ///< the page's files; "" = find_web_root() (installed, else build/source tree)
  unsigned max_clients = 16;           ///< WebSocket and HTTP connections beyond this are refused
  double write_timeout_s = 30;         ///< a client that reads nothing for this long is dropped
  // The web view's first camera (map frame O, metres): the viewer's (viewer.eye_m, target_m, up).
  std::array<double, 3> view_eye_m{0, 0, 0}, view_target_m{0, 0, 1}, view_up{0, -1, 0};
};

}  // namespace fovea::client::bridge
