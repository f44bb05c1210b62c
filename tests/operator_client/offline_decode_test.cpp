#include "fovea/client/offline_decode.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "fovea/common/error.hpp"
#include "fovea/server/oneshot.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client {
namespace {

namespace fs = std::filesystem;

struct Fixture {
  fs::path dir;
  server::OnceSummary once;
};

Fixture run_profile(const std::string& map, const std::string& profile) {
  server::OnceOptions o;
  o.map_path = map;
  o.profile_path = test::source_dir() + "/config/profiles/" + profile + ".yaml";
  o.gaze = {0, 0, 1};
  o.dump_dir = (fs::temp_directory_path() / ("fovea_decode_" + profile + "_" + std::to_string(::getpid()))).string();
  fs::remove_all(o.dump_dir);
  return {o.dump_dir, server::run_once(o)};
}

TEST(OfflineDecode, DecodesAndScoresEveryProfileAgainstTheMap) {
  FOVEA_REQUIRE_DATA_FILE(map, "pcl/five_people.pcd");
  std::map<std::string, double> vd, d1;
  for (const char* profile : {"F0", "F1", "F3", "FREF"}) {
    const Fixture f = run_profile(map, profile);
    DecodeOptions o;
    o.dir = f.dir.string();
    o.reference_path = map;
    o.metrics_out = (f.dir / "metrics.json").string();
    const DecodeSummary s = run_decode(o);
    EXPECT_EQ(s.points, f.once.points_out);
    std::ifstream in(o.metrics_out);
    const auto m = nlohmann::json::parse(in);
    EXPECT_EQ(m["points"], f.once.points_out);
    EXPECT_GT(m["psnr_radius_m"].get<double>(), 0.0);
    ASSERT_TRUE(m["psnr_vd_db"].is_number()) << profile;
    vd[profile] = m["psnr_vd_db"].get<double>();
    d1[profile] = m["psnr_d1_db"].get<double>();
    fs::remove_all(f.dir);
  }
  // More points kept → closer to the reference, in both metrics.
  EXPECT_LT(vd["F0"], vd["F3"]);
  EXPECT_LT(d1["F0"], d1["F3"]);
  EXPECT_LT(d1["F3"], d1["FREF"]);
}

TEST(OfflineDecode, TruncatedOrMissingRegionFileIsAnInputError) {
  FOVEA_REQUIRE_DATA_FILE(map, "pcl/milk_cartoon_all_small_clorox.pcd");
  const Fixture f = run_profile(map, "F2");
  DecodeOptions o;
  o.dir = f.dir.string();
  o.metrics_out = (f.dir / "metrics.json").string();
  const fs::path region = f.dir / "region_1.bin";
  fs::resize_file(region, fs::file_size(region) - 7);
  try {
    run_decode(o);
    FAIL() << "a truncated region decoded";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("region_1.bin"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(o.metrics_out));
  fs::remove(region);
  EXPECT_THROW(run_decode(o), InputError);
  fs::remove(f.dir / "stats.json");
  EXPECT_THROW(run_decode(o), InputError);
  fs::remove_all(f.dir);
}

}  // namespace
}  // namespace fovea::client
