// The handoff:, viewer: and output.dump_format keys of client.yaml.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "fovea/client/config.hpp"
#include "fovea/common/error.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client {
namespace {

std::string error_of(const std::vector<std::string>& overrides) {
  try {
    load_client_config("", overrides);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(HandoffViewerConfig, ShippedFileHasTheDefaults) {
  const ClientConfig c = load_client_config(test::source_dir() + "/config/client.yaml", {});
  const ClientConfig d;
  EXPECT_TRUE(c.handoff.name.empty());
  EXPECT_EQ(c.handoff.texture_width, d.handoff.texture_width);
  EXPECT_EQ(c.handoff.max_points, d.handoff.max_points);
  EXPECT_EQ(c.viewer.width_px, d.viewer.width_px);
  EXPECT_EQ(c.viewer.up, d.viewer.up);
  EXPECT_EQ(c.viewer.splat_scale, d.viewer.splat_scale);
  EXPECT_FALSE(c.viewer.enabled);
  EXPECT_EQ(c.dump_format, "pcd");
}

TEST(HandoffViewerConfig, OverridesParse) {
  const ClientConfig c =
      load_client_config("", {"handoff.target=shm:fovea_view", "handoff.texture_width=512", "handoff.max_points=100000",
                              "viewer.eye_m=[1, 2, 3]", "viewer.target_m=[1, 2, 2]", "viewer.up=[0, 1, 0]",
                              "viewer.snapshot=out/a.png", "viewer.snapshot_regions=true", "output.dump_format=ply"});
  EXPECT_EQ(c.handoff.name, "fovea_view");
  EXPECT_EQ(c.handoff.texture_width, 512u);
  EXPECT_EQ(c.viewer.eye_m, (std::array<double, 3>{1, 2, 3}));
  EXPECT_TRUE(c.viewer.snapshot_regions);
  EXPECT_TRUE(std::filesystem::path(c.viewer.snapshot).is_absolute());
  EXPECT_EQ(c.dump_format, "ply");
  bool found = false;
  for (const auto& l : describe(c)) found |= l == "handoff.target: shm:fovea_view";
  EXPECT_TRUE(found);
}

TEST(HandoffViewerConfig, BadValuesNameTheKey) {
  EXPECT_NE(error_of({"handoff.target=udp:9"}).find("handoff.target"), std::string::npos);
  EXPECT_NE(error_of({"handoff.target=shm:a b"}).find("handoff.target"), std::string::npos);
  EXPECT_NE(error_of({"handoff.texture_width=0"}).find("texture_width"), std::string::npos);
  EXPECT_NE(error_of({"handoff.colour=1"}).find("colour"), std::string::npos);
  EXPECT_NE(error_of({"viewer.eye_m=[0, 0]"}).find("eye_m"), std::string::npos);
  EXPECT_NE(error_of({"viewer.target_m=[0, 0, 0]"}).find("target_m"), std::string::npos);
  EXPECT_NE(error_of({"viewer.up=[0, 0, 1]"}).find("up"), std::string::npos) << "parallel to the view direction";
  EXPECT_NE(error_of({"viewer.snapshot=a.jpg"}).find("snapshot"), std::string::npos);
  EXPECT_NE(error_of({"viewer.gaze_point=[2, 0.5]"}).find("gaze_point"), std::string::npos);
  EXPECT_NE(error_of({"viewer.min_splat_px=0"}).find("splat"), std::string::npos);
  EXPECT_NE(error_of({"viewer.fullscreen=true"}).find("fullscreen"), std::string::npos);
  EXPECT_NE(error_of({"output.dump_format=xyz"}).find("dump_format"), std::string::npos);
}

}  // namespace
}  // namespace fovea::client
