// The server's part cache on loopback (docs/LOD.md "Parts"; ports 11000-11039): with
// pipeline.sampling lod, operators looking at the same place share the fovea's encoded map nodes
// (the server's statistics count hits) and still decode complete frames; region 0 goes out as a
// `parts` envelope that decodes to the chunk's points. With part_cache_mb 0 no frame carries one.
#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <nlohmann/json.hpp>
#include <thread>

#include "fovea/client/net/client.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/frames.hpp"
#include "remote_server/net/hostile_client.hpp"
#include "remote_server/net/loopback_fixture.hpp"

namespace fovea {
namespace {

const Eigen::Vector3d kTarget(0.1, 0.05, 1);

class PartCacheStreaming : public ::testing::Test {
 protected:
  void SetUp() override {
    spdlog::set_level(spdlog::level::warn);
    map_ = test::office_map(/*lod=*/true);
    if (!map_) {
      if (test::data_required()) FAIL() << "required test data missing: office1.pcd";
      GTEST_SKIP() << "test data missing: office1.pcd";
    }
  }
  static server::ServerConfig config(std::uint16_t port, unsigned part_cache_mb) {
    auto cfg = test::loopback_server_config(port);
    cfg.sampling = "lod";
    cfg.part_cache_mb = part_cache_mb;
    cfg.part_min_points = 256;  // office1's 5 deg fovea holds ~6.8 k points: its nodes of >= 256 are parts
    return cfg;
  }

  /// A hand-made operator looking at kTarget that reads region 0's chunks off the wire: their codec
  /// ids (`chunks` of them), whether each decodes to its point count, and the last server
  /// statistics it got on its control connection.
  struct Observed {
    std::vector<std::uint8_t> codec_ids;
    int decoded_whole = 0;
    std::optional<nlohmann::json> stats;
  };
  static Observed observe(std::uint16_t port, int chunks) {
    boost::asio::io_context ioc;
    test::HostileClient h(ioc, port);
    Observed o;
    if (!h.handshake("observer")) {
      ADD_FAILURE() << "observer not welcomed";
      return o;
    }
    const Eigen::Vector3d d = frames::dir_U_from_O(kTarget.normalized());
    h.send(test::HostileClient::gaze(1, {0, 0, 0}, {d.x(), d.y(), d.z()}));
    auto stream = h.stream({h.welcome.session_id, 0, h.token(0)});
    while (static_cast<int>(o.codec_ids.size()) < chunks) {
      auto m = test::read_message(*stream, 5000);
      if (!m) break;
      if (const auto* c = std::get_if<protocol::RegionChunk>(&*m)) {
        o.codec_ids.push_back(c->codec_id);
        const codec::DecodeResult r = codec::decode(c->data);
        o.decoded_whole += r.ok && r.points.size() == c->point_count;
      }
    }
    // Statistics once a second, among the manifests.
    for (int i = 0; i < 400; ++i) {
      auto m = test::read_message(*h.control, 3000);
      if (!m) break;
      if (const auto* st = std::get_if<protocol::Statistics>(&*m)) {
        o.stats = nlohmann::json::parse(st->json);
        if (o.stats->contains("part_cache") && (*o.stats)["part_cache"]["hits"].get<std::uint64_t>() > 0) break;
        if (!o.stats->contains("part_cache")) break;
      }
    }
    return o;
  }

  std::shared_ptr<server::MapSource> map_;
};

TEST_F(PartCacheStreaming, OperatorsLookingAtTheSamePlaceShareTheFoveasParts) {
  test::RunningServer s(config(11000, 64), map_);
  std::vector<client::RunSummary> sums(2);
  std::vector<std::string> summary_lines(2);
  std::vector<std::thread> clients;
  for (int i = 0; i < 2; ++i)
    clients.emplace_back([&, i] {
      auto cc = test::loopback_client_config(11000, 3.0);
      cc.name = "op" + std::to_string(i);
      client::Client c(cc, std::make_unique<test::FixedGaze>(kTarget));
      c.set_stats_callback([&, i](const std::string& line) { summary_lines[i] = line; });
      sums[i] = c.run(false);
    });
  const Observed o = observe(11000, 10);
  for (auto& t : clients) t.join();

  ASSERT_EQ(o.codec_ids.size(), 10u);
  for (const std::uint8_t id : o.codec_ids) EXPECT_EQ(id, static_cast<std::uint8_t>(codec::CodecId::parts));
  EXPECT_EQ(o.decoded_whole, 10) << "every parts envelope decodes to its chunk's point count";
  ASSERT_TRUE(o.stats && o.stats->contains("part_cache")) << "the server's statistics report the cache";
  const auto& pc = (*o.stats)["part_cache"];
  EXPECT_GT(pc["hits"].get<std::uint64_t>(), pc["misses"].get<std::uint64_t>()) << pc.dump();
  EXPECT_GT(pc["bytes"].get<std::uint64_t>(), 0u);
  EXPECT_EQ(pc["budget_bytes"].get<std::uint64_t>(), 64u << 20);
  for (int i = 0; i < 2; ++i) {
    SCOPED_TRACE("op" + std::to_string(i));
    EXPECT_TRUE(sums[i].fatal_error.empty()) << sums[i].fatal_error;
    EXPECT_GE(sums[i].frames, 20u);
    EXPECT_GE(sums[i].complete_frames * 10, sums[i].frames * 9) << "frames decode whole";
    const auto j = nlohmann::json::parse(summary_lines[i]);
    ASSERT_TRUE(j.contains("part_cache") && j["part_cache"].is_object()) << "the summary carries the server's cache";
    EXPECT_GT(j["part_cache"]["hits"].get<std::uint64_t>(), 0u);
  }
}

TEST_F(PartCacheStreaming, WithoutTheCacheNoFrameCarriesParts) {
  test::RunningServer s(config(11020, 0), map_);
  client::RunSummary sum;
  std::thread t([&] {
    client::Client c(test::loopback_client_config(11020, 2.0), std::make_unique<test::FixedGaze>(kTarget));
    sum = c.run(false);
  });
  const Observed o = observe(11020, 10);
  t.join();
  ASSERT_EQ(o.codec_ids.size(), 10u);
  for (const std::uint8_t id : o.codec_ids) EXPECT_EQ(id, static_cast<std::uint8_t>(codec::CodecId::fovea));
  EXPECT_EQ(o.decoded_whole, 10);
  ASSERT_TRUE(o.stats);
  EXPECT_FALSE(o.stats->contains("part_cache")) << o.stats->dump();
  EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
  EXPECT_GE(sum.complete_frames * 10, sum.frames * 9);
  EXPECT_GE(sum.frames, 15u);
}

}  // namespace
}  // namespace fovea
