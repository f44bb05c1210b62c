#include "fovea/client/bridge/foxglove_messages.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>

#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/client/viewer/renderer.hpp"
#include "fovea/common/foveation.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/robot/panda.hpp"

namespace fovea::client::bridge {

using nlohmann::json;

namespace {

// JSON Schema pieces, the subsets of Foxglove's published schemas (@foxglove/schemas) that
// Fovea fills in: same titles, names and types.
json num() { return {{"type", "number"}}; }
json integer() { return {{"type", "integer"}, {"minimum", 0}}; }
json str() { return {{"type", "string"}}; }
json object(const char* title, json props) {
  json req = json::array();
  for (const auto& [k, v] : props.items()) req.push_back(k);
  return {{"title", title}, {"type", "object"}, {"properties", std::move(props)}, {"required", std::move(req)}};
}
json array_of(json items) { return {{"type", "array"}, {"items", std::move(items)}}; }
json time_schema() { return object("time", {{"sec", integer()}, {"nsec", integer()}}); }
json vector3() { return object("foxglove.Vector3", {{"x", num()}, {"y", num()}, {"z", num()}}); }
json point3() { return object("foxglove.Point3", {{"x", num()}, {"y", num()}, {"z", num()}}); }
json quaternion() { return object("foxglove.Quaternion", {{"x", num()}, {"y", num()}, {"z", num()}, {"w", num()}}); }
json pose() { return object("foxglove.Pose", {{"position", vector3()}, {"orientation", quaternion()}}); }
json color() { return object("foxglove.Color", {{"r", num()}, {"g", num()}, {"b", num()}, {"a", num()}}); }

json point_cloud_schema() {
  return object("foxglove.PointCloud",
                {{"timestamp", time_schema()},
                 {"frame_id", str()},
                 {"pose", pose()},
                 {"point_stride", integer()},
                 {"fields", array_of(object("foxglove.PackedElementField",
                                            {{"name", str()}, {"offset", integer()}, {"type", integer()}}))},
                 {"data", {{"type", "string"}, {"contentEncoding", "base64"}}}});
}

json scene_update_schema() {
  json line = object("foxglove.LinePrimitive", {{"type", integer()},
                                                {"pose", pose()},
                                                {"thickness", num()},
                                                {"scale_invariant", {{"type", "boolean"}}},
                                                {"points", array_of(point3())},
                                                {"color", color()},
                                                {"colors", array_of(color())},
                                                {"indices", array_of(integer())}});
  json sphere = object("foxglove.SpherePrimitive", {{"pose", pose()}, {"size", vector3()}, {"color", color()}});
  json entity = object("foxglove.SceneEntity", {{"timestamp", time_schema()},
                                                {"frame_id", str()},
                                                {"id", str()},
                                                {"lifetime", object("duration", {{"sec", integer()}, {"nsec", integer()}})},
                                                {"frame_locked", {{"type", "boolean"}}},
                                                {"lines", array_of(line)},
                                                {"spheres", array_of(sphere)}});
  json deletion = object("foxglove.SceneEntityDeletion", {{"timestamp", time_schema()}, {"type", integer()}, {"id", str()}});
  return object("foxglove.SceneUpdate", {{"deletions", array_of(deletion)}, {"entities", array_of(entity)}});
}

json frame_transforms_schema() {
  json t = object("foxglove.FrameTransform", {{"timestamp", time_schema()},
                                               {"parent_frame_id", str()},
                                               {"child_frame_id", str()},
                                               {"translation", vector3()},
                                               {"rotation", quaternion()}});
  return object("foxglove.FrameTransforms", {{"transforms", array_of(t)}});
}

json joint_state_schema() {
  return object("fovea.JointState", {{"timestamp", time_schema()},
                                     {"name", array_of(str())},
                                     {"position", array_of(num())},
                                     {"velocity", array_of(num())},
                                     {"gripper_width_m", num()},
                                     {"holding_control", {{"type", "boolean"}}},
                                     {"watchdog_tripped", {{"type", "boolean"}}},
                                     {"emergency_stop", {{"type", "boolean"}}}});
}

json statistics_schema() {
  // The client's once-a-second statistics line (README, "Statistics"), as written to --stats-out.
  return {{"title", "fovea.Statistics"},
          {"type", "object"},
          {"properties",
           {{"t_s", num()},
            {"fps", num()},
            {"frames", integer()},
            {"bandwidth_MBps", num()},
            {"motion_to_photon_ms", {{"type", "object"}}},
            {"points_per_frame", integer()},
            {"profile", str()}}}};
}

json stamp(std::int64_t ns) {
  if (ns < 0) ns = 0;
  return {{"sec", ns / 1'000'000'000}, {"nsec", ns % 1'000'000'000}};
}
json vec(const Eigen::Vector3d& v) { return {{"x", v.x()}, {"y", v.y()}, {"z", v.z()}}; }
json quat(const Eigen::Quaterniond& q) { return {{"x", q.x()}, {"y", q.y()}, {"z", q.z()}, {"w", q.w()}}; }
json identity_pose() { return {{"position", vec(Eigen::Vector3d::Zero())}, {"orientation", quat(Eigen::Quaterniond::Identity())}}; }
json rgba(const Eigen::Vector3f& c, double a) { return {{"r", c.x()}, {"g", c.y()}, {"b", c.z()}, {"a", a}}; }

json transform(std::int64_t ns, const char* parent, const std::string& child, const Eigen::Isometry3d& T) {
  return {{"timestamp", stamp(ns)},
          {"parent_frame_id", parent},
          {"child_frame_id", child},
          {"translation", vec(T.translation())},
          {"rotation", quat(Eigen::Quaterniond(T.rotation()).normalized())}};
}

/// ᴼH from ᵁH (Eq. 5).
Eigen::Isometry3d head_in_map(const Gaze& g) {
  Eigen::Isometry3d T_U = Eigen::Isometry3d::Identity();
  T_U.linear() = g.head_orientation.normalized().toRotationMatrix();
  T_U.translation() = g.head_position_cm;
  return frames::pose_O_from_U(T_U);
}

/// Two unit vectors perpendicular to d and to each other.
std::pair<Eigen::Vector3d, Eigen::Vector3d> basis_around(const Eigen::Vector3d& d) {
  const Eigen::Vector3d a = std::abs(d.y()) < 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
  const Eigen::Vector3d u = d.cross(a).normalized();
  return {u, d.cross(u).normalized()};
}

const char kB64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

}  // namespace

const std::array<ChannelInfo, kChannelCount>& channels() {
  static const std::array<ChannelInfo, kChannelCount> c{{
      {ChannelId::cloud, "/fovea/cloud", "foxglove.PointCloud", point_cloud_schema().dump()},
      {ChannelId::scene, "/fovea/gaze", "foxglove.SceneUpdate", scene_update_schema().dump()},
      {ChannelId::transforms, "/tf", "foxglove.FrameTransforms", frame_transforms_schema().dump()},
      {ChannelId::joint_state, "/robot/joint_state", "fovea.JointState", joint_state_schema().dump()},
      {ChannelId::statistics, "/fovea/stats", "fovea.Statistics", statistics_schema().dump()},
  }};
  return c;
}

std::string server_info_json(const std::string& name) {
  return json{{"op", "serverInfo"},
              {"name", name},
              {"capabilities", json::array()},
              {"supportedEncodings", json::array()},
              {"metadata", {{"application", "fovea operator_client"}}}}
      .dump();
}

std::string advertise_json() {
  json list = json::array();
  for (const auto& c : channels())
    list.push_back({{"id", static_cast<std::uint32_t>(c.id)},
                    {"topic", c.topic},
                    {"encoding", "json"},
                    {"schemaName", c.schema_name},
                    {"schema", c.schema},
                    {"schemaEncoding", "jsonschema"}});
  return json{{"op", "advertise"}, {"channels", list}}.dump();
}

std::string status_json(int level, const std::string& message) {
  return json{{"op", "status"}, {"level", level}, {"message", message}}.dump();
}

std::array<std::uint8_t, kMessageHeaderBytes> message_header(std::uint32_t subscription_id, std::uint64_t timestamp_ns) {
  std::array<std::uint8_t, kMessageHeaderBytes> h{};
  h[0] = 0x01;
  for (int i = 0; i < 4; ++i) h[1 + i] = static_cast<std::uint8_t>(subscription_id >> (8 * i));
  for (int i = 0; i < 8; ++i) h[5 + i] = static_cast<std::uint8_t>(timestamp_ns >> (8 * i));
  return h;
}

std::string base64_encode(const std::uint8_t* d, std::size_t n) {
  std::string out((n + 2) / 3 * 4, '=');
  char* o = out.data();
  std::size_t i = 0;
  for (; i + 3 <= n; i += 3, o += 4) {
    const std::uint32_t v = (std::uint32_t(d[i]) << 16) | (std::uint32_t(d[i + 1]) << 8) | d[i + 2];
    o[0] = kB64[v >> 18], o[1] = kB64[(v >> 12) & 63], o[2] = kB64[(v >> 6) & 63], o[3] = kB64[v & 63];
  }
  if (i < n) {
    const std::uint32_t v = (std::uint32_t(d[i]) << 16) | (i + 1 < n ? std::uint32_t(d[i + 1]) << 8 : 0);
    o[0] = kB64[v >> 18], o[1] = kB64[(v >> 12) & 63];
    if (i + 1 < n) o[2] = kB64[(v >> 6) & 63];
  }
  return out;
}

std::string point_cloud_json(const AssembledFrame& f, std::int64_t stamp_ns, std::vector<std::uint8_t>& scratch) {
  std::size_t n = 0;
  for (const auto& r : f.regions)
    if (r) n += r->points.size();
  scratch.resize(n * kPointStride);
  std::uint8_t* o = scratch.data();
  for (std::size_t k = 0; k < f.regions.size(); ++k) {
    if (!f.regions[k]) continue;
    for (const Point& p : f.regions[k]->points) {
      std::memcpy(o, &p.x, 12);  // x, y, z float32 (little-endian host, as the protocol requires)
      o[12] = p.r, o[13] = p.g, o[14] = p.b, o[15] = static_cast<std::uint8_t>(k);
      o += kPointStride;
    }
  }
  json voxels = json::array();  // per region (0 = not sampled): what a viewer sizes splats by
  for (const auto& r : f.regions) voxels.push_back(r ? r->voxel_size_m : 0.0f);
  // The envelope by hand: the data field is the whole message, nlohmann would copy it twice.
  json head = {{"timestamp", stamp(stamp_ns)},
               {"frame_id", "map"},
               {"pose", identity_pose()},
               {"point_stride", kPointStride},
               {"fields", json::array({{{"name", "x"}, {"offset", 0}, {"type", 7}},
                                       {{"name", "y"}, {"offset", 4}, {"type", 7}},
                                       {{"name", "z"}, {"offset", 8}, {"type", 7}},
                                       {{"name", "red"}, {"offset", 12}, {"type", 1}},
                                       {{"name", "green"}, {"offset", 13}, {"type", 1}},
                                       {{"name", "blue"}, {"offset", 14}, {"type", 1}},
                                       {{"name", "region"}, {"offset", 15}, {"type", 1}}})},
               {"frame", f.frame_id},
               {"complete", f.complete},
               {"voxel_size_m", voxels}};
  std::string s = head.dump();
  s.pop_back();  // the closing brace
  s.reserve(s.size() + scratch.size() / 3 * 4 + 16);
  s += ",\"data\":\"";
  s += base64_encode(scratch.data(), scratch.size());
  s += "\"}";
  return s;
}

std::size_t point_cloud_points(const std::string& text) {
  const auto j = json::parse(text);
  const std::string& d = j.at("data").get_ref<const std::string&>();
  std::size_t bytes = d.size() / 4 * 3;
  if (!d.empty() && d.back() == '=') --bytes;
  if (d.size() > 1 && d[d.size() - 2] == '=') --bytes;
  return bytes / j.at("point_stride").get<std::size_t>();
}

double gaze_distance_m(const AssembledFrame& f, const Gaze& gaze_U, double fallback_m) {
  if (f.regions.empty() || !f.regions[0] || f.regions[0]->points.empty()) return fallback_m;
  const Eigen::Vector3f head = frames::point_O_from_U(gaze_U.head_position_cm).cast<float>();
  const Eigen::Vector3f dir = frames::dir_O_from_U(gaze_U.direction).normalized().cast<float>();
  std::vector<float> depth;
  const auto& pts = f.regions[0]->points;
  const std::size_t step = std::max<std::size_t>(1, pts.size() / 4096);  // a median needs no more
  depth.reserve(pts.size() / step + 1);
  for (std::size_t i = 0; i < pts.size(); i += step) {
    const float t = (Eigen::Vector3f(pts[i].x, pts[i].y, pts[i].z) - head).dot(dir);
    if (t > 0) depth.push_back(t);
  }
  if (depth.empty()) return fallback_m;
  std::nth_element(depth.begin(), depth.begin() + depth.size() / 2, depth.end());
  return depth[depth.size() / 2];
}

std::string scene_update_json(const BridgeFrame& f) {
  json entities = json::array();
  if (f.gaze) {
    const Eigen::Vector3d head = frames::point_O_from_U(f.gaze->head_position_cm);
    const Eigen::Vector3d dir = frames::dir_O_from_U(f.gaze->direction).normalized();
    const double d = gaze_distance_m(f.frame, *f.gaze);
    const Eigen::Vector3d at = head + d * dir;
    const auto [u, v] = basis_around(dir);
    const json lifetime = {{"sec", 1}, {"nsec", 0}};  // a stopped stream's gaze fades out
    auto entity = [&](const std::string& id) {
      return json{{"timestamp", stamp(f.stamp_ns)}, {"frame_id", "map"},        {"id", id},
                  {"lifetime", lifetime},           {"frame_locked", false},   {"lines", json::array()},
                  {"spheres", json::array()}};
    };
    json gaze = entity("gaze");
    gaze["lines"].push_back({{"type", 0},
                             {"pose", identity_pose()},
                             {"thickness", 3},
                             {"scale_invariant", true},
                             {"points", json::array({vec(head), vec(at)})},
                             {"color", rgba({1, 1, 1}, 1)},
                             {"colors", json::array()},
                             {"indices", json::array()}});
    const double r = std::max(0.02, 0.01 * d);
    gaze["spheres"].push_back({{"pose", {{"position", vec(at)}, {"orientation", quat(Eigen::Quaterniond::Identity())}}},
                               {"size", vec(Eigen::Vector3d::Constant(r))},
                               {"color", rgba({1, 0.25f, 0.2f}, 1)}});
    entities.push_back(gaze);
    // One ring per region boundary at the gaze distance: the cones of Alg. 1 cut at d.
    json rings = entity("regions");
    const std::size_t boundaries = f.frame.regions.empty() ? 0 : f.frame.regions.size() - 1;
    for (std::size_t k = 0; k < boundaries && k < 5; ++k) {
      const double radius = std::tan(kRetinalRegions[k].outer_deg * M_PI / 180.0) * d;
      json pts = json::array();
      for (int i = 0; i < 48; ++i) {
        const double a = 2 * M_PI * i / 48;
        pts.push_back(vec(at + radius * (std::cos(a) * u + std::sin(a) * v)));
      }
      rings["lines"].push_back({{"type", 1},
                                {"pose", identity_pose()},
                                {"thickness", 2},
                                {"scale_invariant", true},
                                {"points", pts},
                                {"color", rgba(viewer::region_color(k), 0.9)},
                                {"colors", json::array()},
                                {"indices", json::array()}});
    }
    entities.push_back(rings);
  }
  return json{{"deletions", json::array()}, {"entities", entities}}.dump();
}

std::string frame_transforms_json(const BridgeFrame& f) {
  const Eigen::Isometry3d T_map_world = teleop::default_base_in_map();  // world's axes in O
  json ts = json::array({transform(f.stamp_ns, "world", "map", T_map_world.inverse())});
  if (f.gaze) ts.push_back(transform(f.stamp_ns, "map", "head", head_in_map(*f.gaze)));
  if (f.robot) {
    ts.push_back(transform(f.stamp_ns, "map", "robot_base", teleop::default_base_in_map()));
    robot::JointVector q;
    for (int i = 0; i < robot::kPandaJoints; ++i) q[i] = f.robot->q_rad[i];
    const auto fr = robot::panda_frames(q);
    for (std::size_t i = 0; i < fr.size(); ++i) {
      const std::string child = i < 7 ? "panda_link" + std::to_string(i + 1) : i == 7 ? "panda_flange" : "panda_tcp";
      ts.push_back(transform(f.stamp_ns, "robot_base", child, fr[i]));
    }
  }
  return json{{"transforms", ts}}.dump();
}

std::string joint_state_json(const robot::RobotState& s, std::int64_t stamp_ns) {
  json names = json::array();
  for (std::size_t i = 0; i < robot::kJointCount; ++i) names.push_back("panda_joint" + std::to_string(i + 1));
  return json{{"timestamp", stamp(stamp_ns)},
              {"name", names},
              {"position", s.q_rad},
              {"velocity", s.dq_rad_s},
              {"gripper_width_m", s.gripper_width_m},
              {"holding_control", bool(s.flags & robot::state_flags::kHoldingControl)},
              {"watchdog_tripped", bool(s.flags & robot::state_flags::kWatchdogTripped)},
              {"emergency_stop", bool(s.flags & robot::state_flags::kEmergencyStop)}}
      .dump();
}

std::variant<Subscribe, Unsubscribe, std::string> parse_client_op(std::string_view text) {
  const json j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return std::string("not JSON");
  if (!j.is_object() || !j.contains("op") || !j["op"].is_string()) return std::string("no \"op\" string");
  const std::string op = j["op"].get<std::string>();
  auto u32 = [](const json& v) { return v.is_number_unsigned() && v.get<std::uint64_t>() <= 0xffffffffu; };
  if (op == "subscribe") {
    if (!j.contains("subscriptions") || !j["subscriptions"].is_array())
      return std::string("subscribe: \"subscriptions\" must be an array");
    Subscribe s;
    for (const auto& e : j["subscriptions"]) {
      if (!e.is_object() || !e.contains("id") || !e.contains("channelId") || !u32(e["id"]) || !u32(e["channelId"]))
        return std::string("subscribe: each subscription needs unsigned 32-bit \"id\" and \"channelId\"");
      s.subscriptions.emplace_back(e["id"].get<std::uint32_t>(), e["channelId"].get<std::uint32_t>());
    }
    return s;
  }
  if (op == "unsubscribe") {
    if (!j.contains("subscriptionIds") || !j["subscriptionIds"].is_array())
      return std::string("unsubscribe: \"subscriptionIds\" must be an array");
    Unsubscribe u;
    for (const auto& e : j["subscriptionIds"]) {
      if (!u32(e)) return std::string("unsubscribe: subscription ids must be unsigned 32-bit");
      u.subscription_ids.push_back(e.get<std::uint32_t>());
    }
    return u;
  }
  return "unsupported op \"" + op.substr(0, 64) + "\"";
}

}  // namespace fovea::client::bridge
