// The streaming server and --once run the same FramePipeline: for the same map, gaze and profile,
// the region payloads a client receives over the region streams are byte-identical to the
// region_<k>.bin files of the one-shot mode.
#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <filesystem>
#include <fstream>
#include <thread>

#include <spdlog/spdlog.h>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/common/protocol/auth.hpp"
#include "fovea/common/protocol/messages.hpp"
#include "fovea/server/frame_pipeline.hpp"
#include "fovea/server/net/server.hpp"
#include "fovea/server/oneshot.hpp"
#include "fovea_test_data.hpp"
#include "remote_server/net/loopback_fixture.hpp"

namespace fovea {
namespace {

namespace fs = std::filesystem;
using boost::asio::ip::tcp;
using namespace protocol;

Message read_message(tcp::socket& s) {
  std::uint8_t head[kHeaderSize];
  boost::asio::read(s, boost::asio::buffer(head));
  const auto h = std::get<Header>(parse_header(head, 64u << 20));
  std::vector<std::uint8_t> payload(h.payload_size);
  boost::asio::read(s, boost::asio::buffer(payload));
  return std::get<Message>(decode_payload(h, head, payload));
}

std::vector<std::uint8_t> read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// --once's region files against what the daemon streams for the same map, gaze, profile and
/// settings: `sampling`, and with lod the part cache's smallest part (`part_min_points`).
void expect_streamed_equal_to_once(const std::string& sampling, unsigned part_cache_mb, unsigned part_min_points, std::uint16_t port) {
  spdlog::set_level(spdlog::level::warn);
  const std::string map_path = test::data_dir() + "/pcl/office1.pcd";
  if (!fs::exists(map_path)) {
    if (test::data_required()) FAIL() << "required test data missing: " << map_path;
    GTEST_SKIP() << "test data missing: " << map_path;
  }
  const Eigen::Vector3d eye_O(0, 0, 0), gaze_O(0, 0, 1);

  // --once: the regions as files.
  server::OnceOptions o;
  o.map_path = map_path;
  o.profile_path = test::source_dir() + "/config/profiles/F2.yaml";
  o.eye_m = eye_O;
  o.gaze = gaze_O;
  o.dump_dir = (fs::temp_directory_path() / ("fovea_identity_" + std::to_string(::getpid()))).string();
  o.sampling = sampling;
  o.part_cache_mb = part_cache_mb;
  o.part_min_points = part_min_points;
  server::run_once(o);
  std::vector<std::vector<std::uint8_t>> once;
  for (int k = 0; fs::exists(fs::path(o.dump_dir) / ("region_" + std::to_string(k) + ".bin")); ++k)
    once.push_back(read_file(fs::path(o.dump_dir) / ("region_" + std::to_string(k) + ".bin")));
  ASSERT_GE(once.size(), 4u);  // F2: fovea, parafovea, perifovea, near peripheral + remainder
  fs::remove_all(o.dump_dir);

  // The streaming server: the same map, profile and gaze (Unreal frame on the wire).
  auto cfg = test::loopback_server_config(port);
  cfg.profile = "F2";
  cfg.sampling = sampling;
  cfg.part_cache_mb = part_cache_mb;
  cfg.part_min_points = part_min_points;
  test::RunningServer srv(cfg, std::make_shared<server::StaticMapSource>(map_path, o.gaze_hit_radius_m, sampling == "lod"));
  boost::asio::io_context ioc;
  tcp::socket ctl(ioc);
  ctl.connect({boost::asio::ip::address_v4::loopback(), port});
  boost::asio::write(ctl, boost::asio::buffer(encode(Hello{kProtocolVersion, "identity", 0, "F2"})));
  const auto w = std::get<Welcome>(read_message(ctl));
  ASSERT_GE(w.region_ports.size(), once.size());
  GazeSample g;
  g.sequence = 1;
  const Eigen::Vector3d head_U = frames::point_U_from_O(eye_O), dir_U = frames::dir_U_from_O(gaze_O);
  g.head_position_cm = {head_U.x(), head_U.y(), head_U.z()};
  g.gaze_direction = {dir_U.x(), dir_U.y(), dir_U.z()};
  boost::asio::write(ctl, boost::asio::buffer(encode(g)));
  std::vector<std::unique_ptr<tcp::socket>> streams;
  for (std::size_t k = 0; k < once.size(); ++k) {
    auto s = std::make_unique<tcp::socket>(ioc);
    s->connect({boost::asio::ip::address_v4::loopback(), w.region_ports[k]});
    const auto k8 = static_cast<std::uint8_t>(k);
    boost::asio::write(*s, boost::asio::buffer(encode(StreamHello{w.session_id, k8, stream_token({}, {}, w.stream_secret, w.session_id, k8)})));
    streams.push_back(std::move(s));
  }
  for (std::size_t k = 0; k < once.size(); ++k) {
    const auto chunk = std::get<RegionChunk>(read_message(*streams[k]));
    EXPECT_EQ(chunk.region_index, k);
    EXPECT_EQ(chunk.region_count, once.size());
    EXPECT_EQ(chunk.gaze_sequence, 1u);
    EXPECT_EQ(chunk.data.size(), once[k].size()) << "region " << k;
    EXPECT_TRUE(chunk.data == once[k]) << "region " << k << ": the streamed payload differs from --once's";
    if (sampling == "lod" && k == 0) {
      EXPECT_EQ(chunk.codec_id, static_cast<std::uint8_t>(codec::CodecId::parts)) << "the fovea went out as parts";
    }
  }
}

TEST(PipelineIdentity, StreamedRegionsAreByteIdenticalToOnce) { expect_streamed_equal_to_once("exact", 64, 1024, 23200); }

// lod with the part cache (office1's fovea holds ~6.6 k points: nodes of >= 256 points are parts):
// --once's own cache for its one frame gives the daemon's bytes.
TEST(PipelineIdentity, StreamedLodRegionsWithPartsAreByteIdenticalToOnce) { expect_streamed_equal_to_once("lod", 64, 256, 11040); }

TEST(PipelineIdentity, ConcurrentPipelinesEncodeTheSameBytesAsALoneOne) {
  // A pipeline that encodes while others do encodes on its own thread instead of the shared
  // encoders: the payloads must not change. Four pipelines on one encoder pool, several frames each
  // at once (most of them take the inline form), against one pipeline alone.
  const std::string map_path = test::data_dir() + "/pcl/office1.pcd";
  if (!fs::exists(map_path)) {
    if (test::data_required()) FAIL() << "required test data missing: " << map_path;
    GTEST_SKIP() << "test data missing: " << map_path;
  }
  const Cloud map = load_cloud(map_path);
  const std::string profile_path = test::source_dir() + "/config/profiles/F2.yaml";
  const Profile profile = load_profile(profile_path);
  const server::LoadedProfile lp{profile, codec::make_codec(profile.codec, profile_path)};
  const std::vector<GazeRay> gazes = {{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1.0)},
                                      {Eigen::Vector3d::Zero(), Eigen::Vector3d(-0.35, 0.2, 1.0)}};
  WorkerPool pool(2);
  auto request = [&](const GazeRay& ray) {
    server::FrameRequest rq;
    rq.map = map;
    rq.ray = ray;
    rq.profile = &lp;
    return rq;
  };
  std::vector<std::vector<std::vector<std::uint8_t>>> want;  // [gaze][region]
  {
    server::FramePipeline alone(pool.executor());
    for (const GazeRay& g : gazes) {
      const server::PipelineFrame& f = alone.run(request(g));
      want.emplace_back();
      for (const auto& r : f.regions) want.back().push_back(*r.payload);
      ASSERT_GE(want.back().size(), 4u);
    }
  }
  constexpr int kPipelines = 4, kFrames = 6;
  std::vector<int> differing(kPipelines, 0), frames(kPipelines, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < kPipelines; ++t) {
    threads.emplace_back([&, t] {
      server::FramePipeline pipeline(pool.executor());
      for (int i = 0; i < kFrames; ++i) {
        const std::size_t g = static_cast<std::size_t>(i + t) % gazes.size();
        const server::PipelineFrame& f = pipeline.run(request(gazes[g]));
        ++frames[t];
        if (f.regions.size() != want[g].size()) {
          ++differing[t];
          continue;
        }
        for (std::size_t k = 0; k < f.regions.size(); ++k) differing[t] += *f.regions[k].payload != want[g][k];
      }
    });
  }
  for (auto& th : threads) th.join();
  for (int t = 0; t < kPipelines; ++t) {
    EXPECT_EQ(frames[t], kFrames) << "pipeline " << t;
    EXPECT_EQ(differing[t], 0) << "pipeline " << t;
  }
}

}  // namespace
}  // namespace fovea
