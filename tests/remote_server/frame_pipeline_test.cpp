// The per-frame pipeline's keep cones (region reuse with lod, docs/LOD.md): the lod selection keeps
// to them, the exact path refuses them (its map is the kept points already). And its parts: the
// fovea's map nodes encoded once (part cache).
#include "fovea/server/frame_pipeline.hpp"

#include <gtest/gtest.h>

#include <filesystem>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/map_source.hpp"
#include "fovea_test_data.hpp"
#include "remote_server/point_multiset.hpp"

namespace fovea::server {
namespace {

TEST(FramePipeline, KeepConesSelectFromTheLodMapAndAreRefusedWithoutIt) {
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const Cloud cloud = load_cloud(path);
  LodMap lod;
  lod.build(cloud);
  const Profile f2 = load_profile(test::source_dir() + "/config/profiles/F2.yaml");
  const LoadedProfile lp{f2, codec::make_codec(f2.codec, "F2")};
  const GazeRay ray{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1)};
  const std::vector<KeepCone> keep = {{ray, 18.0}};
  const double bounds[2] = {18.0, 180.0};
  const std::size_t kept = partition(cloud, ray, bounds).regions[0].size();
  ASSERT_GT(kept, 1000u);
  ASSERT_LT(kept, cloud.size());

  FramePipeline p;
  FrameRequest rq;
  rq.map = cloud;
  rq.ray = ray;
  rq.profile = &lp;
  rq.lod = &lod;
  EXPECT_EQ(p.run(rq).foveated->points_in, cloud.size());
  rq.keep = keep;
  const PipelineFrame& f = p.run(rq);
  EXPECT_EQ(f.foveated->points_in, kept);
  std::uint32_t points = 0;
  for (const auto& r : f.manifest.regions) points += r.points;
  EXPECT_GT(points, 0u);
  EXPECT_TRUE(f.foveated->regions.back().points.empty()) << "nothing beyond 18 deg is kept";

  rq.lod = nullptr;
  try {
    p.run(rq);
    FAIL() << "keep cones without the lod map were accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("keep cones need the lod map"), std::string::npos) << e.what();
  }
}


TEST(FramePipeline, TheStaticMapsPositionSumGivesTheFrameThatSumsTheMap) {
  // The exact path's d0 fallback (no fovea point, no gaze hit) with the static map's sum
  // (MapSnapshot::points_sum, FrameRequest::map_sum): the same d0, manifest and payload bytes.
  FOVEA_REQUIRE_DATA_FILE(path, "pcl/office1.pcd");
  const StaticMapSource source(path, 0.005f);
  const auto snap = source.latest();
  ASSERT_TRUE(snap && snap->points_sum);
  EXPECT_EQ(*snap->points_sum, cloud_position_sum(snap->points));
  const Profile f2 = load_profile(test::source_dir() + "/config/profiles/F2.yaml");
  const LoadedProfile lp{f2, codec::make_codec(f2.codec, "F2")};
  // From far outside the map, looking away from it: an empty fovea cone and no hit.
  const GazeRay ray{Eigen::Vector3d(0, 0, -50), Eigen::Vector3d(0.02, 0.01, -1)};
  FramePipeline summing, given;
  FrameRequest rq;
  rq.map = snap->points;
  rq.ray = ray;
  rq.profile = &lp;
  const PipelineFrame& a = summing.run(rq);
  rq.map_sum = &*snap->points_sum;
  const PipelineFrame& b = given.run(rq);
  ASSERT_EQ(a.foveated->d0.source, D0Source::cloud_centroid);
  EXPECT_EQ(a.manifest.d0_m, b.manifest.d0_m);
  ASSERT_EQ(a.regions.size(), b.regions.size());
  for (std::size_t k = 0; k < a.regions.size(); ++k) EXPECT_EQ(*a.regions[k].payload, *b.regions[k].payload) << "region " << k;
}

// Parts (docs/LOD.md "Parts"): with a part cache, the fovea's map nodes taken whole go out as their
// own envelopes in a `parts` envelope; the frame decodes to the points the frame encoded whole
// decodes to, an identical second frame (and another pipeline on the same cache) finds every part
// cached and gives the same bytes, and a codec that merges points is never split.
class FramePipelineParts : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string path = test::data_dir() + "/pcl/office1.pcd";
    if (!std::filesystem::exists(path)) {
      if (test::data_required()) FAIL() << "required test data missing: " << path;
      GTEST_SKIP() << "test data missing: " << path;
    }
    cloud_ = load_cloud(path);
    lod_.build(cloud_);
    f2_ = load_profile(test::source_dir() + "/config/profiles/F2.yaml");
  }
  FrameRequest request(const LoadedProfile& lp) const {
    FrameRequest rq;
    rq.map = cloud_;
    rq.lod = &lod_;
    rq.ray = GazeRay{Eigen::Vector3d::Zero(), Eigen::Vector3d(0.1, 0.05, 1)};
    rq.profile = &lp;
    return rq;
  }
  static std::vector<std::vector<std::uint8_t>> payloads(const PipelineFrame& f) {
    std::vector<std::vector<std::uint8_t>> v;
    for (const auto& r : f.regions) v.push_back(*r.payload);
    return v;
  }
  static std::vector<test::PointKey> decoded(const std::vector<std::uint8_t>& bytes) {
    const codec::DecodeResult d = codec::decode(bytes);
    EXPECT_TRUE(d.ok) << d.error;
    return test::sorted_points({&d.points});
  }
  // office1's 5 deg fovea holds about 6.8 k points: nodes of 256 points and more give it parts.
  static constexpr std::uint32_t kMinPoints = 256;
  Cloud cloud_;
  LodMap lod_;
  Profile f2_;
};

