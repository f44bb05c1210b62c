// The Foxglove bridge's encoding without a network: channels and schemas, the binary header, the
// PointCloud bytes, the scene and transforms, the client-op parser.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>

#include "fovea/client/bridge/foxglove_messages.hpp"
#include "fovea/common/frames.hpp"

namespace fovea::client::bridge {
namespace {

using nlohmann::json;

std::vector<std::uint8_t> base64_decode(const std::string& s) {
  auto val = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    return c == '+' ? 62 : c == '/' ? 63 : -1;
  };
  std::vector<std::uint8_t> out;
  std::uint32_t acc = 0;
  int bits = 0;
  for (char c : s) {
    const int v = val(c);
    if (v < 0) break;
    acc = (acc << 6) | v, bits += 6;
    if (bits >= 8) out.push_back(static_cast<std::uint8_t>(acc >> (bits -= 8)));
  }
  return out;
}

AssembledFrame frame_with(std::vector<std::size_t> points_per_region) {
  AssembledFrame f;
  f.frame_id = 42;
  f.complete = true;
  for (std::size_t k = 0; k < points_per_region.size(); ++k) {
    auto r = std::make_shared<DecodedRegion>();
    r->index = static_cast<std::uint8_t>(k);
    r->voxel_size_m = 0.01f * k;
    for (std::size_t i = 0; i < points_per_region[k]; ++i)
      r->points.push_back({0.1f * i, -0.5f, 1.0f + k, static_cast<std::uint8_t>(10 + k), 20, 30, 255});
    f.regions.push_back(r);
  }
  return f;
}

TEST(FoxgloveMessages, AdvertisesFiveChannelsWithWellKnownSchemas) {
  const json a = json::parse(advertise_json());
  EXPECT_EQ(a["op"], "advertise");
  ASSERT_EQ(a["channels"].size(), kChannelCount);
  std::map<std::string, std::string> schema_of;
  for (const auto& c : a["channels"]) {
    EXPECT_EQ(c["encoding"], "json");
    EXPECT_EQ(c["schemaEncoding"], "jsonschema");
    const json s = json::parse(c["schema"].get<std::string>());  // the schema is JSON Schema text
    EXPECT_EQ(s["title"], c["schemaName"]);
    schema_of[c["topic"]] = c["schemaName"];
  }
  EXPECT_EQ(schema_of["/fovea/cloud"], "foxglove.PointCloud");
  EXPECT_EQ(schema_of["/fovea/gaze"], "foxglove.SceneUpdate");
  EXPECT_EQ(schema_of["/tf"], "foxglove.FrameTransforms");
  EXPECT_EQ(schema_of["/robot/joint_state"], "fovea.JointState");
  EXPECT_EQ(schema_of["/fovea/stats"], "fovea.Statistics");
  // Foxglove decodes the cloud's bytes from base64 because the schema says so.
  const json pc = json::parse(channels()[0].schema);
  EXPECT_EQ(pc["properties"]["data"]["contentEncoding"], "base64");
  EXPECT_EQ(json::parse(server_info_json("x"))["op"], "serverInfo");
}

TEST(FoxgloveMessages, MessageHeaderIsOpcodeSubscriptionAndTimestampLittleEndian) {
  const auto h = message_header(0x01020304u, 0x1112131415161718ull);
  const std::array<std::uint8_t, 13> want{0x01, 0x04, 0x03, 0x02, 0x01, 0x18, 0x17, 0x16, 0x15, 0x14, 0x13, 0x12, 0x11};
  EXPECT_EQ(h, want);
}

TEST(FoxgloveMessages, Base64MatchesRfc4648Vectors) {
  auto b = [](const std::string& s) { return base64_encode(reinterpret_cast<const std::uint8_t*>(s.data()), s.size()); };
  EXPECT_EQ(b(""), "");
  EXPECT_EQ(b("f"), "Zg==");
  EXPECT_EQ(b("fo"), "Zm8=");
  EXPECT_EQ(b("foo"), "Zm9v");
  EXPECT_EQ(b("foob"), "Zm9vYg==");
  EXPECT_EQ(b("fooba"), "Zm9vYmE=");
  EXPECT_EQ(b("foobar"), "Zm9vYmFy");
}

TEST(FoxgloveMessages, PointCloudCarriesEveryPointWithColourAndRegion) {
  const AssembledFrame f = frame_with({3, 0, 5});
  std::vector<std::uint8_t> scratch;
  const std::string text = point_cloud_json(f, 1'700'000'000'123'456'789, scratch);
  const json j = json::parse(text);
  EXPECT_EQ(j["frame_id"], "map");
  EXPECT_EQ(j["timestamp"]["sec"], 1'700'000'000);
  EXPECT_EQ(j["timestamp"]["nsec"], 123'456'789);
  EXPECT_EQ(j["point_stride"], kPointStride);
  EXPECT_EQ(j["frame"], 42);
  EXPECT_EQ(j["voxel_size_m"].size(), 3u);
  std::map<std::string, std::pair<int, int>> fields;
  for (const auto& fl : j["fields"]) fields[fl["name"]] = {fl["offset"], fl["type"]};
  EXPECT_EQ(fields["x"], std::make_pair(0, 7));
  EXPECT_EQ(fields["z"], std::make_pair(8, 7));
  EXPECT_EQ(fields["red"], std::make_pair(12, 1));
  EXPECT_EQ(fields["region"], std::make_pair(15, 1));
  const auto bytes = base64_decode(j["data"]);
  ASSERT_EQ(bytes.size(), 8 * kPointStride);
  EXPECT_EQ(point_cloud_points(text), 8u);
  // Point 4 is the second point of region 2: x = 0.1, y = -0.5, z = 3, red 12, region 2.
  const std::uint8_t* p = bytes.data() + 4 * kPointStride;
  float xyz[3];
  std::memcpy(xyz, p, 12);
  EXPECT_FLOAT_EQ(xyz[0], 0.1f);
  EXPECT_FLOAT_EQ(xyz[1], -0.5f);
  EXPECT_FLOAT_EQ(xyz[2], 3.0f);
  EXPECT_EQ(p[12], 12);
  EXPECT_EQ(p[13], 20);
  EXPECT_EQ(p[14], 30);
  EXPECT_EQ(p[15], 2);
  EXPECT_EQ(point_cloud_points(point_cloud_json(frame_with({}), 0, scratch)), 0u);
}

BridgeFrame gazing_frame() {
  BridgeFrame b;
  b.frame = frame_with({0, 10, 10, 10, 10});
  // The fovea: points straight ahead (−z in O) at 2.5 m from a head at the origin.
  auto fovea = std::make_shared<DecodedRegion>();
  for (int i = 0; i < 101; ++i) fovea->points.push_back({0.001f * i, 0, -2.5f, 0, 0, 0, 255});
  b.frame.regions[0] = fovea;
  Gaze g;
  g.direction = frames::dir_U_from_O({0, 0, -1});
  b.gaze = g;
  b.stamp_ns = 5'000'000'000;
  return b;
}

TEST(FoxgloveMessages, GazeDistanceIsTheFoveaMedianDepth) {
  const BridgeFrame b = gazing_frame();
  EXPECT_NEAR(gaze_distance_m(b.frame, *b.gaze), 2.5, 1e-5);
  EXPECT_EQ(gaze_distance_m(frame_with({}), *b.gaze, 1.25), 1.25);
}

TEST(FoxgloveMessages, SceneHasTheGazeRayAndOneRingPerRegionBoundary) {
  const json j = json::parse(scene_update_json(gazing_frame()));
  ASSERT_EQ(j["entities"].size(), 2u);
  const json& gaze = j["entities"][0];
  EXPECT_EQ(gaze["id"], "gaze");
  EXPECT_EQ(gaze["frame_id"], "map");
  const json& at = gaze["spheres"][0]["pose"]["position"];
  EXPECT_NEAR(at["z"].get<double>(), -2.5, 1e-5);
  const json& rings = j["entities"][1]["lines"];
  ASSERT_EQ(rings.size(), 4u) << "five regions: four boundaries";
  // The fovea's ring: radius tan(5°)·2.5 m around the gaze point.
  const json& p0 = rings[0]["points"][0];
  const double r = std::hypot(p0["x"].get<double>(), p0["y"].get<double>());
  EXPECT_NEAR(r, std::tan(5 * M_PI / 180) * 2.5, 1e-6);
  EXPECT_EQ(rings[0]["type"], 1) << "LINE_LOOP";
  BridgeFrame none = gazing_frame();
  none.gaze.reset();
  EXPECT_TRUE(json::parse(scene_update_json(none))["entities"].empty());
}

TEST(FoxgloveMessages, TransformsNameTheHeadAndTheRobotsJoints) {
  BridgeFrame b = gazing_frame();
  b.gaze->head_position_cm = {100, 0, 50};  // U: 1 m forward, 0.5 m up
  b.robot = robot::RobotState{};
  const json j = json::parse(frame_transforms_json(b));
  std::map<std::string, json> by_child;
  for (const auto& t : j["transforms"]) by_child[t["child_frame_id"]] = t;
  ASSERT_TRUE(by_child.count("map") && by_child.count("head") && by_child.count("robot_base"));
  EXPECT_TRUE(by_child.count("panda_link7") && by_child.count("panda_tcp"));
  const json& head = by_child["head"]["translation"];
  const Eigen::Vector3d want = frames::point_O_from_U({100, 0, 50});
  EXPECT_NEAR(head["x"].get<double>(), want.x(), 1e-9);
  EXPECT_NEAR(head["y"].get<double>(), want.y(), 1e-9);
  EXPECT_NEAR(head["z"].get<double>(), want.z(), 1e-9);
  EXPECT_EQ(by_child["head"]["parent_frame_id"], "map");
  const json js = json::parse(joint_state_json(*b.robot, 7));
  EXPECT_EQ(js["name"].size(), 7u);
  EXPECT_EQ(js["position"].size(), 7u);
}

TEST(FoxgloveMessages, ClientOpsParseAndBadOnesSayWhy) {
  const auto s = parse_client_op(R"({"op":"subscribe","subscriptions":[{"id":7,"channelId":1},{"id":8,"channelId":5}]})");
  ASSERT_TRUE(std::holds_alternative<Subscribe>(s));
  EXPECT_EQ(std::get<Subscribe>(s).subscriptions, (std::vector<std::pair<std::uint32_t, std::uint32_t>>{{7, 1}, {8, 5}}));
  const auto u = parse_client_op(R"({"op":"unsubscribe","subscriptionIds":[7]})");
  ASSERT_TRUE(std::holds_alternative<Unsubscribe>(u));
  EXPECT_EQ(std::get<Unsubscribe>(u).subscription_ids, std::vector<std::uint32_t>{7});
  auto err = [](const char* t) {
    const auto r = parse_client_op(t);
    return std::holds_alternative<std::string>(r) ? std::get<std::string>(r) : std::string("(accepted)");
  };
  EXPECT_EQ(err("\x01\x02garbage"), "not JSON");
  EXPECT_EQ(err("[1,2]"), "no \"op\" string");
  EXPECT_EQ(err(R"({"op":"advertise","channels":[]})"), "unsupported op \"advertise\"");
  EXPECT_NE(err(R"({"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]})").find("unsigned 32-bit"), std::string::npos);
  EXPECT_NE(err(R"({"op":"subscribe","subscriptions":[{"id":4294967296,"channelId":1}]})").find("unsigned 32-bit"),
            std::string::npos);
  EXPECT_NE(err(R"({"op":"subscribe"})").find("must be an array"), std::string::npos);
  EXPECT_NE(err(R"({"op":"unsubscribe","subscriptionIds":["a"]})").find("unsigned 32-bit"), std::string::npos);
}

}  // namespace
}  // namespace fovea::client::bridge
