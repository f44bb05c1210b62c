#pragma once
// The Fovea wire protocol, shared by remote_server and operator_client.
//
// Every message is one frame: a 16-byte header, then the payload (integers little-endian).
//   offset size field
//        0    2 magic "FV"
//        2    1 protocol version (kProtocolVersion)
//        3    1 message type (MsgType)
//        4    2 flags (0; reserved)
//        6    2 reserved (0)
//        8    4 payload length in bytes (checked against a maximum before anything is allocated)
//       12    4 CRC-32 (zlib) of header bytes [0, 12) and of the payload
// Frames: head pose and gaze travel in Unreal's frame U (left-handed, z up, centimetres), map
// positions in the remote site's OpenGL world frame O (metres); see fovea/common/frames.hpp.
// Timestamps are int64 nanoseconds of the sender's system clock (Unix epoch).
// Bytes: fovea/common/bytes.hpp (the one little-endian layer and CRC-32 of Fovea).
//
// Adding a message: its struct below, its write/read in messages.cpp, and one row of
// FOVEA_PROTOCOL_MESSAGES (wire type, struct, name, droppable). The enum MsgType, the Message
// variant, to_string, type_of, the decoder's dispatch, the header's check of the type and the write
// queue's drop rule (send_queue.hpp) all come from that row.
#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <variant>
#include <vector>

#include "fovea/common/robot/messages.hpp"

