#include "fovea/common/protocol/validate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fovea/common/protocol/auth.hpp"

namespace fovea::protocol {
namespace {

TEST(Validate, DirectionsAreNormalisedInDoubleWithoutOverflow) {
  // (1e200)² overflows: the sample that aborted the server. Scaled first, it is simply +x.
  const auto big = unit_direction({1e200, 0, 0});
  ASSERT_TRUE(big);
  EXPECT_DOUBLE_EQ((*big)[0], 1.0);
  const auto tiny = unit_direction({1e-300, -1e-300, 0});
  ASSERT_TRUE(tiny);
  EXPECT_NEAR((*tiny)[0], std::sqrt(0.5), 1e-15);
  const double huge = std::numeric_limits<double>::max();
  const auto maxed = unit_direction({huge, huge, huge});
  ASSERT_TRUE(maxed);
  EXPECT_NEAR((*maxed)[2], 1 / std::sqrt(3.0), 1e-15);
  EXPECT_FALSE(unit_direction({0, 0, 0}));
  EXPECT_FALSE(unit_direction({std::nan(""), 0, 1}));
  EXPECT_FALSE(unit_direction({std::numeric_limits<double>::infinity(), 0, 0}));
}

TEST(Validate, GazeSamplesAreCheckedAgainstTheMapScale) {
  GazeSample g;
  g.head_position_cm = {10, 20, 150};
  const MapBox box{{-2, -2, 0}, {2, 2, 5}};
  EXPECT_FALSE(check_gaze(g, box, 1000));
  g.head_position_cm = {1e30, 0, 0};  // the sample that tripped Embree's ray.valid()
  const auto why = check_gaze(g, box, 1000);
  ASSERT_TRUE(why);
  EXPECT_NE(why->find("max_eye_distance_m"), std::string::npos) << *why;
  g.head_position_cm = {0, 0, 200'000};  // 2 km above the map
  EXPECT_TRUE(check_gaze(g, box, 1000));
  EXPECT_FALSE(check_gaze(g, box, 5000));
  g.head_position_cm = {0, 0, 0};
  g.head_orientation_xyzw = {0, 0, 0, 0};
  EXPECT_TRUE(check_gaze(g, box, 1000));
  g.head_orientation_xyzw = {0, 0, 0, 1};
  g.gaze_direction = {0, 0, 0};
  EXPECT_TRUE(check_gaze(g, std::nullopt, 1000));
}

TEST(Validate, PrintableEscapesWhatCouldForgeALogLine) {
  EXPECT_EQ(printable("alice"), "alice");
  EXPECT_EQ(printable("a\nb\x1b[31m\\"), "a\\x0ab\\x1b[31m\\\\");
  EXPECT_EQ(printable(std::string(100, 'x'), 4), "xxxx...");
  EXPECT_EQ(printable("\xc3\xa9"), "\\xc3\\xa9");
}

TEST(Validate, StreamTokensDependOnEverySecretPart) {
  const Mac secret = random_secret(), other_secret = random_secret();
  EXPECT_NE(secret, other_secret);
  EXPECT_NE(secret, Mac{});
  EXPECT_NE(random_session_id(), random_session_id());
  const Nonce zero{};
  Nonce nonce{};
  nonce[0] = 1;
  const Key none, key{"correct horse battery staple"};
  const Mac t = stream_token(none, zero, secret, 7, 0);
  EXPECT_NE(t, Mac{}) << "no all-zero tokens without auth any more";
  EXPECT_NE(t, stream_token(none, zero, other_secret, 7, 0));
  EXPECT_NE(t, stream_token(none, zero, secret, 8, 0));
  EXPECT_NE(t, stream_token(none, zero, secret, 7, 1));
  const Mac k = stream_token(key, nonce, secret, 7, 0);
  EXPECT_NE(k, t);
  EXPECT_NE(k, stream_token(key, zero, secret, 7, 0)) << "bound to the session's nonce";
  EXPECT_EQ(k, stream_token(key, nonce, secret, 7, 0));
}

}  // namespace
}  // namespace fovea::protocol
