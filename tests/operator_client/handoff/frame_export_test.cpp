#include "fovea/client/handoff/frame_export.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "fovea/common/cloud_io.hpp"

namespace fovea::client::handoff {
namespace {

namespace fs = std::filesystem;

std::shared_ptr<DecodedRegion> region(std::uint8_t index, Cloud pts) {
  auto r = std::make_shared<DecodedRegion>();
  r->index = index;
  r->points = std::move(pts);
  return r;
}

TEST(FrameExport, PlyHoldsEveryRegionAndPclReadsIt) {
  AssembledFrame f;
  f.frame_id = 77;
  f.regions = {region(0, {{0.5f, -0.25f, 2.f, 200, 100, 50, 255}, {1.f, 2.f, 3.f, 1, 2, 3, 255}}), nullptr,
               region(2, {{-1.f, 0.f, 4.f, 9, 8, 7, 255}})};
  const fs::path dir = fs::temp_directory_path() / ("fovea_export_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string path = (dir / "frame.ply").string();
  write_frame_ply(path, f);
  // The header names the region property for other tools.
  std::ifstream in(path, std::ios::binary);
  std::string header((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(header.find("element vertex 3\n"), std::string::npos);
  EXPECT_NE(header.find("property uchar region\n"), std::string::npos);
  // PCL's own PLY reader (what CloudCompare-like tools see) gets the points back exactly.
  const Cloud back = load_cloud(path);
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back[0], (Point{0.5f, -0.25f, 2.f, 200, 100, 50, 255}));
  EXPECT_EQ(back[1], (Point{1.f, 2.f, 3.f, 1, 2, 3, 255}));
  EXPECT_EQ(back[2], (Point{-1.f, 0.f, 4.f, 9, 8, 7, 255}));
  // Region bytes: the last byte of each 16-byte vertex after the header.
  const std::size_t body = header.find("end_header\n") + 11;
  ASSERT_EQ(header.size(), body + 3 * 16);
  EXPECT_EQ(header[body + 15], 0);
  EXPECT_EQ(header[body + 31], 0);
  EXPECT_EQ(header[body + 47], 2);
  fs::remove_all(dir);
  EXPECT_THROW(write_frame_ply("/nonexistent_dir_fovea/x.ply", f), std::runtime_error);
}

}  // namespace
}  // namespace fovea::client::handoff
