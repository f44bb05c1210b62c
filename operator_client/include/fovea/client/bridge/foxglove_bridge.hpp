#pragma once
// The Foxglove WebSocket bridge of the operator client: serves the Foxglove WebSocket protocol
// (foxglove.websocket.v1, channels of foxglove_messages.hpp) on BridgeConfig::port and the live web
// view (HTTP, the files under web_root) on web_port, on a thread of its own. The client's network
// thread hands it each released frame and statistics line (publish_*): they go into one slot that
// the bridge thread takes (latest wins), and from there into one slot per subscriber and channel
// (latest wins again: a slow browser skips frames, it never queues them or holds up the client).
// Memory is bounded by max_clients × channels × one message. Boost.Beast stays in the .cpp.
#include <cstdint>
#include <memory>
#include <string>

#include "fovea/client/bridge/bridge_config.hpp"

namespace fovea::client {
struct FrameOut;
}

namespace fovea::client::bridge {

struct BridgeCounters {
  std::uint64_t frames_in = 0;          ///< frames handed to the bridge
  std::uint64_t frames_encoded = 0;     ///< frames the bridge thread encoded (the rest were superseded)
  std::uint64_t messages_sent = 0;      ///< WebSocket messages written to clients (all channels)
  std::uint64_t bytes_sent = 0;         ///< their payload bytes
  std::uint64_t messages_replaced = 0;  ///< dropped from a subscriber's slot by a newer message
  std::uint64_t bad_input = 0;          ///< client messages refused (garbage, unknown ops/channels)
  std::uint64_t clients = 0;            ///< WebSocket clients accepted so far
  double encode_ms_mean = 0;            ///< cloud encoding per frame (foxglove.PointCloud JSON)
  double cloud_bytes_mean = 0;          ///< its size
};

class FoxgloveBridge {
 public:
  /// Binds the ports (cfg.port must be set) and starts the bridge thread. Throws InputError naming
  /// foxglove.port / foxglove.web_port when a port cannot be bound, foxglove.web_root when the page
  /// is missing.
  explicit FoxgloveBridge(BridgeConfig cfg);
  ~FoxgloveBridge();  ///< stops the thread, closes every connection
  FoxgloveBridge(const FoxgloveBridge&) = delete;
  FoxgloveBridge& operator=(const FoxgloveBridge&) = delete;

  /// Bound ports (useful with port 0 in tests... of the configured ones).
  std::uint16_t port() const;
  std::uint16_t web_port() const;

  /// Any thread; returns at once (copies shared pointers, no points).
  void publish(const FrameOut& frame);
  /// Any thread: one statistics line (a JSON object, as written to --stats-out).
  void publish_stats(const std::string& json_line);

  /// Thread-safe snapshot.
  BridgeCounters counters() const;

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

/// Where a web view file is under `root`: beside the page (the installed and build trees); three.js's
/// modules, when not there, where npm put them (node_modules/three/build: the source tree).
std::string web_file(const std::string& root, const std::string& name);
/// True when every file of the web view (index.html, app.js, three.module.js, three.core.js) is under `root`.
bool holds_web_view(const std::string& root);
/// The web root when foxglove.web_root is empty: the first that holds the web view of
/// <bin>/../share/fovea/web (installed with this binary: /usr/share/fovea/web for the .deb),
/// <bin>/../web (the build tree's copy), <bin>/../../operator_client/web (the source tree), and the
/// configured install location (<prefix>/share/fovea/web). Throws InputError "foxglove.web_root: no
/// web view found; looked in ..." naming each.
std::string find_web_root();

}  // namespace fovea::client::bridge
