#include "fovea/common/protocol/messages.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <type_traits>

#include "fovea/common/protocol/validate.hpp"
#include "fovea/common/protocol/wire.hpp"

namespace fovea::protocol {

namespace {

constexpr std::uint8_t kMagic0 = 'F', kMagic1 = 'V';
constexpr std::size_t kMaxListItems = 256;

template <std::size_t N>
void put(ByteWriter& w, const std::array<double, N>& a) {
  for (double v : a) w.f64(v);
}
template <std::size_t N>
void get(ByteReader& r, std::array<double, N>& a) {
  for (double& v : a) v = r.f64();
}

// ---- per-message payloads -------------------------------------------------------------------

/// A region chunk's or record's place in its frame: 1..kMaxRegions regions, the index one of them.
template <class M>
bool check_region_of(ByteReader& r, const M& m, const char* what) {
  if (m.region_count != 0 && m.region_count <= kMaxRegions && m.region_index < m.region_count) return true;
  r.fail(std::string(what) + ": region " + std::to_string(m.region_index) + " of " + std::to_string(m.region_count));
  return false;
}

void write(ByteWriter& w, const Hello& m) {
  w.u16(m.version);
  w.str(m.client_name);
  w.u32(m.capabilities);
  w.str(m.requested_profile);
}
void read(ByteReader& r, Hello& m) {
  m.version = r.u16();
  m.client_name = r.str();
  m.capabilities = r.u32();
  m.requested_profile = r.str();
}

void write(ByteWriter& w, const Welcome& m) {
  w.u16(m.version);
  w.u64(m.session_id);
  w.str(m.server_name);
  w.u8(static_cast<std::uint8_t>(m.region_ports.size()));
  for (auto p : m.region_ports) w.u16(p);
  w.str(m.profile);
  w.u8(static_cast<std::uint8_t>(m.profiles.size()));
  for (const auto& p : m.profiles) w.str(p);
  w.i64(m.server_time_ns);
  for (float v : m.scene_min_m) w.f32(v);
  for (float v : m.scene_max_m) w.f32(v);
  w.bytes(m.stream_secret);
}
void read(ByteReader& r, Welcome& m) {
  m.version = r.u16();
  m.session_id = r.u64();
  m.server_name = r.str();
  const std::uint8_t n = r.u8();
  if (n > kMaxRegions) r.fail("welcome lists " + std::to_string(n) + " region ports, more than " + std::to_string(kMaxRegions));
  for (std::uint8_t i = 0; i < n && r.ok(); ++i) m.region_ports.push_back(r.u16());
  m.profile = r.str();
  const std::uint8_t np = r.u8();
  for (std::uint8_t i = 0; i < np && r.ok(); ++i) m.profiles.push_back(r.str());
  m.server_time_ns = r.i64();
  for (float& v : m.scene_min_m) v = r.f32();
  for (float& v : m.scene_max_m) v = r.f32();
  m.stream_secret = r.fixed<32>();
}

void write(ByteWriter& w, const AuthChallenge& m) { w.bytes(m.nonce); }
void read(ByteReader& r, AuthChallenge& m) { m.nonce = r.fixed<32>(); }
void write(ByteWriter& w, const AuthResponse& m) { w.bytes(m.mac); }
void read(ByteReader& r, AuthResponse& m) { m.mac = r.fixed<32>(); }

void write(ByteWriter& w, const GazeSample& m) {
  w.u64(m.sequence);
  w.i64(m.operator_time_ns);
  put(w, m.head_position_cm);
  put(w, m.head_orientation_xyzw);
  put(w, m.gaze_direction);
}
void read(ByteReader& r, GazeSample& m) {
  m.sequence = r.u64();
  m.operator_time_ns = r.i64();
  get(r, m.head_position_cm);
  get(r, m.head_orientation_xyzw);
  get(r, m.gaze_direction);
  if (!r.ok()) return;
  // Wire-level checks (finite, normalisable); the map-scale checks are the server's (check_gaze).
  if (auto why = check_gaze_values(m)) r.fail("gaze sample: " + *why);
}

void write(ByteWriter& w, const CameraPose& m) {
  w.i64(m.time_ns);
  put(w, m.position_m);
  put(w, m.orientation_xyzw);
}
void read(ByteReader& r, CameraPose& m) {
  m.time_ns = r.i64();
  get(r, m.position_m);
  get(r, m.orientation_xyzw);
}

void write(ByteWriter& w, const ProfileSwitch& m) { w.str(m.profile); }
void read(ByteReader& r, ProfileSwitch& m) { m.profile = r.str(64); }
void write(ByteWriter& w, const ClockPing& m) { w.i64(m.t1_ns); }
void read(ByteReader& r, ClockPing& m) { m.t1_ns = r.i64(); }
void write(ByteWriter& w, const ClockPong& m) {
  w.i64(m.t1_ns);
  w.i64(m.t2_ns);
  w.i64(m.t3_ns);
}
void read(ByteReader& r, ClockPong& m) {
  m.t1_ns = r.i64();
  m.t2_ns = r.i64();
  m.t3_ns = r.i64();
}

void write_chunk_fields(ByteWriter& w, const RegionChunk& m, std::uint32_t data_size) {
  w.u64(m.frame_id);
  w.u8(m.region_index);
  w.u8(m.region_count);
  w.i64(m.capture_time_ns);
  w.i64(m.encoded_time_ns);
  w.u64(m.gaze_sequence);
  w.u8(m.codec_id);
  w.f32(m.voxel_size_m);
  w.u32(m.point_count);
  w.u32(data_size);
}
void write(ByteWriter& w, const RegionChunk& m) {
  write_chunk_fields(w, m, static_cast<std::uint32_t>(m.data.size()));
  w.bytes(m.data);
}
void read(ByteReader& r, RegionChunk& m) {
  m.frame_id = r.u64();
  m.region_index = r.u8();
  m.region_count = r.u8();
  m.capture_time_ns = r.i64();
  m.encoded_time_ns = r.i64();
  m.gaze_sequence = r.u64();
  m.codec_id = r.u8();
  m.voxel_size_m = r.f32();
  m.point_count = r.u32();
  const std::uint32_t n = r.u32();
  if (!r.ok()) return;
  check_region_of(r, m, "region chunk");
  const auto b = r.bytes(n);
  m.data.assign(b.begin(), b.end());
}

void write(ByteWriter& w, const FrameManifest& m) {
  w.u64(m.frame_id);
  w.i64(m.capture_time_ns);
  w.u64(m.gaze_sequence);
  w.str(m.profile);
  w.f32(m.d0_m);
  w.u8(m.gaze_hit_m ? 1 : 0);
  if (m.gaze_hit_m)
    for (float v : *m.gaze_hit_m) w.f32(v);
  w.u8(static_cast<std::uint8_t>(m.regions.size()));
  for (const auto& r : m.regions) {
    w.u32(r.points);
    w.u32(r.bytes);
    w.f32(r.voxel_size_m);
    w.f32(r.inner_deg);
    w.f32(r.outer_deg);
    w.u64(r.unchanged_since);
  }
  w.f32(m.partition_ms);
  w.f32(m.sampling_ms);
  w.f32(m.encoding_ms);
  write(w, m.camera);
  w.u8(m.quality_level);
  w.f32(m.rate_estimate_MBps);
}
void read(ByteReader& r, FrameManifest& m) {
  m.frame_id = r.u64();
  m.capture_time_ns = r.i64();
  m.gaze_sequence = r.u64();
  m.profile = r.str(64);
  m.d0_m = r.f32();
  if (r.u8()) {
    std::array<float, 3> h{};
    for (float& v : h) v = r.f32();
    m.gaze_hit_m = h;
  }
  const std::uint8_t n = r.u8();
  if (n > kMaxRegions) r.fail("frame manifest lists " + std::to_string(n) + " regions");
  for (std::uint8_t i = 0; i < n && r.ok(); ++i) {
    RegionSummary s;
    s.points = r.u32();
    s.bytes = r.u32();
    s.voxel_size_m = r.f32();
    s.inner_deg = r.f32();
    s.outer_deg = r.f32();
    s.unchanged_since = r.u64();
    m.regions.push_back(s);
  }
  m.partition_ms = r.f32();
  m.sampling_ms = r.f32();
  m.encoding_ms = r.f32();
  read(r, m.camera);
  m.quality_level = r.u8();
  m.rate_estimate_MBps = r.f32();
}

void write(ByteWriter& w, const RegionUnchanged& m) {
  w.u64(m.frame_id);
  w.u8(m.region_index);
  w.u8(m.region_count);
  w.i64(m.capture_time_ns);
  w.i64(m.encoded_time_ns);
  w.u64(m.gaze_sequence);
  w.u64(m.since_frame_id);
}
void read(ByteReader& r, RegionUnchanged& m) {
  m.frame_id = r.u64();
  m.region_index = r.u8();
  m.region_count = r.u8();
  m.capture_time_ns = r.i64();
  m.encoded_time_ns = r.i64();
  m.gaze_sequence = r.u64();
  m.since_frame_id = r.u64();
  if (!r.ok()) return;
  if (!check_region_of(r, m, "region unchanged")) return;
  if (m.since_frame_id == 0 || m.since_frame_id >= m.frame_id)
    r.fail("region unchanged: frame " + std::to_string(m.frame_id) + " unchanged since frame " +
           std::to_string(m.since_frame_id));
}

void write(ByteWriter& w, const RateFeedback& m) {
  w.u64(m.received_bytes);
  w.u64(m.frames_released);
  w.u64(m.frames_complete);
  w.f32(m.m2p_p50_ms);
  w.f32(m.dispersion_MBps);
}
void read(ByteReader& r, RateFeedback& m) {
  m.received_bytes = r.u64();
  m.frames_released = r.u64();
  m.frames_complete = r.u64();
  m.m2p_p50_ms = r.f32();
  if (r.remaining() > 0) m.dispersion_MBps = r.f32();
}

void write(ByteWriter& w, const ProbePadding& m) {
  if (m.padding_bytes > kMaxProbePayload - 8) throw std::length_error("probe padding larger than kMaxProbePayload");
  w.u64(m.probe_id);
  w.buffer().resize(w.buffer().size() + m.padding_bytes, 0);
}
void read(ByteReader& r, ProbePadding& m) {
  m.probe_id = r.u64();
  const std::size_t n = r.remaining();
  if (!r.ok()) return;
  if (n > kMaxProbePayload - 8) return r.fail("probe padding: " + std::to_string(n) + " bytes, at most " + std::to_string(kMaxProbePayload - 8));
  r.bytes(n);  // discarded
  m.padding_bytes = static_cast<std::uint32_t>(n);
}

void write(ByteWriter& w, const ProbeReport& m) {
  w.u64(m.probe_id);
  w.u32(m.bytes);
  w.i64(m.span_ns);
}
void read(ByteReader& r, ProbeReport& m) {
  m.probe_id = r.u64();
  m.bytes = r.u32();
  m.span_ns = r.i64();
  if (r.ok() && (m.span_ns <= 0 || m.bytes == 0)) r.fail("probe report: " + std::to_string(m.bytes) + " bytes in " + std::to_string(m.span_ns) + " ns");
}

void write(ByteWriter& w, const RobotCommandMsg& m) {
  w.u64(m.sequence);
  w.i64(m.operator_timestamp_ns);
  put(w, m.joint_velocity_rad_s);
  w.u8(static_cast<std::uint8_t>(m.gripper.mode));
  w.f64(m.gripper.width_m);
  w.u32(m.flags);
}
void read(ByteReader& r, RobotCommandMsg& m) {
  m.sequence = r.u64();
  m.operator_timestamp_ns = r.i64();
  get(r, m.joint_velocity_rad_s);
  const std::uint8_t mode = r.u8();
  if (mode > static_cast<std::uint8_t>(robot::GripperMode::kWidth)) r.fail("robot command: unknown gripper mode " + std::to_string(mode));
  m.gripper.mode = static_cast<robot::GripperMode>(mode);
  m.gripper.width_m = r.f64();
  m.flags = r.u32();
  for (double v : m.joint_velocity_rad_s)
    if (!std::isfinite(v)) r.fail("robot command: joint velocity is not finite");
  if (!std::isfinite(m.gripper.width_m)) r.fail("robot command: gripper width is not finite");
}

void write(ByteWriter& w, const RobotStateMsg& m) {
  w.u64(m.sequence);
  w.i64(m.server_timestamp_ns);
  put(w, m.q_rad);
  put(w, m.dq_rad_s);
  w.f64(m.gripper_width_m);
  w.u32(m.flags);
  w.u32(m.pilot);
  w.u64(m.last_command_sequence);
  w.i64(m.last_command_operator_timestamp_ns);
  for (std::uint64_t v : {m.clamped_count, m.dropped_stale_count, m.dropped_out_of_order_count, m.refused_count,
                          m.watchdog_trip_count})
    w.u64(v);
}
void read(ByteReader& r, RobotStateMsg& m) {
  m.sequence = r.u64();
  m.server_timestamp_ns = r.i64();
  get(r, m.q_rad);
  get(r, m.dq_rad_s);
  m.gripper_width_m = r.f64();
  m.flags = r.u32();
  m.pilot = r.u32();
  m.last_command_sequence = r.u64();
  m.last_command_operator_timestamp_ns = r.i64();
  for (std::uint64_t* v : {&m.clamped_count, &m.dropped_stale_count, &m.dropped_out_of_order_count, &m.refused_count,
                           &m.watchdog_trip_count})
    *v = r.u64();
}

void write(ByteWriter& w, const RobotControl& m) { w.u8(m.acquire ? 1 : 0); }
void read(ByteReader& r, RobotControl& m) {
  const std::uint8_t v = r.u8();
  if (v > 1) r.fail("robot control: flag must be 0 or 1");
  m.acquire = v == 1;
}

void write(ByteWriter& w, const Statistics& m) {
  const std::uint32_t n = static_cast<std::uint32_t>(m.json.size());
  w.u32(n);
  w.bytes({reinterpret_cast<const std::uint8_t*>(m.json.data()), m.json.size()});
}
void read(ByteReader& r, Statistics& m) {
  const std::uint32_t n = r.u32();
  if (n > (1u << 20)) r.fail("statistics larger than 1 MiB");
  const auto b = r.bytes(n);
  m.json.assign(b.begin(), b.end());
}

void write(ByteWriter& w, const Error& m) {
  w.u16(static_cast<std::uint16_t>(m.code));
  w.str(m.reason);
}
void read(ByteReader& r, Error& m) {
  m.code = static_cast<ErrorCode>(r.u16());
  m.reason = r.str();
}
void write(ByteWriter& w, const Goodbye& m) { w.str(m.reason); }
void read(ByteReader& r, Goodbye& m) { m.reason = r.str(); }

void write(ByteWriter& w, const StreamHello& m) {
  w.u64(m.session_id);
  w.u8(m.region_index);
  w.bytes(m.token);
}
void read(ByteReader& r, StreamHello& m) {
  m.session_id = r.u64();
  m.region_index = r.u8();
  m.token = r.fixed<32>();
}

// ---- framing ----------------------------------------------------------------------------------

/// The header's CRC: header bytes [0, 12), then the payload (in one or two parts).
std::uint32_t crc_of(std::span<const std::uint8_t> head12, std::span<const std::uint8_t> a,
                     std::span<const std::uint8_t> b = {}) {
  return bytes::crc32(b, bytes::crc32(a, bytes::crc32(head12)));
}

/// Writes the header for `type` in front of a payload of `size` bytes already at out[16...].
void finish_header(std::vector<std::uint8_t>& out, MsgType type, std::size_t payload_size,
                   std::span<const std::uint8_t> extra = {}) {
  if (payload_size > UINT32_MAX) throw std::length_error("protocol payload larger than 4 GiB");
  std::vector<std::uint8_t> head;
  head.reserve(kHeaderSize);
  ByteWriter w(head);
  w.u8(kMagic0);
  w.u8(kMagic1);
  w.u8(kProtocolVersion);
  w.u8(static_cast<std::uint8_t>(type));
  w.u16(0);  // flags
  w.u16(0);  // reserved
  w.u32(static_cast<std::uint32_t>(payload_size));
  w.u32(crc_of(head, {out.data() + kHeaderSize, out.size() - kHeaderSize}, extra));
  std::copy(head.begin(), head.end(), out.begin());
}

template <typename T>
std::variant<Message, std::string> decode_as(std::span<const std::uint8_t> payload) {
  T m{};
  ByteReader r(payload);
  read(r, m);
  if (!r.ok()) return std::string(to_string(type_of(Message{m}))) + ": " + r.error();
  if (r.remaining() != 0)
    return std::string(to_string(type_of(Message{m}))) + ": " + std::to_string(r.remaining()) + " trailing bytes";
  return Message{std::move(m)};
}

}  // namespace

const MsgInfo* message_info(std::uint8_t wire_type) {
  for (const MsgInfo& i : kMessageTable)
    if (static_cast<std::uint8_t>(i.type) == wire_type) return &i;
  return nullptr;
}

const char* to_string(MsgType t) {
  const MsgInfo* i = message_info(static_cast<std::uint8_t>(t));
  return i ? i->name : "unknown";
}

std::vector<std::uint8_t> encode(const Message& m) {
  std::vector<std::uint8_t> out(kHeaderSize);
  ByteWriter w(out);
  std::visit([&w](const auto& msg) { write(w, msg); }, m);
  finish_header(out, type_of(m), out.size() - kHeaderSize);
  return out;
}

std::vector<std::uint8_t> encode_region_chunk_prefix(const RegionChunk& fields, std::span<const std::uint8_t> data) {
  std::vector<std::uint8_t> out(kHeaderSize);
  ByteWriter w(out);
  write_chunk_fields(w, fields, static_cast<std::uint32_t>(data.size()));
  finish_header(out, MsgType::region_chunk, out.size() - kHeaderSize + data.size(), data);
  return out;
}

std::variant<Header, std::string> parse_header(std::span<const std::uint8_t> b, std::uint32_t max_payload) {
  if (b.size() < kHeaderSize) return std::string("truncated header: ") + std::to_string(b.size()) + " bytes";
  if (b[0] != kMagic0 || b[1] != kMagic1) return std::string("bad magic (not a Fovea peer)");
  if (b[2] != kProtocolVersion)
    return "protocol version " + std::to_string(b[2]) + ", this side speaks " + std::to_string(kProtocolVersion);
  if (!message_info(b[3])) return "unknown message type " + std::to_string(b[3]);
  ByteReader r(b.subspan(3, kHeaderSize - 3));
  Header h;
  h.type = static_cast<MsgType>(r.u8());
  h.flags = r.u16();
  const std::uint16_t reserved = r.u16();
  if (h.flags != 0 || reserved != 0) return std::string("unknown flags or reserved bits set");
  h.payload_size = r.u32();
  h.crc = r.u32();
  if (h.payload_size > max_payload)
    return "payload of " + std::to_string(h.payload_size) + " bytes exceeds the maximum of " + std::to_string(max_payload);
  return h;
}

std::variant<Message, std::string> decode_payload(const Header& h, std::span<const std::uint8_t> header16,
                                                  std::span<const std::uint8_t> payload) {
  if (payload.size() != h.payload_size) return std::string("payload size does not match the header");
  if (crc_of(header16.first(12), payload) != h.crc) return std::string(to_string(h.type)) + ": checksum mismatch";
  switch (h.type) {
#define FOVEA_MSG_DECODE(id, T, name, drop) \
  case MsgType::name: return decode_as<T>(payload);
    FOVEA_PROTOCOL_MESSAGES(FOVEA_MSG_DECODE)
#undef FOVEA_MSG_DECODE
  }
  return std::string("unknown message type");
}

std::variant<Message, std::string> decode_frame(std::span<const std::uint8_t> frame, std::uint32_t max_payload) {
  auto h = parse_header(frame, max_payload);
  if (auto* e = std::get_if<std::string>(&h)) return *e;
  const Header& hd = std::get<Header>(h);
  if (frame.size() - kHeaderSize != hd.payload_size)
    return "frame of " + std::to_string(frame.size()) + " bytes, header says " +
           std::to_string(kHeaderSize + hd.payload_size);
  return decode_payload(hd, frame.first(kHeaderSize), frame.subspan(kHeaderSize));
}

}  // namespace fovea::protocol
