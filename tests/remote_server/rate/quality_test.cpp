#include "fovea/server/rate/quality.hpp"

#include <gtest/gtest.h>

#include <stdexcept>

#include "fovea/common/foveate.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"

namespace fovea::rate {
namespace {

Profile load(const char* name) { return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml"); }

std::string param(const Profile& p, const std::string& key) {
  for (const auto& [k, v] : p.codec.params)
    if (k == key) return v;
  return "";
}

TEST(QualityLevels, LevelZeroIsTheProfileExactly) {
  const Profile f2 = load("F2");
  const Profile l0 = level_profile(f2, 0);
  ASSERT_EQ(l0.regions.size(), f2.regions.size());
  for (std::size_t i = 0; i < f2.regions.size(); ++i) {
    EXPECT_EQ(l0.regions[i].voxel_eccentricity_deg, f2.regions[i].voxel_eccentricity_deg);
    EXPECT_EQ(l0.regions[i].sampled, f2.regions[i].sampled);
  }
  EXPECT_EQ(l0.codec.params, f2.codec.params);
  for (std::uint64_t frame = 0; frame < 6; ++frame)
    for (std::size_t r = 0; r < f2.regions.size(); ++r) EXPECT_TRUE(region_due(f2, r, 0, frame));
}

TEST(QualityLevels, HigherLevelsScaleSampledVoxelsAndNeverTheFovea) {
  for (const char* name : {"F1", "F2", "F3"}) {
    const Profile p = load(name);
    for (int level = 1; level <= max_quality_level(); ++level) {
      const Profile q = level_profile(p, level);
      const double s = quality_levels()[level].voxel_scale;
      for (std::size_t i = 0; i < p.regions.size(); ++i) {
        const double v0 = region_voxel_m(p, p.regions[i], 2.0), v = region_voxel_m(q, q.regions[i], 2.0);
        if (!p.regions[i].sampled) {
          EXPECT_EQ(v, 0.0) << name << " level " << level << " region " << i;
        } else {
          EXPECT_NEAR(v / v0, s, 1e-9) << name << " level " << level << " region " << i;
        }
      }
      const int bits = std::stoi(param(q, "sampled_color_bits"));
      EXPECT_EQ(bits, std::min(6, quality_levels()[level].sampled_color_bits)) << name << " level " << level;
      EXPECT_EQ(param(q, "voxel_divisor"), param(p, "voxel_divisor"));
    }
  }
  // The table degrades monotonically: each level sends no more than the one before.
  for (int l = 1; l <= max_quality_level(); ++l) {
    const QualityLevel &a = quality_levels()[l - 1], &b = quality_levels()[l];
    EXPECT_GE(b.voxel_scale, a.voxel_scale);
    EXPECT_GE(b.outer_period, a.outer_period);
    EXPECT_LT(b.sampled_bytes_share, a.sampled_bytes_share);
  }
  EXPECT_THROW(level_profile(load("F2"), max_quality_level() + 1), std::invalid_argument);
  EXPECT_THROW(level_profile(load("F2"), -1), std::invalid_argument);
}

TEST(QualityLevels, OuterRegionsFollowThePeriodInnerOnesEveryFrame) {
  const Profile f3 = load("F3");  // fovea, para 5°, peri 8°, near 18°, mid 30°, far 60°
  int level = -1;
  for (int l = 0; l <= max_quality_level(); ++l)
    if (quality_levels()[l].outer_period == 3) {
      level = l;
      break;
    }
  ASSERT_GT(level, 0) << "the table has a level with the periphery every 3rd frame";
  std::vector<int> sent(f3.regions.size(), 0);
  for (std::uint64_t frame = 0; frame < 30; ++frame)
    for (std::size_t r = 0; r < f3.regions.size(); ++r) sent[r] += region_due(f3, r, level, frame) ? 1 : 0;
  EXPECT_EQ(sent[0], 30);  // fovea
  EXPECT_EQ(sent[1], 30);
  EXPECT_EQ(sent[2], 30);
  EXPECT_EQ(sent[3], 10);  // near peripheral and beyond: every 3rd frame
  EXPECT_EQ(sent[4], 10);
  EXPECT_EQ(sent[5], 10);
  // On the same frames: the regions kept between are a suffix of the profile (reuse.hpp).
  for (std::uint64_t frame = 0; frame < 30; ++frame) {
    EXPECT_EQ(region_due(f3, 3, level, frame), region_due(f3, 5, level, frame));
    EXPECT_EQ(region_due(f3, 4, level, frame), region_due(f3, 5, level, frame));
  }
}

}  // namespace
}  // namespace fovea::rate
