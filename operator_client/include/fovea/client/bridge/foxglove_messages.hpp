#pragma once
// The Foxglove WebSocket protocol (subprotocol foxglove.websocket.v1) as Fovea speaks it: the
// advertised channels with their JSON Schemas, the server's JSON ops, the binary message-data
// header, the messages of each channel (JSON, Foxglove's well-known schemas where one exists) and
// the parser of the client's ops. Pure: no sockets, no logging; thread-safe (no shared state).
//
// Frames: the cloud, the gaze and the regions are in "map" (the map frame O, metres, y up);
// "world" is O turned z-up (x forward = −z_O, y left = −x_O, z up = y_O) for viewers that expect
// z up; "head" is the operator's head (ᴼH, Eq. 5); "robot_base" and "panda_link1".."panda_tcp" the
// remote robot from its joint states.
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/client/sync_buffer.hpp"
#include "fovea/common/robot/messages.hpp"

namespace fovea::client::bridge {

inline constexpr const char* kSubprotocol = "foxglove.websocket.v1";

/// Channel ids as advertised (stable across runs).
enum class ChannelId : std::uint32_t { cloud = 1, scene = 2, transforms = 3, joint_state = 4, statistics = 5 };
inline constexpr std::size_t kChannelCount = 5;

struct ChannelInfo {
  ChannelId id;
  std::string topic, schema_name, schema;  ///< schema: JSON Schema text
};
/// The channels, index = id − 1.
const std::array<ChannelInfo, kChannelCount>& channels();

/// Server ops (text frames).
std::string server_info_json(const std::string& name);
std::string advertise_json();
/// level: 0 info, 1 warning, 2 error.
std::string status_json(int level, const std::string& message);

/// Binary message-data header: opcode 0x01, subscription id (u32 LE), timestamp ns (u64 LE);
/// the message's payload follows it in the same WebSocket frame.
inline constexpr std::size_t kMessageHeaderBytes = 13;
std::array<std::uint8_t, kMessageHeaderBytes> message_header(std::uint32_t subscription_id, std::uint64_t timestamp_ns);

/// A released frame as the bridge keeps it: the regions are shared with the client, no point is
/// copied.
struct BridgeFrame {
  AssembledFrame frame;  ///< points in O, metres
  std::string profile;
  std::size_t points = 0;
  std::optional<Gaze> gaze;                ///< U (the client's head pose and gaze)
  std::optional<robot::RobotState> robot;  ///< latest joint state
  std::int64_t stamp_ns = 0;               ///< system clock when the frame was released
};

/// foxglove.PointCloud: per point x, y, z (float32, O, m), red, green, blue (uint8), region
/// (uint8, the region index, 0 = fovea): kPointStride bytes, data base64. Also (fields Foxglove
/// ignores) the frame id, whether it is complete, and each region's voxel size in metres (0 = not
/// sampled). `scratch` is reused between calls (the packed bytes before base64).
inline constexpr std::size_t kPointStride = 16;
std::string point_cloud_json(const AssembledFrame& f, std::int64_t stamp_ns, std::vector<std::uint8_t>& scratch);
/// The number of points of a foxglove.PointCloud message made by point_cloud_json (for tests).
std::size_t point_cloud_points(const std::string& json);

/// Distance (m) from the head to the gaze point: the median depth along the gaze ray of the
/// fovea's points (region 0), or `fallback_m` when the fovea is empty. O frame.
double gaze_distance_m(const AssembledFrame& f, const Gaze& gaze_U, double fallback_m = 2.0);

/// foxglove.SceneUpdate in "map": the gaze ray (head → gaze point), a sphere at the gaze point and
/// one ring per region boundary (Table II eccentricities, radius tan(e)·d at the gaze distance d),
/// coloured like the viewer's regions. Without a gaze: an update that deletes nothing and shows
/// nothing.
std::string scene_update_json(const BridgeFrame& f);
/// foxglove.FrameTransforms: world → map, map → head (with a gaze), map → robot_base and the
/// robot's joint frames (with a joint state).
std::string frame_transforms_json(const BridgeFrame& f);
/// fovea.JointState (JSON): names, positions (rad), velocities (rad/s), gripper width, flags.
std::string joint_state_json(const robot::RobotState& s, std::int64_t stamp_ns);

/// Client ops (text frames) the bridge understands; everything else is an error for the client.
struct Subscribe {
  std::vector<std::pair<std::uint32_t, std::uint32_t>> subscriptions;  ///< (subscription id, channel id)
};
struct Unsubscribe {
  std::vector<std::uint32_t> subscription_ids;
};
/// Subscribe, Unsubscribe, or a one-line description of what is wrong with `text`.
std::variant<Subscribe, Unsubscribe, std::string> parse_client_op(std::string_view text);

std::string base64_encode(const std::uint8_t* data, std::size_t n);

}  // namespace fovea::client::bridge
