#pragma once
// operator_client configuration (config/client.yaml), parsed in one place. Units are in the names.
#include <cstdint>
#include <string>
#include <vector>

#include "fovea/client/bridge/bridge_config.hpp"
#include "fovea/client/handoff/handoff_config.hpp"
#include "fovea/client/viewer/viewer_config.hpp"
#include "fovea/common/net/tls_config.hpp"

namespace fovea::client {

struct ClientConfig {
  // operator:
  std::string name = "operator";
  std::string server = "127.0.0.1:47800";  ///< HOST:PORT of the control session
  std::string auth_key_file;               ///< pre-shared key; empty = none
  std::string gaze = "scripted";           ///< scripted | trace:FILE | udp:PORT
  unsigned gaze_seed = 1;
  std::string profile;                     ///< requested profile; empty = the server's default
  double duration_s = 0;                   ///< 0 = until SIGINT/SIGTERM
  std::uint64_t max_frames = 0;            ///< exit cleanly after this many frames; 0 = no limit
  // stream:
  double sync_deadline_ms = 50;            ///< a frame waits at most this long for late regions
  unsigned decode_threads = 2;
  std::uint32_t max_message_bytes = 64u << 20;
  double connect_timeout_s = 3;
  double reconnect_initial_s = 0.25;       ///< backoff doubles up to reconnect_max_s
  double reconnect_max_s = 0.5;            ///< kept short: frames resume within a second of a server restart
  double clock_ping_interval_s = 1;
  bool dispersion_feedback = true;         ///< rate feedback carries the frames' arrival rate (docs/RATE.md)
  bool capacity_probe = true;              ///< attach a probe stream and time the server's padding trains (docs/RATE.md)
  // teleop:
  std::string controller;                  ///< "" = no robot control | trace:FILE | udp:PORT
  std::string teleop_targets;              ///< CSV of task targets to score (scripted runs)
  double command_rate_hz = 100;
  double motion_scale = 1;                 ///< tool translation per controller translation
  // output:
  std::string stats_out;                   ///< JSON lines, one per interval, the last one the summary
  double stats_interval_s = 1;
  double progress_interval_s = 5;  ///< the progress line at info level; 0 = none
  std::string dump_pcd_dir;                ///< write every dump_every-th released frame as PCD here
  unsigned dump_every = 30;
  std::string dump_format = "pcd";         ///< pcd (XYZRGB) | ply (XYZRGB + region index)
  // tls: TLS 1.3 with mutual authentication on every socket when the three files are set
  ::fovea::net::TlsConfig tls;
  // handoff: (shm segment for a game engine; name empty = off)
  handoff::HandoffConfig handoff;
  // viewer: (desktop window, snapshots)
  viewer::ViewerConfig viewer;
  // foxglove: (Foxglove WebSocket bridge and live web view; port 0 = off)
  bridge::BridgeConfig foxglove;
  // logging:
  std::string log_level = "info";
  std::string log_file;
};

/// Reads `path` (may be empty: defaults only), applies `--set key.path=value` overrides, validates.
/// Throws InputError naming the file (or "--set") and the key.
ClientConfig load_client_config(const std::string& path, const std::vector<std::string>& overrides);
std::vector<std::string> describe(const ClientConfig& c);

/// The key table's help: one line per key, "key (unit, range): help".
std::string config_help();

}  // namespace fovea::client
