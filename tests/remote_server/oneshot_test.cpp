#include "fovea/server/oneshot.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <fstream>
#include <nlohmann/json.hpp>

#include "fovea/common/codec/codec.hpp"
#include "fovea/common/error.hpp"
#include "fovea_test_data.hpp"

namespace fovea::server {
namespace {

namespace fs = std::filesystem;

nlohmann::json read_json(const fs::path& p) {
  std::ifstream in(p);
  return nlohmann::json::parse(in);
}

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("fovea_oneshot_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

TEST(OneShot, EveryProfileOnOffice1OrdersPointsF0F1F2F3Fref) {
  FOVEA_REQUIRE_DATA_FILE(map, "pcl/office1.pcd");
  std::map<std::string, std::size_t> out;
  for (const char* profile : {"F0", "F1", "F2", "F3", "FREF"}) {
    OnceOptions o;
    o.map_path = map;
    o.profile_path = test::source_dir() + "/config/profiles/" + profile + ".yaml";
    o.eye_m = {0, 0, 0};
    o.gaze = {0.1, 0.05, 1};
    o.dump_dir = fresh_dir(profile).string();
    const OnceSummary s = run_once(o);
    EXPECT_EQ(s.points_in, 254456u) << "office1 has 254,456 valid points";
    const auto stats = read_json(fs::path(o.dump_dir) / "stats.json");
    EXPECT_EQ(stats["profile"], profile);
    EXPECT_EQ(stats["points_in"], 254456u);
    EXPECT_EQ(stats["points_out"], s.points_out);
    std::size_t sum_in = 0, sum_out = 0;
    for (const auto& r : stats["regions"]) {
      sum_in += r["points_in"].get<std::size_t>();
      sum_out += r["points_out"].get<std::size_t>();
      const fs::path f = fs::path(o.dump_dir) / ("region_" + std::to_string(r["index"].get<int>()) + ".bin");
      ASSERT_TRUE(fs::exists(f));
      EXPECT_EQ(fs::file_size(f), r["bytes"].get<std::size_t>());
      EXPECT_EQ(r["voxel_size_m"].get<double>() > 0, r["sampled"].get<bool>());
    }
    EXPECT_EQ(sum_in, 254456u);
    EXPECT_EQ(sum_out, s.points_out);
    EXPECT_GT(stats["d0_m"].get<double>(), 0.5);
    EXPECT_EQ(stats["d0_source"], "fovea_centroid");
    out[profile] = s.points_out;
    fs::remove_all(o.dump_dir);
  }
  EXPECT_LT(out["F0"], out["F1"]);
  EXPECT_LT(out["F1"], out["F2"]);
  EXPECT_LE(out["F2"], out["F3"]);
  EXPECT_LT(out["F3"], out["FREF"]);
  EXPECT_EQ(out["FREF"], 254456u);
}

// Issue 20: the same frame through the multi-resolution map: the same partition and d0, points and
// bytes within 10 %, stats.json says which sampling ran.
TEST(OneShot, LodSamplingGivesTheExactPartitionAndNearlyTheSameFrame) {
  FOVEA_REQUIRE_DATA_FILE(map, "pcl/office1.pcd");
  std::map<std::string, nlohmann::json> stats;
  std::map<std::string, OnceSummary> sums;
  for (const char* sampling : {"exact", "lod"}) {
    OnceOptions o;
    o.map_path = map;
    o.profile_path = test::source_dir() + "/config/profiles/F2.yaml";
    o.gaze = {0.1, 0.05, 1};
    o.dump_dir = fresh_dir(std::string("sampling_") + sampling).string();
    o.sampling = sampling;
    sums[sampling] = run_once(o);
    stats[sampling] = read_json(fs::path(o.dump_dir) / "stats.json");
    EXPECT_EQ(stats[sampling]["sampling"], sampling);
    fs::remove_all(o.dump_dir);
  }
  EXPECT_NEAR(stats["lod"]["d0_m"].get<double>(), stats["exact"]["d0_m"].get<double>(), 1e-5);
  for (std::size_t k = 0; k < stats["exact"]["regions"].size(); ++k) {
    EXPECT_EQ(stats["lod"]["regions"][k]["points_in"], stats["exact"]["regions"][k]["points_in"]) << "region " << k;
    const double v = stats["exact"]["regions"][k]["voxel_size_m"].get<double>();
    EXPECT_NEAR(stats["lod"]["regions"][k]["voxel_size_m"].get<double>(), v, 1e-6 * v);  // d0 to a micrometre
  }
  EXPECT_EQ(stats["lod"]["regions"][0]["points_out"], stats["exact"]["regions"][0]["points_out"]);  // the fovea
  EXPECT_NEAR(double(sums["lod"].points_out) / double(sums["exact"].points_out), 1.0, 0.10);
  EXPECT_NEAR(double(sums["lod"].bytes) / double(sums["exact"].bytes), 1.0, 0.10);
  OnceOptions bad;
  bad.map_path = map;
  bad.profile_path = test::source_dir() + "/config/profiles/F2.yaml";
  bad.dump_dir = fresh_dir("sampling_bad").string();
  bad.sampling = "fast";
  EXPECT_THROW(run_once(bad), InputError);
}

TEST(OneShot, DumpPcdWritesDecodedRegionsAndTheMergedCloud) {
  FOVEA_REQUIRE_DATA_FILE(map, "pcl/table_scene_mug_stereo_textured.pcd");
  OnceOptions o;
  o.map_path = map;
  o.profile_path = test::source_dir() + "/config/profiles/F3.yaml";
  o.gaze = {0, 0, 1};
  o.dump_dir = fresh_dir("pcd").string();
  o.dump_pcd = true;
  const OnceSummary s = run_once(o);
  for (int k = 0; k < 6; ++k) EXPECT_TRUE(fs::exists(fs::path(o.dump_dir) / ("region_" + std::to_string(k) + ".pcd")));
  ASSERT_TRUE(fs::exists(fs::path(o.dump_dir) / "all.pcd"));
  std::ifstream all(fs::path(o.dump_dir) / "all.pcd");
  std::string line;
  bool found = false;
  while (std::getline(all, line))
    if (line.rfind("POINTS ", 0) == 0) {
      EXPECT_EQ(std::stoul(line.substr(7)), s.points_out);
      found = true;
      break;
    }
  EXPECT_TRUE(found);
  fs::remove_all(o.dump_dir);
}

TEST(OneShot, EmptyFoveaConeFallsBackToTheRayCastHit) {
  // Four points at (±0.5, ±0.5, 2), 19.5° off the gaze +z: the 5° cone is empty. Each becomes a
  // disc facing the eye; with a 0.9 m radius the gaze ray hits the disc planes at z = 2.25
  // (n·(x − p) = 0 with n ∝ p), so d0 = 2.25 m.
  const fs::path dir = fresh_dir("hit");
  fs::create_directories(dir);
  const std::string map = (dir / "wall.ply").string();
  {
    std::ofstream ply(map);
    ply << "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
           "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
           "0.5 0.5 2 1 2 3\n-0.5 0.5 2 1 2 3\n0.5 -0.5 2 1 2 3\n-0.5 -0.5 2 1 2 3\n";
  }
  OnceOptions o;
  o.map_path = map;
  o.profile_path = test::source_dir() + "/config/profiles/F1.yaml";
  o.gaze = {0, 0, 1};
  o.dump_dir = (dir / "out").string();
  o.gaze_hit_radius_m = 0.9f;
  run_once(o);
  const auto stats = read_json(dir / "out" / "stats.json");
  EXPECT_EQ(stats["d0_source"], "gaze_hit");
  EXPECT_NEAR(stats["d0_m"].get<double>(), 2.25, 1e-4);
  fs::remove_all(dir);
}

TEST(OneShot, BadInputIsAnInputErrorAndLeavesNoStats) {
  FOVEA_REQUIRE_DATA_FILE(map, "pcl/office1.pcd");
  OnceOptions o;
  o.map_path = map;
  o.profile_path = test::source_dir() + "/config/profiles/F2.yaml";
  o.dump_dir = fresh_dir("bad").string();
  o.gaze = {0, 0, 0};
  EXPECT_THROW(run_once(o), InputError);
  o.gaze = {0, 0, 1};
  o.map_path = "/nonexistent.pcd";
  EXPECT_THROW(run_once(o), InputError);
  o.map_path = map;
  o.profile_path = "/nonexistent.yaml";
  EXPECT_THROW(run_once(o), InputError);
  EXPECT_FALSE(fs::exists(fs::path(o.dump_dir) / "stats.json"));
}

}  // namespace
}  // namespace fovea::server
