// The per-frame pipeline's keep cones (region reuse with lod, docs/LOD.md): the lod selection keeps
// to them, the exact path refuses them (its map is the kept points already).
#include "fovea/server/frame_pipeline.hpp"

#include <gtest/gtest.h>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"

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

}  // namespace
}  // namespace fovea::server
