#include "fovea/client/config.hpp"

#include <filesystem>
#include <sstream>

#include "fovea/common/yaml_config.hpp"

namespace fovea::client {

namespace fs = std::filesystem;

ClientConfig load_client_config(const std::string& path, const std::vector<std::string>& overrides) {
  YAML::Node root = path.empty() ? YAML::Node(YAML::NodeType::Map) : load_yaml_file(path);
  for (const auto& o : overrides) apply_override(root, o, "--set");
  const std::string where = path.empty() ? "--set" : path;
  const fs::path base = path.empty() ? fs::current_path() : fs::absolute(path).parent_path();
  auto resolve = [&base](std::string& p) {
    if (!p.empty() && !fs::path(p).is_absolute()) p = (base / p).lexically_normal().string();
  };

  ClientConfig c;
  YamlSection top(root, where);
  {
    YamlSection s = top.section("operator");
    s.get("name", c.name);
    s.get("server", c.server);
    if (c.server.find(':') == std::string::npos) s.fail("server", "must be HOST:PORT");
    s.get("auth_key_file", c.auth_key_file);
    s.get("gaze", c.gaze);
    s.get("gaze_seed", c.gaze_seed);
    s.get("profile", c.profile);
    s.get("duration_s", c.duration_s);
    if (!(c.duration_s >= 0)) s.fail("duration_s", "must be >= 0");
    s.finish();
  }
  {
    YamlSection s = top.section("stream");
    s.get("sync_deadline_ms", c.sync_deadline_ms);
    if (!(c.sync_deadline_ms > 0)) s.fail("sync_deadline_ms", "must be > 0");
    s.get("decode_threads", c.decode_threads);
    if (c.decode_threads < 1 || c.decode_threads > 64) s.fail("decode_threads", "must be in 1..64");
    s.get("max_message_bytes", c.max_message_bytes);
    if (c.max_message_bytes < 4096) s.fail("max_message_bytes", "must be >= 4096");
    s.get("connect_timeout_s", c.connect_timeout_s);
    s.get("reconnect_initial_s", c.reconnect_initial_s);
    s.get("reconnect_max_s", c.reconnect_max_s);
    if (!(c.connect_timeout_s > 0) || !(c.reconnect_initial_s > 0) || c.reconnect_max_s < c.reconnect_initial_s)
      s.fail("reconnect_max_s", "timeouts must be > 0 and reconnect_max_s >= reconnect_initial_s");
    s.get("clock_ping_interval_s", c.clock_ping_interval_s);
    if (!(c.clock_ping_interval_s > 0)) s.fail("clock_ping_interval_s", "must be > 0");
    s.finish();
  }
  {
    YamlSection s = top.section("teleop");
    s.get("controller", c.controller);
    if (!c.controller.empty() && c.controller.rfind("trace:", 0) != 0 && c.controller.rfind("udp:", 0) != 0)
      s.fail("controller", "must be empty, trace:FILE or udp:PORT");
    s.get("targets", c.teleop_targets);
    s.get("command_rate_hz", c.command_rate_hz);
    if (!(c.command_rate_hz > 0 && c.command_rate_hz <= 1000)) s.fail("command_rate_hz", "must be in (0, 1000]");
    s.get("motion_scale", c.motion_scale);
    if (!(c.motion_scale > 0)) s.fail("motion_scale", "must be > 0");
    s.finish();
  }
  {
    YamlSection s = top.section("output");
    s.get("stats_out", c.stats_out);
    s.get("stats_interval_s", c.stats_interval_s);
    if (!(c.stats_interval_s > 0)) s.fail("stats_interval_s", "must be > 0");
    s.get("dump_pcd_dir", c.dump_pcd_dir);
    s.get("dump_every", c.dump_every);
    if (c.dump_every < 1) s.fail("dump_every", "must be >= 1");
    s.finish();
  }
  {
    YamlSection s = top.section("logging");
    s.get("level", c.log_level);
    s.get("file", c.log_file);
    s.finish();
  }
  top.finish();
  resolve(c.auth_key_file);
  resolve(c.teleop_targets);
  if (c.controller.rfind("trace:", 0) == 0) {
    std::string p = c.controller.substr(6);
    if (!path.empty()) resolve(p);
    c.controller = "trace:" + p;
  }
  resolve(c.log_file);
  if (c.gaze.rfind("trace:", 0) == 0) {
    std::string p = c.gaze.substr(6);
    if (!path.empty()) resolve(p);
    c.gaze = "trace:" + p;
  }
  return c;
}

std::vector<std::string> describe(const ClientConfig& c) {
  auto s = [](const std::string& k, const auto& v) {
    std::ostringstream o;
    o << k << ": " << v;
    return o.str();
  };
  return {s("operator.name", c.name),
          s("operator.server", c.server),
          s("operator.auth_key_file", c.auth_key_file.empty() ? "(none)" : c.auth_key_file),
          s("operator.gaze", c.gaze),
          s("operator.gaze_seed", c.gaze_seed),
          s("operator.profile", c.profile.empty() ? "(server default)" : c.profile),
          s("operator.duration_s", c.duration_s),
          s("stream.sync_deadline_ms", c.sync_deadline_ms),
          s("stream.decode_threads", c.decode_threads),
          s("stream.max_message_bytes", c.max_message_bytes),
          s("stream.connect_timeout_s", c.connect_timeout_s),
          s("stream.reconnect_initial_s", c.reconnect_initial_s),
          s("stream.reconnect_max_s", c.reconnect_max_s),
          s("stream.clock_ping_interval_s", c.clock_ping_interval_s),
          s("teleop.controller", c.controller.empty() ? "(none: no robot control)" : c.controller),
          s("teleop.targets", c.teleop_targets.empty() ? "(none)" : c.teleop_targets),
          s("teleop.command_rate_hz", c.command_rate_hz),
          s("teleop.motion_scale", c.motion_scale),
          s("output.stats_out", c.stats_out.empty() ? "(none)" : c.stats_out),
          s("output.stats_interval_s", c.stats_interval_s),
          s("output.dump_pcd_dir", c.dump_pcd_dir.empty() ? "(none)" : c.dump_pcd_dir),
          s("output.dump_every", c.dump_every),
          s("logging.level", c.log_level),
          s("logging.file", c.log_file.empty() ? "(console only)" : c.log_file)};
}

}  // namespace fovea::client
