#include "fovea/client/config.hpp"

#include <algorithm>
#include <filesystem>
#include <sstream>

#include "fovea/common/daemon.hpp"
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
    {
      const auto colon = c.server.rfind(':');
      if (colon == std::string::npos || colon == 0) s.fail("server", "must be HOST:PORT, got '" + c.server + "'");
      const std::string port = c.server.substr(colon + 1);
      const bool digits = !port.empty() && port.size() <= 5 &&
                          std::all_of(port.begin(), port.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
      if (!digits || std::stoi(port) < 1 || std::stoi(port) > 65535)
        s.fail("server", "port '" + port + "' in '" + c.server + "' is not in 1..65535");
    }
    s.get("auth_key_file", c.auth_key_file);
    s.get("gaze", c.gaze);
    s.get("gaze_seed", c.gaze_seed);
    s.get("profile", c.profile);
    s.get("duration_s", c.duration_s);
    if (!(c.duration_s >= 0)) s.fail("duration_s", "must be >= 0");
    s.get("max_frames", c.max_frames);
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
    s.get("progress_interval_s", c.progress_interval_s);
    if (!(c.progress_interval_s >= 0)) s.fail("progress_interval_s", "must be >= 0 (0 = no progress line)");
    s.get("dump_pcd_dir", c.dump_pcd_dir);
    s.get("dump_every", c.dump_every);
    if (c.dump_every < 1) s.fail("dump_every", "must be >= 1");
    s.get("dump_format", c.dump_format);
    if (c.dump_format != "pcd" && c.dump_format != "ply") s.fail("dump_format", "must be pcd or ply");
    s.finish();
  }
  {
    YamlSection s = top.section("handoff");
    std::string target;
    s.get("target", target);
    if (!target.empty()) c.handoff.name = handoff::parse_handoff_target(target, where + ": handoff.target");
    s.get("texture_width", c.handoff.texture_width);
    if (c.handoff.texture_width < 1 || c.handoff.texture_width > 16384) s.fail("texture_width", "must be in 1..16384");
    s.get("max_points", c.handoff.max_points);
    if (c.handoff.max_points < 1 || c.handoff.max_points > 16384u * c.handoff.texture_width)
      s.fail("max_points", "must be in 1..16384 * texture_width");
    s.get("min_splat_size_cm", c.handoff.min_splat_size_cm);
    if (!(c.handoff.min_splat_size_cm > 0)) s.fail("min_splat_size_cm", "must be > 0");
    s.finish();
  }
  {
    YamlSection s = top.section("viewer");
    viewer::ViewerConfig& v = c.viewer;
    s.get("enabled", v.enabled);
    s.get("width_px", v.width_px);
    s.get("height_px", v.height_px);
    if (v.width_px < 16 || v.width_px > 8192 || v.height_px < 16 || v.height_px > 8192)
      s.fail("width_px", "width_px and height_px must be in 16..8192");
    s.get("fov_y_deg", v.fov_y_deg);
    if (!(v.fov_y_deg > 1 && v.fov_y_deg < 170)) s.fail("fov_y_deg", "must be in (1, 170)");
    s.get("eye_m", v.eye_m);
    s.get("target_m", v.target_m);
    s.get("up", v.up);
    const double dx = v.target_m[0] - v.eye_m[0], dy = v.target_m[1] - v.eye_m[1], dz = v.target_m[2] - v.eye_m[2];
    if (!(dx * dx + dy * dy + dz * dz > 1e-12)) s.fail("target_m", "must differ from eye_m");
    // up must not be parallel to the viewing direction
    const double cx = dy * v.up[2] - dz * v.up[1], cy = dz * v.up[0] - dx * v.up[2], cz = dx * v.up[1] - dy * v.up[0];
    if (!(cx * cx + cy * cy + cz * cz > 1e-12)) s.fail("up", "must not be zero or parallel to target_m - eye_m");
    s.get("gaze_point", v.gaze_point);
    if (!(v.gaze_point[0] >= 0 && v.gaze_point[0] <= 1 && v.gaze_point[1] >= 0 && v.gaze_point[1] <= 1))
      s.fail("gaze_point", "must be fractions of the width and height in [0, 1]");
    s.get("color_regions", v.color_regions);
    s.get("show_robot", v.show_robot);
    s.get("show_gaze", v.show_gaze);
    s.get("splat_scale", v.splat_scale);
    if (!(v.splat_scale > 0 && v.splat_scale <= 10)) s.fail("splat_scale", "must be in (0, 10]");
    s.get("min_splat_px", v.min_splat_px);
    s.get("max_splat_px", v.max_splat_px);
    if (!(v.min_splat_px >= 1 && v.max_splat_px >= v.min_splat_px)) s.fail("max_splat_px", "need 1 <= min_splat_px <= max_splat_px");
    s.get("snapshot", v.snapshot);
    if (!v.snapshot.empty() && fs::path(v.snapshot).extension() != ".png") s.fail("snapshot", "must be a .png file");
    s.get("snapshot_regions", v.snapshot_regions);
    s.finish();
  }
  {
    YamlSection s = top.section("foxglove");
    bridge::BridgeConfig& f = c.foxglove;
    s.get("port", f.port);
    if (f.port > 65535) s.fail("port", "must be 0 (off) or 1..65535");
    s.get("address", f.address);
    s.get("web_port", f.web_port);
    if (f.web_port > 65535) s.fail("web_port", "must be 0 (off) or 1..65535");
    if (f.web_port && !f.port) s.fail("web_port", "the web view needs the WebSocket: set foxglove.port too");
    if (f.web_port && f.web_port == f.port) s.fail("web_port", "must differ from foxglove.port");
    s.get("web_root", f.web_root);
    s.get("max_clients", f.max_clients);
    if (f.max_clients < 1 || f.max_clients > 1024) s.fail("max_clients", "must be in 1..1024");
    s.get("write_timeout_s", f.write_timeout_s);
    if (!(f.write_timeout_s >= 1)) s.fail("write_timeout_s", "must be >= 1");
    s.finish();
  }
  {
    YamlSection s = top.section("logging");
    s.get("level", c.log_level);
    if (!is_log_level(c.log_level)) s.fail("level", std::string("must be one of ") + kLogLevels);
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
  resolve(c.viewer.snapshot);
  resolve(c.foxglove.web_root);
  if (c.gaze.rfind("trace:", 0) == 0) {
    std::string p = c.gaze.substr(6);
    if (!path.empty()) resolve(p);
    c.gaze = "trace:" + p;
  }
  return c;
}

