// The Foxglove bridge over real sockets on loopback (Boost.Beast clients): the handshake and the
// advertised channels, subscriptions and message data, latest-wins slots for a client that never
// reads, and bad input (garbage, unknown ops and channels, 1,000 subscriptions) that is dropped
// while a good client keeps receiving.
#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include <spdlog/spdlog.h>

#include "fovea/client/bridge/foxglove_bridge.hpp"
#include "fovea/client/bridge/foxglove_messages.hpp"
#include "fovea/client/net/client.hpp"
#include "fovea/common/error.hpp"

namespace fovea::client::bridge {
namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using nlohmann::json;
using namespace std::chrono_literals;

/// A blocking Foxglove client (what a browser does, minus the browser).
struct WsClient {
  asio::io_context ioc;
  websocket::stream<tcp::socket> ws{ioc};
  std::vector<json> channels;

  explicit WsClient(std::uint16_t port, const char* subprotocol = kSubprotocol) {
    tcp::resolver r(ioc);
    asio::connect(ws.next_layer(), r.resolve("127.0.0.1", std::to_string(port)));
    ws.set_option(websocket::stream_base::decorator([subprotocol](websocket::request_type& req) {
      if (subprotocol) req.set(beast::http::field::sec_websocket_protocol, subprotocol);
    }));
    websocket::response_type res;
    ws.handshake(res, "127.0.0.1", "/");
    EXPECT_EQ(res[beast::http::field::sec_websocket_protocol], kSubprotocol);
    const json info = read_text();
    EXPECT_EQ(info["op"], "serverInfo");
    const json adv = read_text();
    EXPECT_EQ(adv["op"], "advertise");
    channels = adv["channels"].get<std::vector<json>>();
  }
  json read_text() {
    beast::flat_buffer b;
    ws.read(b);
    EXPECT_TRUE(ws.got_text());
    return json::parse(beast::buffers_to_string(b.data()));
  }
  void send(const std::string& s) {
    ws.text(true);
    ws.write(asio::buffer(s));
  }
  void subscribe(std::uint32_t id, std::uint32_t channel) {
    send(json{{"op", "subscribe"}, {"subscriptions", {{{"id", id}, {"channelId", channel}}}}}.dump());
  }
  /// Next binary message: (subscription id, payload); status texts are collected on the way.
  std::pair<std::uint32_t, std::string> read_message(std::vector<json>* statuses = nullptr) {
    for (;;) {
      beast::flat_buffer b;
      ws.read(b);
      const std::string s = beast::buffers_to_string(b.data());
      if (ws.got_text()) {
        if (statuses) statuses->push_back(json::parse(s));
        continue;
      }
      EXPECT_GE(s.size(), kMessageHeaderBytes);
      EXPECT_EQ(static_cast<std::uint8_t>(s[0]), 1);
      std::uint32_t id = 0;
      for (int i = 0; i < 4; ++i) id |= std::uint32_t(static_cast<std::uint8_t>(s[1 + i])) << (8 * i);
      return {id, s.substr(kMessageHeaderBytes)};
    }
  }
};

/// A released frame of `n` points in two regions, its robot state and gaze.
struct FakeFrame {
  AssembledFrame frame;
  FrameOut out;
  explicit FakeFrame(std::size_t n, std::uint64_t id = 1) {
    frame.frame_id = id;
    for (int k = 0; k < 2; ++k) {
      auto r = std::make_shared<DecodedRegion>();
      r->points.resize(n / 2 + (k == 0 ? n % 2 : 0), Point{0, 0, -2, 200, 100, 50, 255});
      frame.regions.push_back(r);
    }
    out.frame = &frame;
    out.points = n;
    out.profile = "F1";
    out.gaze = Gaze{};
    out.robot = robot::RobotState{};
    out.robot->sequence = id;
  }
};

BridgeConfig config(unsigned port) {
  BridgeConfig c;
  c.port = port;
  return c;
}

template <typename F>
bool eventually(F f, std::chrono::milliseconds limit = 5000ms) {
  for (auto t0 = std::chrono::steady_clock::now(); std::chrono::steady_clock::now() - t0 < limit;) {
    if (f()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return f();
}

TEST(FoxgloveBridge, SubscriberReceivesEachChannel) {
  spdlog::set_level(spdlog::level::warn);
  FoxgloveBridge bridge(config(24010));
  WsClient c(24010);
  ASSERT_EQ(c.channels.size(), kChannelCount);
  json sub = {{"op", "subscribe"}, {"subscriptions", json::array()}};  // one op: all at once
  for (std::uint32_t ch = 1; ch <= kChannelCount; ++ch) sub["subscriptions"].push_back({{"id", 100 + ch}, {"channelId", ch}});
  c.send(sub.dump());
  ASSERT_TRUE(eventually([&] {
    // Subscriptions are processed on the bridge thread: publish until the cloud arrives.
    FakeFrame f(1001);
    bridge.publish(f.out);
    return bridge.counters().frames_encoded > 0;
  }));
  bridge.publish_stats(R"({"fps":30.0,"frames":30})");
  std::map<std::uint32_t, std::string> got;
  while (got.size() < kChannelCount) {
    auto [id, payload] = c.read_message();
    got[id] = payload;
  }
  EXPECT_EQ(point_cloud_points(got[101]), 1001u);
  EXPECT_EQ(json::parse(got[102])["entities"][0]["id"], "gaze");
  EXPECT_FALSE(json::parse(got[103])["transforms"].empty());
  EXPECT_EQ(json::parse(got[104])["position"].size(), 7u);
  EXPECT_EQ(json::parse(got[105])["fps"], 30.0);
  EXPECT_GE(bridge.counters().messages_sent, kChannelCount);
  EXPECT_EQ(bridge.counters().bad_input, 0u);
}

TEST(FoxgloveBridge, BadInputIsDroppedAndTheGoodClientKeepsReceiving) {
  spdlog::set_level(spdlog::level::off);
  FoxgloveBridge bridge(config(24020));
  WsClient good(24020);
  good.subscribe(1, 1);
  {  // garbage instead of HTTP
    asio::io_context ioc;
    tcp::socket s(ioc);
    s.connect({asio::ip::make_address("127.0.0.1"), 24020});
    asio::write(s, asio::buffer(std::string("\x16\x03\x01 not http at all\r\n\r\n", 24)));
    char b[256];
    boost::system::error_code ec;
    s.read_some(asio::buffer(b), ec);  // the bridge closes it
    EXPECT_TRUE(ec);
  }
  // A WebSocket without Foxglove's subprotocol is refused at the handshake.
  EXPECT_THROW(WsClient(24020, nullptr), boost::system::system_error);
  WsClient bad(24020);
  bad.send("\x01\x02\x03 garbage");
  bad.send(R"({"op":"callService","serviceId":1})");
  bad.subscribe(5, 999);  // unknown channel
  json many = {{"op", "subscribe"}, {"subscriptions", json::array()}};
  for (int i = 0; i < 1000; ++i) many["subscriptions"].push_back({{"id", 1000 + i}, {"channelId", 1 + i % 5}});
  bad.send(many.dump());
  bad.ws.binary(true);
  bad.ws.write(asio::buffer(std::string("\x01\x00\x00\x00\x00", 5)));
  std::vector<json> statuses;
  for (int i = 0; i < 5; ++i) statuses.push_back(bad.read_text());
  for (const auto& s : statuses) EXPECT_EQ(s["op"], "status");
  EXPECT_NE(statuses[0]["message"].get<std::string>().find("not JSON"), std::string::npos);
  EXPECT_NE(statuses[1]["message"].get<std::string>().find("unsupported op"), std::string::npos);
  EXPECT_NE(statuses[2]["message"].get<std::string>().find("unknown channel 999"), std::string::npos);
  EXPECT_NE(statuses[3]["message"].get<std::string>().find("995 of 1000 subscriptions refused"), std::string::npos)
      << statuses[3]["message"];
  EXPECT_NE(statuses[4]["message"].get<std::string>().find("binary"), std::string::npos);
  EXPECT_GE(bridge.counters().bad_input, 2u + 1 + 1 + 995 + 1);
  // The good client still gets frames (so does the bad one, on its five accepted subscriptions).
  for (std::uint64_t id = 1; id <= 3; ++id) {
    FakeFrame f(64, id);
    bridge.publish(f.out);
    auto [sub, payload] = good.read_message();
    EXPECT_EQ(sub, 1u);
    EXPECT_EQ(point_cloud_points(payload), 64u);
  }
}

TEST(FoxgloveBridge, AClientThatNeverReadsHasOneMessagePerChannelPending) {
  spdlog::set_level(spdlog::level::warn);
  FoxgloveBridge bridge(config(24030));
  WsClient stalled(24030);
  stalled.subscribe(1, 1);
  WsClient reader(24030);
  reader.subscribe(2, 1);
  std::this_thread::sleep_for(100ms);
  // 200 frames of 100k points (2.1 MB of JSON each): far more than the socket buffers hold.
  for (std::uint64_t id = 1; id <= 200; ++id) {
    FakeFrame f(100'000, id);
    bridge.publish(f.out);
    std::this_thread::sleep_for(3ms);  // about the pace at which the bridge encodes them
    if (id % 20 == 0) {
      auto [sub, payload] = reader.read_message();
      EXPECT_EQ(sub, 2u);
    }
  }
  ASSERT_TRUE(eventually([&] { return bridge.counters().frames_in == 200; }));
  const auto c = bridge.counters();
  // The stalled client's slot was overwritten again and again; what was written to it is bounded
  // by the socket buffers, not by the 420 MB offered.
  EXPECT_GT(c.messages_replaced, 50u);
  EXPECT_LE(c.frames_encoded, 200u) << "never more encodings than frames";
  EXPECT_LE(c.messages_sent, c.frames_encoded + 20) << "the stalled client got no more than its socket buffers hold";
  // The reader is still served the newest frames.
  const std::uint64_t sent_before = c.messages_sent;
  FakeFrame last(10, 1000);
  bridge.publish(last.out);
  for (;;) {
    auto [sub, payload] = reader.read_message();
    if (point_cloud_points(payload) == 10u) break;
  }
  EXPECT_GT(bridge.counters().messages_sent, sent_before);
}

TEST(FoxgloveBridge, RefusesAPortInUseAndMissingWebFiles) {
  FoxgloveBridge first(config(24040));
  try {
    FoxgloveBridge second(config(24040));
    FAIL() << "a second bridge on the same port";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("foxglove.port"), std::string::npos) << e.what();
  }
  BridgeConfig w = config(24041);
  w.web_port = 24042;
  w.web_root = "/nonexistent";
  try {
    FoxgloveBridge b(w);
    FAIL() << "no web files";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("foxglove.web_root: no web view in '/nonexistent'"), std::string::npos) << e.what();
  }
}

// A web root holds all four files: beside the page (installed and build trees), or three.js where npm
// put it (the source tree). The tests' own binary (<build>/bin) finds the build tree's copy.
TEST(FoxgloveBridge, FindsTheWebViewInTheInstalledBuildAndSourceLayouts) {
  namespace fs = std::filesystem;
  const fs::path root = fs::temp_directory_path() / ("fovea_web_root_" + std::to_string(::getpid()));
  fs::remove_all(root);
  const auto touch = [](const fs::path& p) {
    fs::create_directories(p.parent_path());
    std::ofstream(p) << "x";
  };
  touch(root / "installed/index.html");
  touch(root / "installed/app.js");
  touch(root / "installed/three.module.js");
  EXPECT_FALSE(holds_web_view((root / "installed").string())) << "three.core.js is missing";
  touch(root / "installed/three.core.js");
  EXPECT_TRUE(holds_web_view((root / "installed").string()));
  touch(root / "source/index.html");
  touch(root / "source/app.js");
  touch(root / "source/node_modules/three/build/three.module.js");
  touch(root / "source/node_modules/three/build/three.core.js");
  EXPECT_TRUE(holds_web_view((root / "source").string()));
  EXPECT_EQ(web_file((root / "source").string(), "three.core.js"),
            (root / "source/node_modules/three/build/three.core.js").string());
  EXPECT_EQ(web_file((root / "source").string(), "app.js"), (root / "source/app.js").string());
  fs::remove_all(root);

  std::error_code ec;
  const fs::path build_web = fs::read_symlink("/proc/self/exe", ec).parent_path().parent_path() / "web";
  if (!holds_web_view(build_web.string())) GTEST_SKIP() << build_web << " not built (npm ci in operator_client/web)";
  EXPECT_EQ(fs::path(find_web_root()), build_web.lexically_normal());
}

}  // namespace
}  // namespace fovea::client::bridge
