#include "fovea/common/profile_io.hpp"

#include <gtest/gtest.h>

#include "fovea/common/error.hpp"
#include "fovea_test_data.hpp"

namespace fovea {
namespace {

std::string profile_path(const std::string& name) { return test::source_dir() + "/config/profiles/" + name + ".yaml"; }

std::string error_of(const std::string& yaml) {
  try {
    parse_profile(yaml, "p.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(Profiles, ShippedProfilesFollowSection42) {
  const Profile f0 = load_profile(profile_path("F0"));
  ASSERT_EQ(f0.regions.size(), 1u);
  EXPECT_TRUE(f0.regions[0].sampled);
  EXPECT_EQ(f0.regions[0].voxel_eccentricity_deg, 18);

  const Profile f1 = load_profile(profile_path("F1"));
  ASSERT_EQ(f1.regions.size(), 4u);
  EXPECT_FALSE(f1.regions[0].sampled);
  EXPECT_EQ(f1.regions[1].voxel_eccentricity_deg, 5);
  EXPECT_EQ(f1.regions[2].voxel_eccentricity_deg, 8);
  EXPECT_EQ(f1.regions[3].inner_deg, 18);
  EXPECT_EQ(f1.regions[3].voxel_eccentricity_deg, 60);

  const Profile f2 = load_profile(profile_path("F2"));
  ASSERT_EQ(f2.regions.size(), 5u);
  EXPECT_EQ(f2.regions[3].voxel_eccentricity_deg, 18);
  EXPECT_EQ(f2.regions[4].inner_deg, 30);
  EXPECT_EQ(f2.regions[4].voxel_eccentricity_deg, 60);

  const Profile f3 = load_profile(profile_path("F3"));
  ASSERT_EQ(f3.regions.size(), 6u);
  for (std::size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(f3.regions[i].inner_deg, kRetinalRegions[i].inner_deg);
    EXPECT_EQ(f3.regions[i].outer_deg, kRetinalRegions[i].outer_deg);
    if (i > 0) {
      EXPECT_EQ(f3.regions[i].voxel_eccentricity_deg, kRetinalRegions[i].inner_deg);
    }
  }

  const Profile fref = load_profile(profile_path("FREF"));
  ASSERT_EQ(fref.regions.size(), 1u);
  EXPECT_FALSE(fref.regions[0].sampled);
  EXPECT_EQ(fref.codec.name, "pcl_octree");
  for (const Profile* p : {&f0, &f1, &f2, &f3}) {
    EXPECT_EQ(p->acuity.slope_deg_per_deg, 0.022);
  }
}

const char* kMinimal = "name: X\nregions:\n  - {name: all, eccentricity_deg: [0, 180]}\n";

TEST(Profiles, MinimalProfileGetsDefaults) {
  const Profile p = parse_profile(kMinimal, "p.yaml");
  EXPECT_EQ(p.codec.name, "raw");
  EXPECT_EQ(p.acuity.mar0_arcmin, 1.0);
}

TEST(Profiles, UnknownKeysAreErrorsNamingFileAndKey) {
  EXPECT_EQ(error_of(std::string(kMinimal) + "colour: red\n"), "p.yaml: unknown key 'colour'");
  EXPECT_EQ(error_of("name: X\nregions:\n  - {name: a, eccentricity_deg: [0, 180], voxel: 3}\n"),
            "p.yaml: unknown key 'regions[0].voxel'");
  EXPECT_EQ(error_of(std::string(kMinimal) + "acuity: {slope: 1}\n"), "p.yaml: unknown key 'acuity.slope'");
}

TEST(Profiles, BadValuesAreErrors) {
  EXPECT_NE(error_of("name: X\nregions:\n  - {name: a, eccentricity_deg: [0, -5]}\n").find("eccentricity_deg"),
            std::string::npos);
  EXPECT_NE(error_of("name: X\nregions:\n  - {name: a, eccentricity_deg: [0, 10]}\n  - {name: b, "
                     "eccentricity_deg: [10, 5]}\n")
                .find("increasing"),
            std::string::npos);
  EXPECT_NE(error_of("name: X\nregions:\n  - {name: a, eccentricity_deg: [0, 180], sampled: true}\n")
                .find("voxel_eccentricity_deg' is required"),
            std::string::npos);
  EXPECT_NE(error_of("name: X\nregions: 3\n").find("'regions' must be a list"), std::string::npos);
  EXPECT_NE(error_of("name: [\n").find("invalid YAML"), std::string::npos);
  EXPECT_NE(error_of("name: X\nregions:\n  - {name: a, eccentricity_deg: [zero, 180]}\n").find("two numbers"),
            std::string::npos);
}

TEST(Profiles, MissingFileIsAnInputError) {
  try {
    load_profile("/nonexistent/F9.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "/nonexistent/F9.yaml: cannot open profile file");
  }
}

TEST(CodecSpec, ParsesNameAndSettings) {
  const CodecSpec s = parse_codec_spec("pcl_octree:profile=LOW_RES_ONLINE_COMPRESSION_WITH_COLOR,color_bits=6", "--codec");
  EXPECT_EQ(s.name, "pcl_octree");
  ASSERT_EQ(s.params.size(), 2u);
  EXPECT_EQ(s.params[1].first, "color_bits");
  EXPECT_EQ(s.params[1].second, "6");
  EXPECT_EQ(parse_codec_spec("raw", "--codec").params.size(), 0u);
  EXPECT_THROW(parse_codec_spec("raw:oops", "--codec"), InputError);
  EXPECT_THROW(parse_codec_spec(":a=b", "--codec"), InputError);
}

}  // namespace
}  // namespace fovea