TEST_F(FramePipelineParts, PartsDecodeToTheWholeRegionsPointsAndHitTheSecondTime) {
  for (const char* name : {"fovea", "raw"}) {
    SCOPED_TRACE(name);
    Profile p = f2_;
    if (std::string(name) == "raw") p.codec = CodecSpec{"raw", {}};
    const LoadedProfile lp{p, codec::make_codec(p.codec, "F2")};
    FramePipeline whole;
    const auto want = payloads(whole.run(request(lp)));
    EXPECT_TRUE(whole.run(request(lp)).foveated->regions[0].parts.empty()) << "no cache: the selection reports no parts";

    const auto cache = std::make_shared<PartCache>(64u << 20, kMinPoints);
    FramePipeline split({}, cache);
    const PipelineFrame& f = split.run(request(lp));
    const FoveatedRegion& fovea = f.foveated->regions[0];
    ASSERT_GE(fovea.parts.size(), 2u);
    ASSERT_EQ(f.regions.size(), want.size());
    EXPECT_EQ(f.regions[0].codec, codec::CodecId::parts);
    EXPECT_EQ(f.regions[0].header.codec_id, static_cast<std::uint8_t>(codec::CodecId::parts));
    EXPECT_EQ(f.regions[0].parts, fovea.parts.size());
    EXPECT_EQ(f.regions[0].parts_cached, 0u);
    EXPECT_EQ(f.regions[0].header.point_count, fovea.points.size());
    EXPECT_EQ(decoded(*f.regions[0].payload), decoded(want[0])) << "the fovea's points, whether split or whole";
    if (std::string(name) == "raw") {
      EXPECT_EQ(decoded(*f.regions[0].payload), test::sorted_points({&fovea.points}));
    }
    for (std::size_t k = 1; k < want.size(); ++k) {
      EXPECT_EQ(f.regions[k].parts, 0u) << "region " << k;
      EXPECT_EQ(f.regions[k].header.codec_id, static_cast<std::uint8_t>(lp.codec->id())) << "region " << k;
      EXPECT_TRUE(*f.regions[k].payload == want[k]) << "sampled region " << k << " is encoded as before";
    }
    const auto first = payloads(f);
    auto s = cache->stats();
    EXPECT_EQ(s.misses, fovea.parts.size());
    EXPECT_EQ(s.hits, 0u);
    EXPECT_EQ(s.entries, fovea.parts.size());
    EXPECT_GT(s.bytes, 0u);

    // The same frame again, and from another operator's pipeline on the same cache: all hits.
    for (int again = 0; again < 2; ++again) {
      FramePipeline other({}, cache);
      FramePipeline& q = again ? other : split;
      const PipelineFrame& g = q.run(request(lp));
      EXPECT_EQ(g.regions[0].parts_cached, g.regions[0].parts) << (again ? "another pipeline" : "the second frame");
      EXPECT_TRUE(payloads(g) == first) << "the same bytes whatever the cache held";
    }
    s = cache->stats();
    EXPECT_EQ(s.misses, fovea.parts.size());
    EXPECT_EQ(s.hits, 2 * fovea.parts.size());
    EXPECT_EQ(s.evictions, 0u);
  }
}

TEST_F(FramePipelineParts, ACodecThatMergesPointsGetsNoParts) {
  Profile p = f2_;
  p.codec = CodecSpec{"fovea", {{"merge", "true"}}};
  const LoadedProfile lp{p, codec::make_codec(p.codec, "F2 merged")};
  ASSERT_FALSE(lp.codec->preserves_count());
  FramePipeline whole;
  const auto want = payloads(whole.run(request(lp)));
  const auto cache = std::make_shared<PartCache>(64u << 20, kMinPoints);
  FramePipeline split({}, cache);
  const PipelineFrame& f = split.run(request(lp));
  ASSERT_FALSE(f.foveated->regions[0].parts.empty()) << "the selection has parts to offer";
  for (const auto& r : f.regions) {
    EXPECT_EQ(r.parts, 0u);
    EXPECT_EQ(r.codec, lp.codec->id());
  }
  EXPECT_TRUE(payloads(f) == want) << "encoded whole, as without a cache";
  EXPECT_EQ(cache->stats().misses + cache->stats().hits, 0u);
}

TEST_F(FramePipelineParts, TheExactPathAndASmallBudgetStillGiveTheSameBytes) {
  const LoadedProfile lp{f2_, codec::make_codec(f2_.codec, "F2")};
  // Exact: no layout, no parts, the bytes of a pipeline without a cache.
  FrameRequest rq = request(lp);
  rq.lod = nullptr;
  FramePipeline whole, split({}, std::make_shared<PartCache>(64u << 20, kMinPoints));
  EXPECT_TRUE(payloads(split.run(rq)) == payloads(whole.run(rq)));
  EXPECT_EQ(split.run(rq).regions[0].parts, 0u);
  // A budget that holds no piece: every part encoded each frame, the bytes as with a large one.
  FramePipeline large({}, std::make_shared<PartCache>(64u << 20, kMinPoints));
  const auto tiny = std::make_shared<PartCache>(16, kMinPoints);
  FramePipeline small({}, tiny);
  const auto want = payloads(large.run(request(lp)));
  for (int i = 0; i < 2; ++i) {
    const PipelineFrame& f = small.run(request(lp));
    EXPECT_GT(f.regions[0].parts, 0u);
    EXPECT_EQ(f.regions[0].parts_cached, 0u);
    EXPECT_TRUE(payloads(f) == want);
  }
  EXPECT_EQ(tiny->stats().entries, 0u);
  EXPECT_EQ(tiny->stats().hits, 0u);
}

}  // namespace
}  // namespace fovea::server
