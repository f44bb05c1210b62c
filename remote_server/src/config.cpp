#include "fovea/server/config.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>

#include <cmath>
#include <cstdio>
#include <algorithm>
#include <filesystem>
#include <sstream>

#include "fovea/common/daemon.hpp"
#include "fovea/common/yaml_config.hpp"

namespace fovea::server {

namespace fs = std::filesystem;

namespace {
std::string resolve(const std::string& p, const fs::path& base) {
  if (p.empty() || fs::path(p).is_absolute()) return p;
  return (base / p).lexically_normal().string();
}
}  // namespace

ServerConfig load_server_config(const std::string& path, const std::vector<std::string>& overrides) {
  YAML::Node root = path.empty() ? YAML::Node(YAML::NodeType::Map) : load_yaml_file(path);
  for (const auto& o : overrides) apply_override(root, o, "--set");
  const std::string where = path.empty() ? "--set" : path;
  const fs::path base = path.empty() ? fs::current_path() : fs::absolute(path).parent_path();

  ServerConfig c;
  YamlSection top(root, where);
  {
    YamlSection s = top.section("server");
    s.get("name", c.name);
    s.get("listen_address", c.listen_address);
    {
      in6_addr a6{};
      in_addr a4{};
      if (::inet_pton(AF_INET, c.listen_address.c_str(), &a4) != 1 && ::inet_pton(AF_INET6, c.listen_address.c_str(), &a6) != 1)
        s.fail("listen_address", "'" + c.listen_address + "' is not an IPv4 or IPv6 address");
    }
    int port = c.port;
    s.get("port", port);
    if (port < 1 || port > 65535 - 17) s.fail("port", "must be in 1..65518 (region streams use the ports above it)");
    c.port = static_cast<std::uint16_t>(port);
    s.get("max_operators", c.max_operators);
    if (c.max_operators < 1 || c.max_operators > 64) s.fail("max_operators", "must be in 1..64");
    s.get("max_regions", c.max_regions);
    if (c.max_regions < 1 || c.max_regions > 16) s.fail("max_regions", "must be in 1..16");
    s.get("auth_key_file", c.auth_key_file);
    s.get("allow_unauthenticated_remote", c.allow_unauthenticated_remote);
    if (c.auth_key_file.empty() && !c.allow_unauthenticated_remote && !is_loopback_address(c.listen_address))
      s.fail("listen_address", c.listen_address + " is reachable from other machines and server.auth_key_file is empty: "
             "set a pre-shared key, or server.allow_unauthenticated_remote: true to accept anyone who reaches the port");
    s.get("socket_send_buffer_bytes", c.socket_send_buffer_bytes);
    if (c.socket_send_buffer_bytes < 4096) s.fail("socket_send_buffer_bytes", "must be >= 4096");
    s.get("notsent_lowat_bytes", c.notsent_lowat_bytes);
    if (c.notsent_lowat_bytes < 1024) s.fail("notsent_lowat_bytes", "must be >= 1024");
    s.get("handshake_timeout_s", c.handshake_timeout_s);
    if (!(c.handshake_timeout_s > 0)) s.fail("handshake_timeout_s", "must be > 0");
    s.get("max_control_message_bytes", c.max_control_message_bytes);
    if (c.max_control_message_bytes < 1024) s.fail("max_control_message_bytes", "must be >= 1024");
    s.get("idle_timeout_s", c.idle_timeout_s);
    if (!(c.idle_timeout_s > 0 && c.idle_timeout_s <= 3600)) s.fail("idle_timeout_s", "must be in (0, 3600]");
    s.get("max_eye_distance_m", c.max_eye_distance_m);
    if (!(c.max_eye_distance_m > 0 && c.max_eye_distance_m <= 1e6)) s.fail("max_eye_distance_m", "must be in (0, 1e6]");
    s.finish();
  }
  {
    YamlSection s = top.section("map");
    s.get("path", c.map_path);
    s.finish();
  }
  {
    YamlSection s = top.section("pipeline");
    s.get("frame_rate_hz", c.frame_rate_hz);
    if (!(c.frame_rate_hz > 0 && c.frame_rate_hz <= 1000)) s.fail("frame_rate_hz", "must be in (0, 1000]");
    s.get("profile", c.profile);
    s.get("profiles_dir", c.profiles_dir);
    s.get("codec", c.codec);
    s.get("encode_threads", c.encode_threads);
    if (c.encode_threads < 1 || c.encode_threads > 64) s.fail("encode_threads", "must be in 1..64");
    s.get("gaze_hit_radius_m", c.gaze_hit_radius_m);
    if (!(c.gaze_hit_radius_m > 0)) s.fail("gaze_hit_radius_m", "must be > 0");
    s.get("stats_interval_s", c.stats_interval_s);
    if (!(c.stats_interval_s > 0)) s.fail("stats_interval_s", "must be > 0");
    s.get("progress_interval_s", c.progress_interval_s);
    if (!(c.progress_interval_s >= 0)) s.fail("progress_interval_s", "must be >= 0 (0 = no progress line)");
    s.finish();
  }
  {
    YamlSection s = top.section("robot");
    s.get("enabled", c.robot_enabled);
    s.get("state_rate_hz", c.robot.state_rate_hz);
    s.get("watchdog_timeout_s", c.robot.watchdog_timeout_s);
    s.get("max_command_age_s", c.robot.max_command_age_s);
    s.get("max_command_lead_s", c.robot.max_command_lead_s);
    s.get("velocity_limit_fraction", c.robot.velocity_limit_fraction);
    robot::validate(c.robot, where + ": robot");
    s.finish();
  }
  {
    YamlSection s = top.section("logging");
    s.get("level", c.log_level);
    if (!is_log_level(c.log_level)) s.fail("level", std::string("must be one of ") + kLogLevels);
    s.get("file", c.log_file);
    s.finish();
  }
  top.raw("source");  // the capture source section, read by the capture module
  top.raw("fusion");  // the live surfel map section, read by the fusion module
  top.finish();

  c.map_path = resolve(c.map_path, base);
  c.auth_key_file = resolve(c.auth_key_file, base);
  c.log_file = resolve(c.log_file, base);
  c.profiles_dir = c.profiles_dir.empty() ? (base / "profiles").lexically_normal().string() : resolve(c.profiles_dir, base);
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
  if (!c.auth_key_file.empty())
    return "operators authenticate with the pre-shared key " + c.auth_key_file + " (listening on " + c.listen_address + ")";
  if (is_loopback_address(c.listen_address))
    return "no authentication: listening on loopback (" + c.listen_address + ") only; set server.auth_key_file to "
           "accept operators from other machines";
  return "no authentication on " + c.listen_address + " (server.allow_unauthenticated_remote: true): anyone who "
         "reaches port " + std::to_string(c.port) + " can stream the map and drive the robot";
}

std::vector<std::string> describe(const ServerConfig& c) {
  return {config_line("server.name", c.name),
          config_line("server.listen_address", c.listen_address),
          config_line("server.port", c.port),
          config_line("server.max_operators", c.max_operators),
          config_line("server.max_regions", c.max_regions),
          config_line("server.auth_key_file", c.auth_key_file.empty() ? "(none: authentication off)" : c.auth_key_file),
          config_line("server.allow_unauthenticated_remote", c.allow_unauthenticated_remote ? "true" : "false"),
          config_line("server.socket_send_buffer_bytes", c.socket_send_buffer_bytes),
          config_line("server.notsent_lowat_bytes", c.notsent_lowat_bytes),
          config_line("server.handshake_timeout_s", c.handshake_timeout_s),
          config_line("server.max_control_message_bytes", c.max_control_message_bytes),
          config_line("server.idle_timeout_s", c.idle_timeout_s),
          config_line("server.max_eye_distance_m", c.max_eye_distance_m),
          config_line("map.path", c.map_path),
          config_line("pipeline.frame_rate_hz", c.frame_rate_hz),
          config_line("pipeline.profile", c.profile),
          config_line("pipeline.profiles_dir", c.profiles_dir),
          config_line("pipeline.codec", c.codec.empty() ? "(profile's)" : c.codec),
          config_line("pipeline.encode_threads", c.encode_threads),
          config_line("pipeline.gaze_hit_radius_m", c.gaze_hit_radius_m),
          config_line("pipeline.stats_interval_s", c.stats_interval_s),
          config_line("pipeline.progress_interval_s", c.progress_interval_s),
          config_line("robot.enabled", c.robot_enabled ? "true (simulated Panda)" : "false"),
          config_line("robot.state_rate_hz", c.robot.state_rate_hz),
          config_line("robot.watchdog_timeout_s", c.robot.watchdog_timeout_s),
          config_line("robot.max_command_age_s", c.robot.max_command_age_s),
          config_line("robot.max_command_lead_s", c.robot.max_command_lead_s),
          config_line("robot.velocity_limit_fraction", c.robot.velocity_limit_fraction),
          config_line("logging.level", c.log_level),
          config_line("logging.file", c.log_file.empty() ? "(console only)" : c.log_file)};
}

}  // namespace fovea::server
