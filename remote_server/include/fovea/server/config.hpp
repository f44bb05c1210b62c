#pragma once
// remote_server configuration (config/server.yaml), parsed in one place (config.cpp): the key
// table there (key, member, unit, range, help) gives the loader, the `--set` handling and the
// start-up log, the `source:` and `fusion:` sections included (into `source` and `fusion`). Units
// are in the names.
#include <cstdint>
#include <string>
#include <vector>

#include "fovea/common/net/tls_config.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/fusion/surfel_map.hpp"
#include "fovea/server/robot/arbiter.hpp"

namespace fovea::server {

struct ServerConfig {
  // server:
  std::string name = "fovea-remote";
  std::string listen_address = "127.0.0.1";  ///< another address needs auth (key or TLS), or allow_unauthenticated_remote
  bool allow_unauthenticated_remote = false;  ///< listen beyond loopback with no authentication (warned)
  std::uint16_t port = 47800;               ///< control session; region stream k listens on port + 1 + k
  unsigned max_operators = 4;
  unsigned max_regions = 6;                 ///< region streams offered (profiles may use fewer)
  std::string auth_key_file;                ///< pre-shared key; empty = no authentication
  int socket_send_buffer_bytes = 1 << 20;   ///< SO_SNDBUF of every stream (bounds in-kernel lag)
  int notsent_lowat_bytes = 128 << 10;      ///< TCP_NOTSENT_LOWAT: unsent bytes the kernel may hold
  std::string tcp_congestion;               ///< TCP_CONGESTION of every stream; "" = the system's default
  double handshake_timeout_s = 5.0;
  std::uint32_t max_control_message_bytes = 1 << 16;
  double idle_timeout_s = 10.0;             ///< a control session silent this long is closed (clients ping every 1 s)
  double max_eye_distance_m = 1000.0;       ///< a head position farther than this from the map's box is refused
  // tls: TLS 1.3 with mutual authentication on every socket when the three files are set
  ::fovea::net::TlsConfig tls;
  // map:
  std::string map_path;                     ///< static map (.pcd/.ply, map frame O, metres)
  // pipeline:
  double frame_rate_hz = 30.0;              ///< per operator, upper bound
  std::string profile = "F2";               ///< default profile of a new operator
  std::string profiles_dir;                 ///< empty: find_profiles_dir() when serving
  std::string codec;                        ///< "NAME[:k=v,...]" for every region; empty = profile's
  /// "exact" (partition + voxel centroids over the whole map, the paper's method) or "lod" (selection
  /// by cone from the multi-resolution map, lod_map.hpp; built at load for a static map; the live map
  /// streams exact).
  std::string sampling = "exact";
  unsigned encode_threads = 2;
  /// MB of encoded map nodes shared by every operator's frames (lod, unsampled regions: FramePipeline's
  /// parts, docs/LOD.md "Parts"); 0: off, every region encoded whole.
  unsigned part_cache_mb = 0;
  /// The smallest map node sent as a part (LodSelectConfig::part_min_points).
  unsigned part_min_points = 1024;
  float gaze_hit_radius_m = 0.005f;         ///< disc radius of static-map points for the gaze ray cast
  double stats_interval_s = 1.0;
  double progress_interval_s = 5.0;         ///< the progress line at info level; 0 = none
  // stream: (rate control, docs/RATE.md)
  std::string rate_control = "off";         ///< auto: per-operator quality levels and region reuse; off: level 0, every region every frame
  double max_rate_MBps = 125.0;             ///< per operator, hard cap (auto only)
  bool pacing_backlog = false;              ///< a backlog with the RTT at its minimum is the sender's pacing, not congestion (docs/RATE.md)
  bool rate_probe = false;                  ///< step the level up one at a time while the path is quiet (docs/RATE.md)
  bool capacity_probe = true;               ///< measure the path with padding trains on the operator's probe stream (docs/RATE.md)
  // robot:
  bool robot_enabled = true;                ///< drive the simulated Panda (the only driver yet)
  robot::ArbiterConfig robot;               ///< watchdog, command age, state rate, velocity clamp
  // logging:
  std::string log_level = "info";
  std::string log_file;                     ///< also log here when set
  // source:, fusion: (the live map, when map.path is empty)
  capture::SourceConfig source;
  fusion::FusionConfig fusion;
};

/// Reads `path` (may be empty: defaults only), applies `--set key.path=value` overrides, validates.
/// Relative paths in the file are resolved against the file's directory. Throws InputError naming
/// the file (or "--set") and the key.
ServerConfig load_server_config(const std::string& path, const std::vector<std::string>& overrides);

/// The profiles directory when pipeline.profiles_dir is not set: `profiles/` next to the config
/// file (when there is one), else the installed <confdir>/profiles (/etc/fovea for the prefixes /usr
/// and /usr/local, <prefix>/etc/fovea otherwise, also relative to the binary's prefix), else the
/// source tree's config/profiles above the binary. Throws InputError "pipeline.profiles_dir: ..."
/// listing every place it looked when none exists.
std::string find_profiles_dir(const std::string& config_path);

/// The key table's help: one line per key, "key (unit, range): help".
std::string config_help();

/// 127.x.y.z, ::1 or localhost: only this machine can connect.
bool is_loopback_address(const std::string& address);

/// One line on who may connect: authenticated, loopback only, or open to the network (warned at start).
std::string security_summary(const ServerConfig& c);

/// Every effective setting as "key: value" lines, for the start-up log.
std::vector<std::string> describe(const ServerConfig& c);
/// The settings `--once` uses (map.path, pipeline.codec/sampling/encode_threads/part_cache_mb/
/// part_min_points/gaze_hit_radius_m, logging.*), the same lines.
std::vector<std::string> describe_once(const ServerConfig& c);

}  // namespace fovea::server
