// operator_client's config: the key table (each key once: member, unit, range, help) and what is
// checked across keys. load_client_config(), describe() and config_help() all come from the table;
// a new key is one add() below.
#include "fovea/client/config.hpp"

#include <algorithm>
#include <filesystem>
#include <sstream>

#include "fovea/common/config_table.hpp"
#include "fovea/common/daemon.hpp"
#include "fovea/common/yaml_config.hpp"

namespace fovea::client {

namespace fs = std::filesystem;

namespace {

using Table = ConfigTable<ClientConfig>;
#define FOVEA_MEMBER(m) [](ClientConfig & c) -> auto& { return c.m; }

template <std::size_t N>
std::string vec(const std::array<double, N>& a) {
  std::ostringstream o;
  o << "[";
  for (std::size_t i = 0; i < a.size(); ++i) o << (i ? ", " : "") << a[i];
  o << "]";
  return o.str();
}
std::function<std::string(const std::string&)> or_text(const char* empty) {
  return [empty](const std::string& v) { return v.empty() ? std::string(empty) : v; };
}
std::string port_or_off(const unsigned& p) { return p ? std::to_string(p) : "0 (off)"; }
std::string yes_no(const bool& b) { return b ? "true" : "false"; }

const Table& table() {
  static const Table t = [] {
    Table t;
    const auto str = any_value<std::string>();
    // operator:
    t.add<std::string>("operator.name", FOVEA_MEMBER(name), "", str, "name sent in the hello");
    t.add<std::string>("operator.server", FOVEA_MEMBER(server), "HOST:PORT", str, "the server's control session");
    t.add<std::string>("operator.auth_key_file", FOVEA_MEMBER(auth_key_file), "path", str, "pre-shared key; empty = none",
                       or_text("(none)"));
    t.add<std::string>("operator.gaze", FOVEA_MEMBER(gaze), "", str, "scripted | trace:FILE | udp:PORT | viewer");
    t.add<unsigned>("operator.gaze_seed", FOVEA_MEMBER(gaze_seed), "", any_value<unsigned>(), "seed of the scripted gaze");
    t.add<std::string>("operator.profile", FOVEA_MEMBER(profile), "", str, "requested profile; empty = the server's default",
                       or_text("(server default)"));
    t.add<double>("operator.duration_s", FOVEA_MEMBER(duration_s), "s", at_least(0.0), "run time; 0 = until SIGINT/SIGTERM");
    t.add<std::uint64_t>("operator.max_frames", FOVEA_MEMBER(max_frames), "frames", any_value<std::uint64_t>(),
                         "exit after this many frames; 0 = no limit");
    // stream:
    t.add<double>("stream.sync_deadline_ms", FOVEA_MEMBER(sync_deadline_ms), "ms", above(0.0),
                  "a frame waits at most this long for late regions");
    t.add<unsigned>("stream.decode_threads", FOVEA_MEMBER(decode_threads), "threads", in_range(1u, 64u), "region decoders");
    t.add<std::uint32_t>("stream.max_message_bytes", FOVEA_MEMBER(max_message_bytes), "bytes", at_least<std::uint32_t>(4096),
                         "largest message accepted");
    t.add<double>("stream.connect_timeout_s", FOVEA_MEMBER(connect_timeout_s), "s", above(0.0), "connect timeout");
    t.add<double>("stream.reconnect_initial_s", FOVEA_MEMBER(reconnect_initial_s), "s", above(0.0), "first reconnect backoff");
    t.add<double>("stream.reconnect_max_s", FOVEA_MEMBER(reconnect_max_s), "s", above(0.0),
                  "backoff doubles up to this (>= reconnect_initial_s)");
    t.add<double>("stream.clock_ping_interval_s", FOVEA_MEMBER(clock_ping_interval_s), "s", above(0.0), "clock pings");
    t.add<bool>("stream.dispersion_feedback", FOVEA_MEMBER(dispersion_feedback), "", any_value<bool>(),
                "rate feedback carries the frames' arrival rate (false: the server sees TCP's samples only)", yes_no);
    t.add<bool>("stream.capacity_probe", FOVEA_MEMBER(capacity_probe), "", any_value<bool>(),
                "attach a probe stream (plain TCP only) and report the arrival of the server's padding trains (docs/RATE.md)",
                yes_no);
    // teleop:
    t.add<std::string>("teleop.controller", FOVEA_MEMBER(controller), "", str, "empty = no robot control | trace:FILE | udp:PORT",
                       or_text("(none: no robot control)"));
    t.add<std::string>("teleop.targets", FOVEA_MEMBER(teleop_targets), "path", str, "CSV of task targets to score",
                       or_text("(none)"));
    t.add<double>("teleop.command_rate_hz", FOVEA_MEMBER(command_rate_hz), "Hz", above_to(0.0, 1000.0), "robot commands");
    t.add<double>("teleop.motion_scale", FOVEA_MEMBER(motion_scale), "", above(0.0), "tool translation per controller translation");
    // output:
    t.add<std::string>("output.stats_out", FOVEA_MEMBER(stats_out), "path", str, "JSON lines, one per interval",
                       or_text("(none)"));
    t.add<double>("output.stats_interval_s", FOVEA_MEMBER(stats_interval_s), "s", above(0.0), "statistics interval");
    t.add<double>("output.progress_interval_s", FOVEA_MEMBER(progress_interval_s), "s", at_least(0.0),
                  "progress line at info level; 0 = none");
    t.add<std::string>("output.dump_pcd_dir", FOVEA_MEMBER(dump_pcd_dir), "path", str, "write every dump_every-th frame here",
                       or_text("(none)"));
    t.add<unsigned>("output.dump_every", FOVEA_MEMBER(dump_every), "frames", at_least(1u), "dump interval");
    t.add<std::string>("output.dump_format", FOVEA_MEMBER(dump_format), "", one_of({"pcd", "ply"}), "frame dump format");
    // handoff:
    t.custom("handoff.target", "", "shm:NAME", "shared-memory handoff for a game engine; empty = off",
             [](YamlSection& s, const std::string& leaf, ClientConfig& c) {
               std::string target;
               s.get(leaf, target);
               if (!target.empty()) c.handoff.name = handoff::parse_handoff_target(target, s.where() + ": handoff.target");
             },
             [](const ClientConfig& c) { return c.handoff.name.empty() ? std::string("(none)") : "shm:" + c.handoff.name; });
    t.add<unsigned>("handoff.texture_width", FOVEA_MEMBER(handoff.texture_width), "texels", in_range(1u, 16384u), "texels per row");
    t.add<unsigned>("handoff.max_points", FOVEA_MEMBER(handoff.max_points), "points", at_least(1u),
                    "capacity (at most 16384 * texture_width)");
    t.add<float>("handoff.min_splat_size_cm", FOVEA_MEMBER(handoff.min_splat_size_cm), "cm", above(0.0f),
                 "splat size of unsampled regions");
    // viewer:
    t.add<bool>("viewer.enabled", FOVEA_MEMBER(viewer.enabled), "", any_value<bool>(), "open the desktop window", yes_no);
    t.add<unsigned>("viewer.width_px", FOVEA_MEMBER(viewer.width_px), "px", in_range(16u, 8192u), "window and snapshot width");
    t.add<unsigned>("viewer.height_px", FOVEA_MEMBER(viewer.height_px), "px", in_range(16u, 8192u), "window and snapshot height");
    t.add<double>("viewer.fov_y_deg", FOVEA_MEMBER(viewer.fov_y_deg), "deg", {"(1, 170)", [](const double& v) { return v > 1 && v < 170; }},
                  "vertical field of view");
    t.add<std::array<double, 3>>("viewer.eye_m", FOVEA_MEMBER(viewer.eye_m), "m", {}, "camera position, map frame", vec<3>);
    t.add<std::array<double, 3>>("viewer.target_m", FOVEA_MEMBER(viewer.target_m), "m", {}, "point the camera looks at", vec<3>);
    t.add<std::array<double, 3>>("viewer.up", FOVEA_MEMBER(viewer.up), "", {}, "camera up direction", vec<3>);
    t.add<std::array<double, 2>>("viewer.gaze_point", FOVEA_MEMBER(viewer.gaze_point), "fraction",
                                 {"[0, 1] x [0, 1]", [](const std::array<double, 2>& g) {
                                    return g[0] >= 0 && g[0] <= 1 && g[1] >= 0 && g[1] <= 1;
                                  }},
                                 "gaze without a mouse: fraction of width, height", vec<2>);
    t.add<bool>("viewer.color_regions", FOVEA_MEMBER(viewer.color_regions), "", any_value<bool>(), "colour points by region", yes_no);
    t.add<bool>("viewer.show_robot", FOVEA_MEMBER(viewer.show_robot), "", any_value<bool>(), "draw the robot", yes_no);
    t.add<bool>("viewer.show_gaze", FOVEA_MEMBER(viewer.show_gaze), "", any_value<bool>(), "mark the gaze point", yes_no);
    t.add<double>("viewer.splat_scale", FOVEA_MEMBER(viewer.splat_scale), "", above_to(0.0, 10.0), "splat edge per region voxel");
    t.add<double>("viewer.min_splat_px", FOVEA_MEMBER(viewer.min_splat_px), "px", at_least(1.0), "smallest splat on screen");
    t.add<double>("viewer.max_splat_px", FOVEA_MEMBER(viewer.max_splat_px), "px", at_least(1.0), "largest splat (>= min_splat_px)");
    t.add<std::string>("viewer.snapshot", FOVEA_MEMBER(viewer.snapshot), "path", str, "PNG of the view written at exit",
                       or_text("(none)"));
    t.add<bool>("viewer.snapshot_regions", FOVEA_MEMBER(viewer.snapshot_regions), "", any_value<bool>(),
                "the snapshot with regions coloured", yes_no);
    // foxglove:
    t.add<unsigned>("foxglove.port", FOVEA_MEMBER(foxglove.port), "", in_range(0u, 65535u), "Foxglove WebSocket port; 0 = off",
                    port_or_off);
    t.add<std::string>("foxglove.address", FOVEA_MEMBER(foxglove.address), "", str, "listen address");
    t.add<unsigned>("foxglove.web_port", FOVEA_MEMBER(foxglove.web_port), "", in_range(0u, 65535u),
                    "HTTP port of the live web view; 0 = off (needs foxglove.port)", port_or_off);
    t.add<std::string>("foxglove.web_root", FOVEA_MEMBER(foxglove.web_root), "path", str, "the page's files",
                       or_text("(installed: <bin>/../share/fovea/web; else the build or source tree above the binary)"));
    t.add<unsigned>("foxglove.max_clients", FOVEA_MEMBER(foxglove.max_clients), "", in_range(1u, 1024u), "connections");
    t.add<double>("foxglove.write_timeout_s", FOVEA_MEMBER(foxglove.write_timeout_s), "s", at_least(1.0),
                  "a client that reads nothing this long is dropped");
    // tls:
    t.add<std::string>("tls.ca_file", FOVEA_MEMBER(tls.ca_file), "path", str,
                       "site CA (PEM) that signs the server's certificate; tls.* set = TLS 1.3 on every socket",
                       or_text("(none: TLS off)"));
    t.add<std::string>("tls.cert_file", FOVEA_MEMBER(tls.cert_file), "path", str, "this operator's certificate (PEM)",
                       or_text("(none)"));
    t.add<std::string>("tls.key_file", FOVEA_MEMBER(tls.key_file), "path", str, "its private key (PEM, mode 600)",
                       or_text("(none)"));
    t.add<std::string>("tls.server_name", FOVEA_MEMBER(tls.server_name), "", str,
                       "name or IP the server's certificate must carry; empty = the host of operator.server",
                       or_text("(the host of operator.server)"));
    // logging:
    t.add<std::string>("logging.level", FOVEA_MEMBER(log_level), "", one_of({"trace", "debug", "info", "warn", "error", "off"}),
                       "log level");
    t.add<std::string>("logging.file", FOVEA_MEMBER(log_file), "path", str, "also log here", or_text("(console only)"));
    return t;
  }();
  return t;
}
#undef FOVEA_MEMBER

}  // namespace

ClientConfig load_client_config(const std::string& path, const std::vector<std::string>& overrides) {
  YAML::Node root = path.empty() ? YAML::Node(YAML::NodeType::Map) : load_yaml_file(path);
  for (const auto& o : overrides) apply_override(root, o, "--set");
  const std::string where = path.empty() ? "--set" : path;
  const fs::path base = path.empty() ? fs::current_path() : fs::absolute(path).parent_path();
  auto resolve = [&base](std::string& p) {
    if (!p.empty() && !fs::path(p).is_absolute()) p = (base / p).lexically_normal().string();
  };

  ClientConfig c;
  table().load(root, where, c);
  // Across keys.
  auto fail = [&where](const std::string& key, const std::string& what) {
    throw_input_error(where, "key '" + key + "' " + what);
  };
  {
    const auto colon = c.server.rfind(':');
    if (colon == std::string::npos || colon == 0) fail("operator.server", "must be HOST:PORT, got '" + c.server + "'");
    const std::string port = c.server.substr(colon + 1);
    const bool digits = !port.empty() && port.size() <= 5 &&
                        std::all_of(port.begin(), port.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
    if (!digits || std::stoi(port) < 1 || std::stoi(port) > 65535)
      fail("operator.server", "port '" + port + "' in '" + c.server + "' is not in 1..65535");
  }
  if (c.reconnect_max_s < c.reconnect_initial_s)
    fail("stream.reconnect_max_s", "timeouts must be > 0 and reconnect_max_s >= reconnect_initial_s");
  if (!c.controller.empty() && c.controller.rfind("trace:", 0) != 0 && c.controller.rfind("udp:", 0) != 0)
    fail("teleop.controller", "must be empty, trace:FILE or udp:PORT");
  if (c.handoff.max_points > 16384u * c.handoff.texture_width) fail("handoff.max_points", "must be in 1..16384 * texture_width");
  {
    const viewer::ViewerConfig& v = c.viewer;
    const double dx = v.target_m[0] - v.eye_m[0], dy = v.target_m[1] - v.eye_m[1], dz = v.target_m[2] - v.eye_m[2];
    if (!(dx * dx + dy * dy + dz * dz > 1e-12)) fail("viewer.target_m", "must differ from eye_m");
    // up must not be parallel to the viewing direction
    const double cx = dy * v.up[2] - dz * v.up[1], cy = dz * v.up[0] - dx * v.up[2], cz = dx * v.up[1] - dy * v.up[0];
    if (!(cx * cx + cy * cy + cz * cz > 1e-12)) fail("viewer.up", "must not be zero or parallel to target_m - eye_m");
    if (!(v.max_splat_px >= v.min_splat_px)) fail("viewer.max_splat_px", "need 1 <= min_splat_px <= max_splat_px");
    if (!v.snapshot.empty() && fs::path(v.snapshot).extension() != ".png") fail("viewer.snapshot", "must be a .png file");
  }
  {
    const bridge::BridgeConfig& f = c.foxglove;
    if (f.web_port && !f.port) fail("foxglove.web_port", "the web view needs the WebSocket: set foxglove.port too");
    if (f.web_port && f.web_port == f.port) fail("foxglove.web_port", "must differ from foxglove.port");
  }
  resolve(c.auth_key_file);
  resolve(c.tls.ca_file);
  resolve(c.tls.cert_file);
  resolve(c.tls.key_file);
  ::fovea::net::validate_tls_config(c.tls, ::fovea::net::TlsSide::client);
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

std::vector<std::string> describe(const ClientConfig& c) { return table().describe(c); }

std::string config_help() { return table().help(); }

}  // namespace fovea::client
