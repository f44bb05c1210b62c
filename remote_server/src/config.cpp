// remote_server's config: the key table (each key once: member, unit, range, help) and what is
// checked across keys. load_server_config(), describe() and config_help() all come from the table;
// a new key is one add() below (source.* keys: capture/source_config.cpp). The fusion: keys are
// tabled here too, so that the fusion code (an algorithm library) reads no files.
#include "fovea/server/config.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include <spdlog/spdlog.h>

#include "fovea/common/config_table.hpp"
#include "fovea/common/daemon.hpp"
#include "fovea/common/install_paths.hpp"
#include "fovea/common/yaml_config.hpp"

#ifndef FOVEA_INSTALL_PREFIX
#define FOVEA_INSTALL_PREFIX "/usr/local"
#endif

namespace fovea::server {

namespace fs = std::filesystem;

namespace {

std::string resolve(const std::string& p, const fs::path& base) {
  if (p.empty() || fs::path(p).is_absolute()) return p;
  return (base / p).lexically_normal().string();
}

std::string or_text(const std::string& v, const char* empty) { return v.empty() ? std::string(empty) : v; }
std::string yes_no(const bool& b) { return b ? "true" : "false"; }
std::string number(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

// ---- fusion: (the live map, when map.path is empty) -------------------------------------------

using FusionTable = ConfigTable<fusion::FusionConfig>;
#define FOVEA_FUSION(m) [](fusion::FusionConfig & c) -> auto& { return c.m; }

/// An angle between normals: 0 < v < 90.
KeyRange<double> acute_deg() { return {"(0, 90)", [](const double& v) { return v > 0 && v < 90; }}; }

const FusionTable& fusion_table() {
  static const FusionTable t = [] {
    FusionTable t;
    t.add<std::string>("fusion.track", FOVEA_FUSION(track), "", one_of({"gt", "icp"}),
                       "camera pose: gt (the source's ground truth) | icp (frame-to-model tracking)");
    t.add<std::string>("fusion.on_loss", FOVEA_FUSION(on_loss), "", one_of({"relocalize", "reset"}),
                       "icp tracking lost: relocalize (do not fuse, retry from the last good pose) | reset (a new map)");
    t.add<std::size_t>("fusion.max_surfels", FOVEA_FUSION(max_surfels), "surfels", in_range<std::size_t>(1, 100'000'000),
                       "memory cap; the least recently updated surfels are evicted first");
    t.add<int>("fusion.threads", FOVEA_FUSION(threads), "threads", in_range(1, 64), "per-pixel worker threads");
    t.add<double>("fusion.min_depth_m", FOVEA_FUSION(min_depth_m), "m", at_least(0.0), "nearer measurements are ignored");
    // After min_depth_m (rows are read in table order), so the pair is checked whichever is set.
    t.custom("fusion.max_depth_m", "m", "> min_depth_m", "farther measurements are ignored",
             [](YamlSection& s, const std::string& leaf, fusion::FusionConfig& c) {
               s.get(leaf, c.max_depth_m);
               if (!(c.max_depth_m > c.min_depth_m))
                 s.fail(leaf, "must be > fusion.min_depth_m (" + number(c.min_depth_m) + ")");
             },
             [](const fusion::FusionConfig& c) { return number(c.max_depth_m); });
    t.add<double>("fusion.association_distance_m", FOVEA_FUSION(association_distance_m), "m", above(0.0),
                  "association gate along the normal, times (1 + z²)");
    t.add<double>("fusion.association_normal_deg", FOVEA_FUSION(association_normal_deg), "deg", acute_deg(),
                  "association gate between normals");
    t.add<int>("fusion.normal_radius_px", FOVEA_FUSION(normal_radius_px), "px", in_range(1, 8),
               "normals from the neighbours this many frame pixels away");
    t.add<double>("fusion.max_radius_m", FOVEA_FUSION(max_radius_m), "m", above(0.0), "surfel radius cap (grazing measurements)");
    t.add<double>("fusion.confidence_threshold", FOVEA_FUSION(confidence_threshold), "", above(0.0),
                  "stable surfels (streamed, ray cast, exported) have at least this weight");
    t.add<double>("fusion.unstable_window_s", FOVEA_FUSION(unstable_window_s), "s", above(0.0),
                  "unstable surfels not updated for this long are removed");
    t.add<double>("fusion.merge_distance_factor", FOVEA_FUSION(merge_distance_factor), "", above(0.0),
                  "merge neighbours closer than this times the smaller radius");
    t.add<double>("fusion.merge_normal_deg", FOVEA_FUSION(merge_normal_deg), "deg", acute_deg(), "merge gate between normals");
    t.add<double>("fusion.free_space_margin_m", FOVEA_FUSION(free_space_margin_m), "m", above(0.0),
                  "seen through by more than this times (1 + z): a free-space violation");
    t.add<double>("fusion.free_space_penalty", FOVEA_FUSION(free_space_penalty), "", above(0.0),
                  "confidence a stable surfel loses per violation");
    t.add<double>("fusion.depth_edge_jump_m", FOVEA_FUSION(depth_edge_jump_m), "m", above(0.0),
                  "no normal across a depth step larger than this times (1 + z)");
    t.add<int>("fusion.scale", FOVEA_FUSION(scale), "", in_range(1, 4), "measurement maps at 1/scale of the frame resolution");
    t.add<int>("fusion.index_supersample", FOVEA_FUSION(index_supersample), "cells", in_range(1, 8),
               "index-map cells per measurement pixel along each axis");
    // The gaze ray caster now follows every fused frame (LiveRaycaster); a wrong type is still an error.
    t.obsolete("fusion.raycaster_rate_hz", [](YamlSection& s, const std::string& leaf, fusion::FusionConfig&) {
      const YAML::Node given = s.raw(leaf);
      if (!given || given.IsNull()) return;  // absent (an absent fusion: section reads as null)
      double ignored = 0;
      s.get(leaf, ignored);
      spdlog::warn("{}: key 'fusion.raycaster_rate_hz' is obsolete and ignored (the gaze ray caster follows every fused frame)",
                   s.where());
    });
    return t;
  }();
  return t;
}
#undef FOVEA_FUSION

// ---- the server's table ------------------------------------------------------------------------

using Table = ConfigTable<ServerConfig>;
#define FOVEA_MEMBER(m) [](ServerConfig & c) -> auto& { return c.m; }

const Table& table() {
  static const Table t = [] {
    Table t;
    // server:
    t.add<std::string>("server.name", FOVEA_MEMBER(name), "", any_value<std::string>(), "name sent to operators in the welcome");
    t.add<std::string>("server.listen_address", FOVEA_MEMBER(listen_address), "", any_value<std::string>(),
                       "IPv4/IPv6 address to listen on; beyond loopback needs tls.*, auth_key_file or allow_unauthenticated_remote");
    t.add<std::uint16_t>("server.port", FOVEA_MEMBER(port), "", in_range<std::uint16_t>(1, 65535 - 17),
                         "control port; region stream k listens on port + 1 + k");
    t.add<unsigned>("server.max_operators", FOVEA_MEMBER(max_operators), "", in_range(1u, 64u), "operators served at once");
    t.add<unsigned>("server.max_regions", FOVEA_MEMBER(max_regions), "", in_range(1u, 16u), "region streams offered");
    t.add<std::string>("server.auth_key_file", FOVEA_MEMBER(auth_key_file), "path", any_value<std::string>(),
                       "pre-shared key file; empty = no authentication",
                       [](const std::string& v) { return or_text(v, "(none: authentication off)"); });
    t.add<bool>("server.allow_unauthenticated_remote", FOVEA_MEMBER(allow_unauthenticated_remote), "", any_value<bool>(),
                "listen beyond loopback with no authentication (warned)", yes_no);
    t.add<int>("server.socket_send_buffer_bytes", FOVEA_MEMBER(socket_send_buffer_bytes), "bytes", at_least(4096),
               "SO_SNDBUF of every stream (bounds in-kernel lag)");
    t.add<int>("server.notsent_lowat_bytes", FOVEA_MEMBER(notsent_lowat_bytes), "bytes", at_least(1024),
               "TCP_NOTSENT_LOWAT: unsent bytes the kernel may hold");
    t.add<std::string>("server.tcp_congestion", FOVEA_MEMBER(tcp_congestion), "", any_value<std::string>(),
                       "TCP congestion control of every stream (e.g. reno); empty = the system's default",
                       [](const std::string& v) { return or_text(v, "(the system's default)"); });
    t.add<double>("server.handshake_timeout_s", FOVEA_MEMBER(handshake_timeout_s), "s", above(0.0),
                  "hello and stream hello must arrive within this");
    t.add<std::uint32_t>("server.max_control_message_bytes", FOVEA_MEMBER(max_control_message_bytes), "bytes",
                         at_least<std::uint32_t>(1024), "largest control message accepted");
    t.add<double>("server.idle_timeout_s", FOVEA_MEMBER(idle_timeout_s), "s", above_to(0.0, 3600.0),
                  "a control session silent this long is closed");
    t.add<double>("server.max_eye_distance_m", FOVEA_MEMBER(max_eye_distance_m), "m", above_to(0.0, 1e6),
                  "a head position farther than this from the map's box is refused");
    // tls:
    t.add<std::string>("tls.ca_file", FOVEA_MEMBER(tls.ca_file), "path", any_value<std::string>(),
                       "site CA (PEM) that signs the operators' certificates; tls.* set = TLS 1.3 on every socket",
                       [](const std::string& v) { return or_text(v, "(none: TLS off)"); });
    t.add<std::string>("tls.cert_file", FOVEA_MEMBER(tls.cert_file), "path", any_value<std::string>(),
                       "the server's certificate (PEM)", [](const std::string& v) { return or_text(v, "(none)"); });
    t.add<std::string>("tls.key_file", FOVEA_MEMBER(tls.key_file), "path", any_value<std::string>(),
                       "its private key (PEM, mode 600)", [](const std::string& v) { return or_text(v, "(none)"); });
    t.add<std::vector<std::string>>("tls.allowed_operators", FOVEA_MEMBER(tls.allowed_operators), "names",
                                    any_value<std::vector<std::string>>(),
                                    "operator certificates accepted, by CN or DNS SAN; [\"*\"] = any the CA signed",
                                    [](const std::vector<std::string>& v) {
                                      std::string s;
                                      for (const auto& n : v) s += (s.empty() ? "" : ", ") + n;
                                      return "[" + s + "]";
                                    });
    // map:
    t.add<std::string>("map.path", FOVEA_MEMBER(map_path), "path", any_value<std::string>(),
                       "static map (.pcd/.ply); empty = the live map fused from source:",
                       [](const std::string& v) { return or_text(v, "(none: live map from source:)"); });
    // pipeline:
    t.add<double>("pipeline.frame_rate_hz", FOVEA_MEMBER(frame_rate_hz), "Hz", above_to(0.0, 1000.0),
                  "frames per operator, upper bound");
    t.add<std::string>("pipeline.profile", FOVEA_MEMBER(profile), "", any_value<std::string>(),
                       "default profile of a new operator");
    t.add<std::string>("pipeline.profiles_dir", FOVEA_MEMBER(profiles_dir), "path", any_value<std::string>(),
                       "profiles directory; empty = next to the config file, installed, or the source tree's");
    t.add<std::string>("pipeline.codec", FOVEA_MEMBER(codec), "", any_value<std::string>(),
                       "NAME[:k=v,...] for every region; empty = each profile's",
                       [](const std::string& v) { return or_text(v, "(profile's)"); });
    t.add<std::string>("pipeline.sampling", FOVEA_MEMBER(sampling), "", one_of({"exact", "lod"}),
                       "exact: partition + voxel centroids over the map; lod: selection by cone from the multi-resolution map (static and live maps)");
    t.add<unsigned>("pipeline.encode_threads", FOVEA_MEMBER(encode_threads), "threads", in_range(1u, 64u),
                    "the encoder pool shared by every operator's regions");
    t.add<unsigned>("pipeline.part_cache_mb", FOVEA_MEMBER(part_cache_mb), "MB", in_range(0u, 65536u),
                    "lod: encoded map nodes of the unsampled regions kept for every operator's frames (docs/LOD.md \"Parts\"); 0 = off");
    t.add<unsigned>("pipeline.part_min_points", FOVEA_MEMBER(part_min_points), "points", in_range(1u, 1u << 24),
                    "lod, with part_cache_mb: the smallest map node taken whole into an unsampled region that is sent as a cached part");
    t.add<float>("pipeline.gaze_hit_radius_m", FOVEA_MEMBER(gaze_hit_radius_m), "m", above(0.0f),
                 "disc radius of static-map points for the gaze ray cast");
    t.add<double>("pipeline.stats_interval_s", FOVEA_MEMBER(stats_interval_s), "s", above(0.0),
                  "statistics to every operator");
    t.add<double>("pipeline.progress_interval_s", FOVEA_MEMBER(progress_interval_s), "s", at_least(0.0),
                  "progress line at info level; 0 = none");
    // stream:
    t.add<std::string>("stream.rate_control", FOVEA_MEMBER(rate_control), "", one_of({"auto", "off"}),
                       "auto: per-operator quality level and region reuse fitted to the path (docs/RATE.md); off: every region every frame");
    t.add<double>("stream.max_rate_MBps", FOVEA_MEMBER(max_rate_MBps), "MB/s", above_to(0.0, 10000.0),
                  "per operator, never exceeded with rate_control auto (a link known in advance)");
    t.add<bool>("stream.pacing_backlog", FOVEA_MEMBER(pacing_backlog), "", any_value<bool>(),
                "true: unsent bytes while the RTT stays at its minimum are the sender's pacing (BBR), not congestion (docs/RATE.md)",
                yes_no);
    t.add<bool>("stream.rate_probe", FOVEA_MEMBER(rate_probe), "", any_value<bool>(),
                "true: while the path is quiet (RTT at its minimum, whole frames) step the quality up one level at a time (docs/RATE.md)",
                yes_no);
    t.add<bool>("stream.capacity_probe", FOVEA_MEMBER(capacity_probe), "", any_value<bool>(),
                "true: while the path is quiet, time padding trains on the operator's probe stream and jump to the level they show fits (docs/RATE.md)",
                yes_no);
    // robot:
    t.add<bool>("robot.enabled", FOVEA_MEMBER(robot_enabled), "", any_value<bool>(), "drive the simulated Panda",
                [](const bool& b) { return b ? std::string("true (simulated Panda)") : std::string("false"); });
    t.add<double>("robot.state_rate_hz", FOVEA_MEMBER(robot.state_rate_hz), "Hz", any_value<double>(),
                  "robot state publication rate");
    t.add<double>("robot.watchdog_timeout_s", FOVEA_MEMBER(robot.watchdog_timeout_s), "s", any_value<double>(),
                  "stop when the pilot's commands stop this long");
    t.add<double>("robot.max_command_age_s", FOVEA_MEMBER(robot.max_command_age_s), "s", any_value<double>(),
                  "drop commands older than this");
    t.add<double>("robot.max_command_lead_s", FOVEA_MEMBER(robot.max_command_lead_s), "s", any_value<double>(),
                  "drop commands stamped further in the future");
    t.add<double>("robot.velocity_limit_fraction", FOVEA_MEMBER(robot.velocity_limit_fraction), "", any_value<double>(),
                  "clamp commands to this fraction of the joint velocity limits, (0, 1]");
    // source: (tabled with the capture sources)
    t.include(capture::source_table(), FOVEA_MEMBER(source));
    // fusion: (above)
    t.include(fusion_table(), FOVEA_MEMBER(fusion));
    // logging:
    t.add<std::string>("logging.level", FOVEA_MEMBER(log_level), "", one_of({"trace", "debug", "info", "warn", "error", "off"}),
                       "log level");
    t.add<std::string>("logging.file", FOVEA_MEMBER(log_file), "path", any_value<std::string>(), "also log here",
                       [](const std::string& v) { return or_text(v, "(console only)"); });
    return t;
  }();
  return t;
}
#undef FOVEA_MEMBER

}  // namespace

std::string find_profiles_dir(const std::string& config_path) {
  std::vector<fs::path> tried;
  if (!config_path.empty()) tried.push_back(fs::absolute(config_path).parent_path() / "profiles");
  const std::string prefix = FOVEA_INSTALL_PREFIX;
  tried.push_back((prefix == "/usr" || prefix == "/usr/local" ? fs::path("/etc/fovea") : fs::path(prefix) / "etc/fovea") /
                  "profiles");
  const fs::path bin = executable_dir();
  if (!bin.empty()) {
    // Installed under another prefix (cmake --install --prefix P): P/bin/remote_server, P/etc/fovea.
    tried.push_back(bin.parent_path() / "etc/fovea/profiles");
    // The source tree above the build's bin/ (<source>/build/bin/remote_server → <source>/config/profiles).
    tried.push_back(bin.parent_path().parent_path() / "config/profiles");
  }
  const auto is_directory = [](const fs::path& p) {
    std::error_code ec;
    return fs::is_directory(p, ec);
  };
  return first_place_holding(tried, is_directory, "pipeline.profiles_dir", "profiles directory", "set pipeline.profiles_dir");
}

ServerConfig load_server_config(const std::string& path, const std::vector<std::string>& overrides) {
  YAML::Node root = path.empty() ? YAML::Node(YAML::NodeType::Map) : load_yaml_file(path);
  if (root.IsNull()) root = YAML::Node(YAML::NodeType::Map);
  for (const auto& o : overrides) apply_override(root, o, "--set");
  const std::string where = path.empty() ? "--set" : path;
  const fs::path base = path.empty() ? fs::current_path() : fs::absolute(path).parent_path();

  ServerConfig c;
  table().load(root, where, c);
  // Across keys.
  YamlSection server(root["server"], where, "server.");
  {
    in6_addr a6{};
    in_addr a4{};
    if (::inet_pton(AF_INET, c.listen_address.c_str(), &a4) != 1 && ::inet_pton(AF_INET6, c.listen_address.c_str(), &a6) != 1)
      server.fail("listen_address", "'" + c.listen_address + "' is not an IPv4 or IPv6 address");
  }
  if (c.auth_key_file.empty() && !c.tls.enabled() && !c.allow_unauthenticated_remote && !is_loopback_address(c.listen_address))
    server.fail("listen_address", c.listen_address + " is reachable from other machines and server.auth_key_file is empty: "
                "set tls.* (certificates) or a pre-shared key, or server.allow_unauthenticated_remote: true to accept "
                "anyone who reaches the port");
  robot::validate(c.robot, where + ": robot");
  if (!c.tcp_congestion.empty()) {
    // Tried on a socket now, so that a name the kernel refuses is one error at start, not a
    // warning a connection.
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    const bool ok = fd >= 0 && ::setsockopt(fd, IPPROTO_TCP, TCP_CONGESTION, c.tcp_congestion.data(),
                                            static_cast<socklen_t>(c.tcp_congestion.size())) == 0;
    if (fd >= 0) ::close(fd);
    if (!ok)
      server.fail("tcp_congestion", "'" + c.tcp_congestion + "' is not a congestion control this process may use (see "
                  "/proc/sys/net/ipv4/tcp_allowed_congestion_control; reno always is)");
  }

  c.map_path = resolve(c.map_path, base);
  c.auth_key_file = resolve(c.auth_key_file, base);
  c.tls.ca_file = resolve(c.tls.ca_file, base);
  c.tls.cert_file = resolve(c.tls.cert_file, base);
  c.tls.key_file = resolve(c.tls.key_file, base);
  ::fovea::net::validate_tls_config(c.tls, ::fovea::net::TlsSide::server);
  c.log_file = resolve(c.log_file, base);
  c.profiles_dir = resolve(c.profiles_dir, base);  // empty: found by find_profiles_dir() when serving
  return c;
}

bool is_loopback_address(const std::string& address) {
  if (address == "localhost" || address == "::1") return true;
  unsigned a = 0, b = 0, c = 0, d = 0;
  char tail = 0;
  return std::sscanf(address.c_str(), "%u.%u.%u.%u%c", &a, &b, &c, &d, &tail) == 4 && a == 127 && b < 256 && c < 256 &&
         d < 256;
}

std::string security_summary(const ServerConfig& c) {
  if (c.tls.enabled())
    return "operators authenticate with TLS certificates signed by " + c.tls.ca_file +
           (c.auth_key_file.empty() ? std::string() : " and the pre-shared key " + c.auth_key_file) +
           "; every socket is encrypted (listening on " + c.listen_address + ")";
  if (!c.auth_key_file.empty())
    return "operators authenticate with the pre-shared key " + c.auth_key_file + " (listening on " + c.listen_address +
           "; nothing is encrypted: set tls.* for that)";
  if (is_loopback_address(c.listen_address))
    return "no authentication: listening on loopback (" + c.listen_address + ") only; set server.auth_key_file to "
           "accept operators from other machines";
  return "no authentication on " + c.listen_address + " (server.allow_unauthenticated_remote: true): anyone who "
         "reaches port " + std::to_string(c.port) + " can stream the map and drive the robot";
}

std::vector<std::string> describe(const ServerConfig& c) {
  // source: and fusion: only for the live map (source: as it applies).
  std::vector<std::string> lines = table().describe(c, {"source.", "fusion."});
  if (c.map_path.empty()) {
    std::istringstream src(capture::describe(c.source));
    for (std::string line; std::getline(src, line);) lines.push_back(line);
    for (std::string& line : fusion_table().describe(c.fusion)) lines.push_back(std::move(line));
  }
  return lines;
}

std::vector<std::string> describe_once(const ServerConfig& c) {
  return table().describe_only(c, {"map.", "pipeline.codec", "pipeline.sampling", "pipeline.encode_threads",
                                   "pipeline.part_cache_mb", "pipeline.part_min_points",
                                   "pipeline.gaze_hit_radius_m", "logging."});
}

std::string config_help() { return table().help(); }

}  // namespace fovea::server