std::vector<std::string> describe(const ClientConfig& c) {
  auto vec = [](const auto& a) {
    std::ostringstream o;
    o << "[";
    for (std::size_t i = 0; i < a.size(); ++i) o << (i ? ", " : "") << a[i];
    o << "]";
    return o.str();
  };
  return {config_line("operator.name", c.name),
          config_line("operator.server", c.server),
          config_line("operator.auth_key_file", c.auth_key_file.empty() ? "(none)" : c.auth_key_file),
          config_line("operator.gaze", c.gaze),
          config_line("operator.gaze_seed", c.gaze_seed),
          config_line("operator.profile", c.profile.empty() ? "(server default)" : c.profile),
          config_line("operator.duration_s", c.duration_s),
          config_line("operator.max_frames", c.max_frames),
          config_line("stream.sync_deadline_ms", c.sync_deadline_ms),
          config_line("stream.decode_threads", c.decode_threads),
          config_line("stream.max_message_bytes", c.max_message_bytes),
          config_line("stream.connect_timeout_s", c.connect_timeout_s),
          config_line("stream.reconnect_initial_s", c.reconnect_initial_s),
          config_line("stream.reconnect_max_s", c.reconnect_max_s),
          config_line("stream.clock_ping_interval_s", c.clock_ping_interval_s),
          config_line("teleop.controller", c.controller.empty() ? "(none: no robot control)" : c.controller),
          config_line("teleop.targets", c.teleop_targets.empty() ? "(none)" : c.teleop_targets),
          config_line("teleop.command_rate_hz", c.command_rate_hz),
          config_line("teleop.motion_scale", c.motion_scale),
          config_line("output.stats_out", c.stats_out.empty() ? "(none)" : c.stats_out),
          config_line("output.stats_interval_s", c.stats_interval_s),
          config_line("output.progress_interval_s", c.progress_interval_s),
          config_line("output.dump_pcd_dir", c.dump_pcd_dir.empty() ? "(none)" : c.dump_pcd_dir),
          config_line("output.dump_every", c.dump_every),
          config_line("output.dump_format", c.dump_format),
          config_line("handoff.target", c.handoff.name.empty() ? "(none)" : "shm:" + c.handoff.name),
          config_line("handoff.texture_width", c.handoff.texture_width),
          config_line("handoff.max_points", c.handoff.max_points),
          config_line("handoff.min_splat_size_cm", c.handoff.min_splat_size_cm),
          config_line("viewer.enabled", c.viewer.enabled),
          config_line("viewer.size_px", std::to_string(c.viewer.width_px) + "x" + std::to_string(c.viewer.height_px)),
          config_line("viewer.fov_y_deg", c.viewer.fov_y_deg),
          config_line("viewer.eye_m", vec(c.viewer.eye_m)),
          config_line("viewer.target_m", vec(c.viewer.target_m)),
          config_line("viewer.up", vec(c.viewer.up)),
          config_line("viewer.gaze_point", vec(c.viewer.gaze_point)),
          config_line("viewer.color_regions", c.viewer.color_regions),
          config_line("viewer.show_robot", c.viewer.show_robot),
          config_line("viewer.show_gaze", c.viewer.show_gaze),
          config_line("viewer.splat_scale", c.viewer.splat_scale),
          config_line("viewer.splat_px", std::to_string(c.viewer.min_splat_px) + ".." + std::to_string(c.viewer.max_splat_px)),
          config_line("viewer.snapshot", c.viewer.snapshot.empty() ? "(none)" : c.viewer.snapshot),
          config_line("viewer.snapshot_regions", c.viewer.snapshot_regions),
          config_line("foxglove.port", c.foxglove.port ? std::to_string(c.foxglove.port) : "0 (off)"),
          config_line("foxglove.address", c.foxglove.address),
          config_line("foxglove.web_port", c.foxglove.web_port ? std::to_string(c.foxglove.web_port) : "0 (off)"),
          config_line("foxglove.web_root", c.foxglove.web_root.empty() ? "(<bin>/../web)" : c.foxglove.web_root),
          config_line("foxglove.max_clients", c.foxglove.max_clients),
          config_line("foxglove.write_timeout_s", c.foxglove.write_timeout_s),
          config_line("logging.level", c.log_level),
          config_line("logging.file", c.log_file.empty() ? "(console only)" : c.log_file)};
}

}  // namespace fovea::client
