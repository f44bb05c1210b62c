// The operator's pipeline thread with region reuse on the multi-resolution map (pipeline.sampling:
// lod, stream.rate_control: auto), both daemons on loopback (ports 13000-13019): when only the
// inner regions are rebuilt, the operator's cloud (reused regions from their own frames, rebuilt
// ones from this frame) holds every map point once.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <tuple>

#include <spdlog/spdlog.h>

#include "fovea/client/net/client.hpp"
#include "fovea/common/frames.hpp"
#include "remote_server/net/loopback_fixture.hpp"
#include "remote_server/point_multiset.hpp"

namespace fovea {
namespace {

/// A slow sweep (2° a second about the vertical) from a point on the office's wall: at 10 frames a
/// second the inner regions are rebuilt every few frames while the outer one, whose threshold is
/// larger, stands for several more.
class Sweep final : public client::GazeSource {
 public:
  std::optional<client::Gaze> at(double t) override {
    const double a = 2.0 * t * std::numbers::pi / 180;
    const Eigen::Vector3d d0 = Eigen::Vector3d(0.1, 0.05, 1).normalized();
    const Eigen::Vector3d d(d0.x() * std::cos(a) + d0.z() * std::sin(a), d0.y(), -d0.x() * std::sin(a) + d0.z() * std::cos(a));
    client::Gaze g;
    g.direction = frames::dir_U_from_O(d);
    return g;
  }
  double rate_hz() const override { return 120; }
  std::string describe() const override { return "sweep"; }
};

using test::sorted_points;

TEST(OperatorPipeline, LodPartialReuseSendsEveryMapPointOnce) {
  spdlog::set_level(spdlog::level::warn);
  const std::string path = test::data_dir() + "/pcl/office1.pcd";
  if (!std::filesystem::exists(path)) {
    if (test::data_required()) FAIL() << "required test data missing: office1.pcd";
    GTEST_SKIP() << "test data missing: office1.pcd";
  }
  // Three unsampled regions, sent raw: the operator's cloud is then map points themselves.
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("fovea_u3_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "U3.yaml") << "name: U3\n"
                                    "acuity: {slope_deg_per_deg: 0.022, mar0_arcmin: 1.0}\n"
                                    "regions:\n"
                                    "  - {name: fovea, eccentricity_deg: [0, 5], sampled: false}\n"
                                    "  - {name: middle, eccentricity_deg: [5, 20], sampled: false}\n"
                                    "  - {name: rest, eccentricity_deg: [20, 180], sampled: false}\n"
                                    "codec: {name: raw}\n";
  const auto map = std::make_shared<server::StaticMapSource>(path, 0.005f, true);
  const auto snap = map->latest();
  ASSERT_TRUE(snap && snap->lod);
  const auto all = sorted_points({&snap->points});

  auto cfg = test::loopback_server_config(13000);
  cfg.profiles_dir = dir.string();
  cfg.profile = "U3";
  cfg.sampling = "lod";
  cfg.rate_control = "auto";
  cfg.frame_rate_hz = 10;  // raw frames of 3.8 MB: well below the rate cap
  std::vector<std::pair<unsigned, std::vector<test::PointKey>>> partial;  // reused regions, the frame's points
  std::size_t frames = 0, complete = 0;
  client::RunSummary sum;
  {
    test::RunningServer s(cfg, map);
    client::Client c(test::loopback_client_config(13000, 4.0), std::make_unique<Sweep>());
    c.set_frame_callback([&](const client::FrameOut& f) {
      ++frames;
      if (!f.frame->complete) return;
      ++complete;
      const unsigned reused = f.frame->reused;
      if (reused == 0 || reused >= f.frame->regions.size() || partial.size() >= 6) return;
      std::vector<const Cloud*> clouds;
      for (const auto& r : f.frame->regions)
        if (r) clouds.push_back(&r->points);
      partial.emplace_back(reused, sorted_points(clouds));
    });
    sum = c.run(false);
  }
  std::filesystem::remove_all(dir);
  ASSERT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
  ASSERT_GE(frames, 20u);
  EXPECT_GE(complete * 10, frames * 9);
  ASSERT_GE(partial.size(), 3u) << "the sweep rebuilds the inner regions while the outer one stands";
  for (const auto& [reused, points] : partial) {
    EXPECT_EQ(points.size(), all.size()) << reused << " region(s) reused: no point missing, none twice";
    EXPECT_TRUE(points == all) << reused << " region(s) reused: the map's points";
  }
}

}  // namespace
}  // namespace fovea
