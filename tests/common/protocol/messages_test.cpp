#include "fovea/common/protocol/messages.hpp"

#include <gtest/gtest.h>

#include <random>
#include <set>

#include "fovea/common/bytes.hpp"

namespace fovea::protocol {
namespace {

std::vector<Message> samples() {
  Welcome w;
  w.session_id = 0x1122334455667788ull;
  w.server_name = "remote-1";
  w.region_ports = {47801, 47802, 47803};
  w.profile = "F2";
  w.profiles = {"F0", "F1", "F2", "F3", "FREF"};
  w.server_time_ns = 1'700'000'000'000'000'000;
  w.scene_min_m = {-1, -2, 0.5f};
  w.scene_max_m = {1, 2, 6};
  for (std::size_t i = 0; i < 32; ++i) w.stream_secret[i] = static_cast<std::uint8_t>(0xA0 + i);
  AuthChallenge ch;
  for (std::size_t i = 0; i < 32; ++i) ch.nonce[i] = static_cast<std::uint8_t>(i * 7);
  AuthResponse ar;
  ar.mac[31] = 9;
  GazeSample g{42, -5, {1.5, -2.5, 170}, {0, 0, 0.7071, 0.7071}, {1, 0.1, -0.2}};
  CameraPose cp{77, {0.1, 0.2, 0.3}, {0, 1, 0, 0}};
  RegionChunk rc;
  rc.frame_id = 9;
  rc.region_index = 2;
  rc.region_count = 5;
  rc.capture_time_ns = 123;
  rc.encoded_time_ns = 456;
  rc.gaze_sequence = 41;
  rc.codec_id = 4;
  rc.voxel_size_m = 0.0123f;
  rc.point_count = 3;
  rc.data = {1, 2, 3, 4, 5};
  FrameManifest fm;
  fm.frame_id = 9;
  fm.capture_time_ns = 123;
  fm.gaze_sequence = 41;
  fm.profile = "F3";
  fm.d0_m = 2.5f;
  fm.gaze_hit_m = std::array<float, 3>{0.1f, 0.2f, 2.5f};
  fm.regions = {{100, 2000, 0, 0, 5, 0}, {50, 0, 0.004f, 5, 8, 7}};
  fm.quality_level = 3;
  fm.rate_estimate_MBps = 2.25f;
  fm.partition_ms = 1;
  fm.sampling_ms = 3;
  fm.encoding_ms = 2;
  fm.camera = cp;
  RobotCommandMsg cmd;
  cmd.sequence = 7;
  cmd.operator_timestamp_ns = 8;
  cmd.joint_velocity_rad_s = {0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7};
  cmd.gripper = {robot::GripperMode::kWidth, 0.04};
  cmd.flags = 2;
  RobotStateMsg st;
  st.sequence = 3;
  st.server_timestamp_ns = 4;
  st.q_rad = {1, 2, 3, 4, 5, 6, 7};
  st.dq_rad_s = {0, 0, 0, 0, 0, 0, 0.1};
  st.gripper_width_m = 0.08;
  st.flags = 5;
  st.pilot = 9;
  st.last_command_sequence = 7;
  st.last_command_operator_timestamp_ns = 8;
  st.clamped_count = 1;
  st.watchdog_trip_count = 2;
  StreamHello sh{0x1122334455667788ull, 3, {}};
  sh.token[0] = 0xAB;
  return {Hello{1, "operator-a", 3, "F1"},
          w,
          ch,
          ar,
          g,
          ProfileSwitch{"FREF"},
          ClockPing{11},
          ClockPong{11, 12, 13},
          rc,
          fm,
          cmd,
          st,
          Statistics{R"({"fps":30})"},
          Error{ErrorCode::auth_failed, "bad key"},
          Goodbye{"bye"},
          sh,
          RobotControl{false},
          RegionUnchanged{9, 3, 5, 123, 456, 41, 7},
          RateFeedback{123456789, 300, 290, 42.5f, 7.25f},
          ProbePadding{77, 1000},
          ProbeReport{77, 12000, 1'500'000}};
}

TEST(Protocol, EveryMessageRoundTrips) {
  const auto all = samples();
  EXPECT_EQ(all.size(), std::variant_size_v<Message>) << "a message type has no round-trip sample";
  for (const Message& m : all) {
    SCOPED_TRACE(to_string(type_of(m)));
    const auto bytes = encode(m);
    auto decoded = decode_frame(bytes);
    ASSERT_TRUE(std::holds_alternative<Message>(decoded)) << std::get<std::string>(decoded);
    const Message& back = std::get<Message>(decoded);
    EXPECT_EQ(type_of(back), type_of(m));
    EXPECT_EQ(encode(back), bytes);  // every field survived
  }
}

TEST(Protocol, FieldsSurviveExactly) {
  const auto bytes = encode(samples()[4]);
  const auto g = std::get<GazeSample>(std::get<Message>(decode_frame(bytes)));
  EXPECT_EQ(g.sequence, 42u);
  EXPECT_EQ(g.operator_time_ns, -5);
  EXPECT_EQ(g.head_position_cm[2], 170);
  EXPECT_EQ(g.gaze_direction[1], 0.1);
  const auto w = std::get<Welcome>(std::get<Message>(decode_frame(encode(samples()[1]))));
  EXPECT_EQ(w.region_ports.size(), 3u);
  EXPECT_EQ(w.region_ports[2], 47803);
  EXPECT_EQ(w.profiles.back(), "FREF");
  EXPECT_EQ(w.profile, "F2");
  EXPECT_EQ(w.stream_secret[31], 0xA0 + 31);
  EXPECT_EQ(w.version, 4) << "protocol 4: rate control's manifest fields and messages";
  const auto fm = std::get<FrameManifest>(std::get<Message>(decode_frame(encode(samples()[9]))));
  EXPECT_EQ(fm.camera.time_ns, 77);
  EXPECT_EQ(fm.camera.orientation_xyzw[1], 1);
  EXPECT_EQ(fm.quality_level, 3);
  EXPECT_EQ(fm.rate_estimate_MBps, 2.25f);
  EXPECT_EQ(fm.regions[1].unchanged_since, 7u);
  const auto ru = std::get<RegionUnchanged>(std::get<Message>(decode_frame(encode(samples()[17]))));
  EXPECT_EQ(ru.since_frame_id, 7u);
  EXPECT_EQ(ru.region_index, 3);
  const auto fb = std::get<RateFeedback>(std::get<Message>(decode_frame(encode(samples()[18]))));
  EXPECT_EQ(fb.received_bytes, 123456789u);
  EXPECT_EQ(fb.m2p_p50_ms, 42.5f);
  EXPECT_EQ(fb.dispersion_MBps, 7.25f);
}

// A frame whose payload was cut or extended by hand, with its header's length and CRC made to fit.
std::vector<std::uint8_t> with_length_and_crc(std::vector<std::uint8_t> b) {
  const auto len = static_cast<std::uint32_t>(b.size() - 16);
  for (int i = 0; i < 4; ++i) b[8 + i] = static_cast<std::uint8_t>(len >> (8 * i));
  std::vector<std::uint8_t> covered(b.begin(), b.begin() + 12);
  covered.insert(covered.end(), b.begin() + 16, b.end());
  const std::uint32_t crc = bytes::crc32(covered);
  for (int i = 0; i < 4; ++i) b[12 + i] = static_cast<std::uint8_t>(crc >> (8 * i));
  return b;
}

// A client that predates the dispersion measure ends rate_feedback after the latency: it decodes
// with no measure; a message cut inside the measure is refused.
TEST(Protocol, RateFeedbackWithoutTheDispersionMeasureDecodes) {
  auto frame_without = [](std::size_t cut) {
    auto b = encode(RateFeedback{5, 4, 3, 2.5f, 9.0f});
    b.resize(b.size() - cut);
    return decode_frame(with_length_and_crc(std::move(b)));
  };
  const auto old = frame_without(4);
  ASSERT_TRUE(std::holds_alternative<Message>(old)) << std::get<std::string>(old);
  const auto fb = std::get<RateFeedback>(std::get<Message>(old));
  EXPECT_EQ(fb.frames_complete, 3u);
  EXPECT_EQ(fb.dispersion_MBps, 0.0f);
  EXPECT_TRUE(std::holds_alternative<std::string>(frame_without(2)));
}

// The capacity probe's records: a train's padding is counted, not kept; one longer than the
// client's bound, or a report of no bytes or no time, is refused with a reason.
TEST(Protocol, ProbeRecordsAreBoundedAndAReportNeedsBytesAndTime) {
  const auto pp = std::get<ProbePadding>(std::get<Message>(decode_frame(encode(ProbePadding{5, 14000}))));
  EXPECT_EQ(pp.probe_id, 5u);
  EXPECT_EQ(pp.padding_bytes, 14000u);
  const auto pr = std::get<ProbeReport>(std::get<Message>(decode_frame(encode(samples()[20]))));
  EXPECT_EQ(pr.bytes, 12000u);
  EXPECT_EQ(pr.span_ns, 1'500'000);
  EXPECT_THROW(encode(ProbePadding{5, kMaxProbePayload}), std::length_error);
  // A hostile server's train one byte over the bound: built by hand, refused by the decoder.
  std::vector<std::uint8_t> over = encode(ProbePadding{5, kMaxProbePayload - 8});
  over.push_back(0);
  const auto d = decode_frame(with_length_and_crc(std::move(over)));
  ASSERT_TRUE(std::holds_alternative<std::string>(d));
  EXPECT_NE(std::get<std::string>(d).find("probe padding"), std::string::npos) << std::get<std::string>(d);
  for (const ProbeReport& bad : {ProbeReport{1, 0, 1000}, ProbeReport{1, 1000, 0}, ProbeReport{1, 1000, -5}}) {
    const auto b = decode_frame(encode(bad));
    ASSERT_TRUE(std::holds_alternative<std::string>(b));
    EXPECT_NE(std::get<std::string>(b).find("probe report"), std::string::npos) << std::get<std::string>(b);
  }
}

TEST(Protocol, AnUnchangedRecordMustPointBackAndFitItsRegions) {
  for (const RegionUnchanged& bad : {RegionUnchanged{9, 5, 5, 0, 0, 0, 7}, RegionUnchanged{9, 0, 0, 0, 0, 0, 7},
                                     RegionUnchanged{9, 1, 5, 0, 0, 0, 9}, RegionUnchanged{9, 1, 5, 0, 0, 0, 0}}) {
    const auto d = decode_frame(encode(bad));
    ASSERT_TRUE(std::holds_alternative<std::string>(d));
    EXPECT_NE(std::get<std::string>(d).find("region unchanged"), std::string::npos) << std::get<std::string>(d);
  }
}

TEST(Messages, TheTableNamesEveryTypeOnceAndTheHeaderChecksIt) {
  std::set<int> seen;
  for (std::size_t i = 0; i < kMessageTable.size(); ++i) {
    const MsgInfo& row = kMessageTable[i];
    EXPECT_TRUE(seen.insert(static_cast<int>(row.type)).second) << row.name;
    EXPECT_EQ(message_info(static_cast<std::uint8_t>(row.type)), &row);
    EXPECT_STREQ(to_string(row.type), row.name);
  }
  for (const Message& m : samples()) EXPECT_EQ(&kMessageTable[m.index()], message_info(static_cast<std::uint8_t>(type_of(m))));
  // A type the table lacks (6 was the camera pose) is refused by the header check.
  std::vector<std::uint8_t> f = encode(ClockPing{1});
  for (std::uint8_t t : {0, 6, 23, 255}) {
    f[3] = t;
    const auto h = parse_header(f);
    ASSERT_TRUE(std::holds_alternative<std::string>(h)) << int(t);
    EXPECT_EQ(std::get<std::string>(h), "unknown message type " + std::to_string(t));
  }
}

TEST(Messages, HeaderBytesAreTheDocumentedLayout) {
  // Magic, version, type, flags, reserved, payload size, zlib CRC-32 of header[0,12) + payload.
  const std::vector<std::uint8_t> want = {0x46, 0x56, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00, 0x08, 0x00, 0x00, 0x00,
                                          0x55, 0xa6, 0xc2, 0x56, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01};
  EXPECT_EQ(encode(ClockPing{0x0102030405060708}), want);
}

TEST(Protocol, RegionChunkPrefixMatchesTheWholeFrame) {
  const RegionChunk rc = std::get<RegionChunk>(samples()[8]);
  auto prefix = encode_region_chunk_prefix(rc, rc.data);
  prefix.insert(prefix.end(), rc.data.begin(), rc.data.end());
  EXPECT_EQ(prefix, encode(rc));
}

std::string error_of(const std::vector<std::uint8_t>& bytes, std::uint32_t max = kDefaultMaxPayload) {
  auto r = decode_frame(bytes, max);
  return std::holds_alternative<std::string>(r) ? std::get<std::string>(r) : "";
}

TEST(Protocol, TruncatedFramesAreRejectedWithAReason) {
  for (const Message& m : samples()) {
    const auto bytes = encode(m);
    for (std::size_t n = 0; n < bytes.size(); n += 1 + bytes.size() / 13) {
      const std::vector<std::uint8_t> cut(bytes.begin(), bytes.begin() + static_cast<long>(n));
      EXPECT_FALSE(error_of(cut).empty()) << to_string(type_of(m)) << " truncated to " << n;
    }
  }
}

TEST(Protocol, CorruptWrongVersionOversizedAndGarbageAreRejected) {
  auto bytes = encode(samples()[4]);
  auto v = bytes;
  v[2] = 9;
  EXPECT_NE(error_of(v).find("protocol version 9"), std::string::npos) << error_of(v);
  auto flip = bytes;
  flip[30] ^= 1;
  EXPECT_NE(error_of(flip).find("checksum"), std::string::npos);
  auto type = bytes;
  type[3] = 200;
  EXPECT_NE(error_of(type).find("unknown message type"), std::string::npos);
  EXPECT_NE(error_of(bytes, 10).find("exceeds the maximum"), std::string::npos);
  std::mt19937 rng(5);
  for (int i = 0; i < 200; ++i) {
    std::vector<std::uint8_t> junk(1 + rng() % 100);
    for (auto& b : junk) b = static_cast<std::uint8_t>(rng());
    EXPECT_FALSE(error_of(junk).empty());
  }
  EXPECT_NE(error_of({'G', 'E', 'T', ' ', '/', ' ', 'H', 'T', 'T', 'P', '/', '1', '.', '1', '\r', '\n'}).find("magic"),
            std::string::npos);
}

TEST(Protocol, SemanticallyInvalidPayloadsAreRejected) {
  GazeSample g;
  g.gaze_direction = {0, 0, 0};
  EXPECT_NE(error_of(encode(g)).find("zero vector"), std::string::npos);
  g.gaze_direction = {std::nan(""), 0, 1};
  EXPECT_NE(error_of(encode(g)).find("not finite"), std::string::npos);
  g.gaze_direction = {1e200, 0, 0};  // normalisable: the map-scale checks are the server's
  EXPECT_EQ(error_of(encode(g)), "");
  g.head_orientation_xyzw = {0, 0, 0, 0};
  EXPECT_NE(error_of(encode(g)).find("zero quaternion"), std::string::npos);
  RegionChunk rc;
  rc.region_index = 3;
  rc.region_count = 2;
  EXPECT_NE(error_of(encode(rc)).find("region 3 of 2"), std::string::npos);
  RobotCommandMsg cmd;
  cmd.joint_velocity_rad_s[3] = std::numeric_limits<double>::infinity();
  EXPECT_NE(error_of(encode(cmd)).find("not finite"), std::string::npos);
  // Trailing bytes after a valid payload (with a recomputed header) are an error too.
  auto bytes = encode(ClockPing{1});
  bytes.push_back(0);
  EXPECT_FALSE(error_of(bytes).empty());
}

}  // namespace
}  // namespace fovea::protocol