namespace fovea::protocol {

/// Bumped on every change of a message's layout or meaning (2: Welcome carries the per-session
/// stream secret; stream tokens are derived from it. 3: the camera pose message (6, never sent;
/// the pose travels in the frame manifest), Welcome's never-filled intrinsics and capabilities are gone.
/// 4: rate control: the manifest's quality level, rate estimate and per-region "unchanged since",
/// the region_unchanged record and the operator's rate_feedback; later within 4, the capacity
/// probe: a client may attach a probe stream (StreamHello with kProbeStreamIndex), on which the
/// server sends probe_padding trains and the client answers probe_report. A server without it
/// refuses that stream hello and the client streams on without it; a client without it never
/// attaches one and never receives either message).
inline constexpr std::uint8_t kProtocolVersion = 4;
inline constexpr std::size_t kHeaderSize = 16;
inline constexpr std::uint32_t kDefaultMaxPayload = 64u << 20;  ///< 64 MiB
inline constexpr std::size_t kMaxRegions = 16;
/// StreamHello::region_index of the probe stream (rate control's capacity probe, docs/RATE.md).
inline constexpr std::uint8_t kProbeStreamIndex = 255;
/// The largest probe_padding payload a client accepts (its id included).
inline constexpr std::uint32_t kMaxProbePayload = 64u << 10;

using Nonce = std::array<std::uint8_t, 32>;
using Mac = std::array<std::uint8_t, 32>;

/// Client → server, first message on the control session.
struct Hello {
  std::uint16_t version = kProtocolVersion;
  std::string client_name;
  std::uint32_t capabilities = 0;
  std::string requested_profile;  ///< empty = the server's default
};

/// Server → client after a successful hello (and authentication).
struct Welcome {
  std::uint16_t version = kProtocolVersion;
  std::uint64_t session_id = 0;
  std::string server_name;
  std::vector<std::uint16_t> region_ports;  ///< one TCP port per region stream, index = region
  std::string profile;                      ///< profile in force
  std::vector<std::string> profiles;        ///< profiles the client may switch to (the viewer's keys)
  std::int64_t server_time_ns = 0;
  std::array<float, 3> scene_min_m{};       ///< bounding box of the map (O frame), for gaze scripts
  std::array<float, 3> scene_max_m{};
  /// Per-session random secret (256 bits) the region stream tokens are derived from
  /// (fovea/common/protocol/auth.hpp). Travels only on the control session.
  Mac stream_secret{};
};

/// Server → client: prove knowledge of the key: reply HMAC-SHA256(key, "fovea-auth-v1" | nonce | name).
struct AuthChallenge {
  Nonce nonce{};
};
struct AuthResponse {
  Mac mac{};
};

/// Operator gaze: head pose ᵁH (position cm, unit quaternion x y z w) and gaze direction ᵁD, in U.
struct GazeSample {
  std::uint64_t sequence = 0;
  std::int64_t operator_time_ns = 0;
  std::array<double, 3> head_position_cm{};
  std::array<double, 4> head_orientation_xyzw{0, 0, 0, 1};
  std::array<double, 3> gaze_direction{1, 0, 0};
};

/// Remote camera pose ᴼP (camera-to-world, O frame, metres) of the map snapshot a frame was cut
/// from: a field of the frame manifest (no longer a message of its own).
struct CameraPose {
  std::int64_t time_ns = 0;
  std::array<double, 3> position_m{};
  std::array<double, 4> orientation_xyzw{0, 0, 0, 1};
};

struct ProfileSwitch {
  std::string profile;
};

/// NTP-style exchange: t1 client send, t2 server receive, t3 server send (t4 = client receive).
struct ClockPing {
  std::int64_t t1_ns = 0;
};
struct ClockPong {
  std::int64_t t1_ns = 0, t2_ns = 0, t3_ns = 0;
};

/// Header of one encoded region of one frame. `data` is a codec envelope (fovea/common/codec).
struct RegionChunk {
  std::uint64_t frame_id = 0;
  std::uint8_t region_index = 0;
  std::uint8_t region_count = 0;
  std::int64_t capture_time_ns = 0;  ///< server clock, when the map snapshot was taken
  std::int64_t encoded_time_ns = 0;  ///< server clock, when the chunk was ready to send
  std::uint64_t gaze_sequence = 0;   ///< the gaze sample this partition used (0 = none yet)
  std::uint8_t codec_id = 0;
  float voxel_size_m = 0;            ///< 0 for an unsampled region
  std::uint32_t point_count = 0;
  std::vector<std::uint8_t> data;
};

struct RegionSummary {
  std::uint32_t points = 0;
  std::uint32_t bytes = 0;
  float voxel_size_m = 0;
  float inner_deg = 0, outer_deg = 0;
  std::uint64_t unchanged_since = 0;  ///< 0: new this frame; N: the operator's copy from frame N stands (RegionUnchanged)
};

/// Server → client on a region stream, instead of a chunk: the region of frame `since_frame_id` the
/// operator decoded stands for this frame (rate control's region reuse, docs/RATE.md).
struct RegionUnchanged {
  std::uint64_t frame_id = 0;
  std::uint8_t region_index = 0;
  std::uint8_t region_count = 0;
  std::int64_t capture_time_ns = 0;
  std::int64_t encoded_time_ns = 0;
  std::uint64_t gaze_sequence = 0;
  std::uint64_t since_frame_id = 0;
};

/// Operator → server on the control session, a few times a second: what arrived (rate control).
/// Cumulative counters since the session started; the server trusts none of it beyond lowering
/// its estimate (fovea/server/rate/path_estimate.hpp).
struct RateFeedback {
  std::uint64_t received_bytes = 0;   ///< region messages, header included
  std::uint64_t frames_released = 0;
  std::uint64_t frames_complete = 0;
  float m2p_p50_ms = 0;               ///< motion-to-photon p50 since the last feedback; 0: none
  /// The path's capacity from the frames' arrival since the last feedback (DispersionMeter); 0:
  /// none. Optional on the wire (a client that predates it ends the message before it).
  float dispersion_MBps = 0;
};

/// Server → client on the probe stream: a train of padding the client discards, sent at once on a
/// socket the sender does not pace, so that its arrival is spread by the bottleneck's rate.
/// `padding_bytes` zeros follow the id on the wire (at most kMaxProbePayload − 8).
struct ProbePadding {
  std::uint64_t probe_id = 0;
  std::uint32_t padding_bytes = 0;
};

/// Operator → server on the control session, for each probe_padding train: its bytes that arrived
/// after the kernel's receive timestamp `span_start`, and the time from then to the train's last
/// byte. The server bounds both (fovea/server/rate/operator_rate.hpp) and computes the rate.
struct ProbeReport {
  std::uint64_t probe_id = 0;
  std::uint32_t bytes = 0;
  std::int64_t span_ns = 0;
};

/// Server → client on the control session for every frame: what the region streams will carry.
struct FrameManifest {
  std::uint64_t frame_id = 0;
  std::int64_t capture_time_ns = 0;
  std::uint64_t gaze_sequence = 0;
  std::string profile;
  float d0_m = 0;
  std::optional<std::array<float, 3>> gaze_hit_m;  ///< O frame
  std::vector<RegionSummary> regions;
  float partition_ms = 0, sampling_ms = 0, encoding_ms = 0;
  CameraPose camera;  ///< the snapshot's camera
  std::uint8_t quality_level = 0;   ///< rate control's level of this frame (0: the profile exactly)
  float rate_estimate_MBps = 0;     ///< the operator's path estimate; 0: rate control off
};

/// Robot joint-velocity command (operator → server) and joint state (server → every operator):
/// fovea/common/robot/messages.hpp, serialized field by field.
using RobotCommandMsg = robot::RobotCommand;
using RobotStateMsg = robot::RobotState;

/// Operator → server: request (true) or release (false) control of the robot.
struct RobotControl {
  bool acquire = true;
};

/// Free-form statistics as one JSON object (server → client, once a second).
struct Statistics {
  std::string json;
};

enum class ErrorCode : std::uint16_t {
  bad_message = 1,
  version_mismatch = 2,
  auth_failed = 3,
  unknown_profile = 4,
  server_full = 5,
  bad_stream = 6,
  robot_refused = 7,
  internal = 8,
};
struct Error {
  ErrorCode code = ErrorCode::bad_message;
  std::string reason;
};

struct Goodbye {
  std::string reason;
};

/// Client → server, first message on a region stream: binds the socket to a control session.
/// token = stream_token(...) of fovea/common/protocol/auth.hpp: an HMAC of the session's stream
/// secret, keyed by the pre-shared key and bound to the session's auth nonce when authentication is on.
struct StreamHello {
  std::uint64_t session_id = 0;
  std::uint8_t region_index = 0;
  Mac token{};
};

/// The message table: X(wire type, struct, name, droppable). `droppable`: a newer message of the
/// kind makes a queued one stale, so a write queue may drop it (send_queue.hpp). Wire type 6 was
/// the camera pose (protocol 2) and stays unused.
#define FOVEA_PROTOCOL_MESSAGES(X)                   \
  X(1, Hello, hello, false)                          \
  X(2, Welcome, welcome, false)                      \
  X(3, AuthChallenge, auth_challenge, false)         \
  X(4, AuthResponse, auth_response, false)           \
  X(5, GazeSample, gaze_sample, true)                \
  X(7, ProfileSwitch, profile_switch, false)         \
  X(8, ClockPing, clock_ping, true)                  \
  X(9, ClockPong, clock_pong, false)                 \
  X(10, RegionChunk, region_chunk, false)            \
  X(11, FrameManifest, frame_manifest, true)         \
  X(12, RobotCommandMsg, robot_command, true)        \
  X(13, RobotStateMsg, robot_state, true)            \
  X(14, Statistics, statistics, true)                \
  X(15, Error, error, false)                         \
  X(16, Goodbye, goodbye, false)                     \
  X(17, StreamHello, stream_hello, false)            \
  X(18, RobotControl, robot_control, false)          \
  X(19, RegionUnchanged, region_unchanged, false)    \
  X(20, RateFeedback, rate_feedback, true)           \
  X(21, ProbePadding, probe_padding, false)          \
  X(22, ProbeReport, probe_report, true)

enum class MsgType : std::uint8_t {
#define FOVEA_MSG_ENUM(id, T, name, drop) name = id,
  FOVEA_PROTOCOL_MESSAGES(FOVEA_MSG_ENUM)
#undef FOVEA_MSG_ENUM
};

namespace detail {
template <class Void, class... Ts>
struct MessageVariant {
  using type = std::variant<Ts...>;
};
}  // namespace detail
#define FOVEA_MSG_TYPE(id, T, name, drop) , T
using Message = detail::MessageVariant<void FOVEA_PROTOCOL_MESSAGES(FOVEA_MSG_TYPE)>::type;
#undef FOVEA_MSG_TYPE

/// One row of the table.
struct MsgInfo {
  MsgType type;
  const char* name;
  bool droppable;
};
#define FOVEA_MSG_INFO(id, T, name, drop) MsgInfo{MsgType::name, #name, drop},
/// By the Message variant's index.
inline constexpr std::array<MsgInfo, std::variant_size_v<Message>> kMessageTable{{FOVEA_PROTOCOL_MESSAGES(FOVEA_MSG_INFO)}};
#undef FOVEA_MSG_INFO

/// The row of a wire type, or nullptr for a type the table does not have.
const MsgInfo* message_info(std::uint8_t wire_type);
const char* to_string(MsgType t);
inline MsgType type_of(const Message& m) { return kMessageTable[m.index()].type; }

/// Serializes a message into one frame (header + payload).
std::vector<std::uint8_t> encode(const Message& m);

/// Frame prefix for a region chunk whose codec bytes are sent separately (scatter/gather, no copy
/// of `data`): header + chunk fields; the CRC covers the prefix and `data`.
std::vector<std::uint8_t> encode_region_chunk_prefix(const RegionChunk& header_fields, std::span<const std::uint8_t> data);

struct Header {
  MsgType type{};
  std::uint16_t flags = 0;
  std::uint32_t payload_size = 0;
  std::uint32_t crc = 0;
};

/// Parses and checks a 16-byte header: magic, version, known type, reserved bits, payload size
/// <= max_payload. Returns the error reason on failure.
std::variant<Header, std::string> parse_header(std::span<const std::uint8_t> bytes16,
                                               std::uint32_t max_payload = kDefaultMaxPayload);

/// Checks the CRC and decodes the payload. Returns the error reason on failure (never throws on
/// bad bytes; trailing bytes are an error).
std::variant<Message, std::string> decode_payload(const Header& h, std::span<const std::uint8_t> header16,
                                                  std::span<const std::uint8_t> payload);

/// Convenience: decode one complete frame (header + payload, nothing more).
std::variant<Message, std::string> decode_frame(std::span<const std::uint8_t> frame,
                                                std::uint32_t max_payload = kDefaultMaxPayload);

}  // namespace fovea::protocol
