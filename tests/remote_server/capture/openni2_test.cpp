// Live OpenNI2 capture: needs a device, so it skips itself (with the reason) when none is attached.
#include "fovea/server/capture/openni2.hpp"

#include <gtest/gtest.h>

#include "capture_test_util.hpp"

namespace fovea::server::capture {
namespace {

TEST(OpenNI2, CapturesFramesFromAnAttachedDevice) {
  if (!openni2_built()) GTEST_SKIP() << "this build has no OpenNI2 support (libopenni2-dev missing)";
  std::unique_ptr<OpenNI2Source> src;
  try {
    src = std::make_unique<OpenNI2Source>(OpenNI2Options{});
  } catch (const InputError& e) {
    GTEST_SKIP() << "no OpenNI2 device attached: " << e.what();
  }
  const SourceInfo info = src->info();
  EXPECT_EQ(info.type, "openni2");
  EXPECT_TRUE(info.live);
  std::int64_t last = -1;
  for (int i = 0; i < 10; ++i) {
    Frame f;
    ASSERT_TRUE(src->read(f));
    EXPECT_EQ(f.width(), info.intrinsics.width);
    EXPECT_EQ(f.depth_m.size(), f.pixels());
    EXPECT_GE(f.timestamp_ns, last);
    last = f.timestamp_ns;
    std::size_t valid = 0;
    for (float d : f.depth_m) valid += d > 0.2f && d < 12.f;
    EXPECT_GT(valid, f.pixels() / 10) << "a depth camera sees something";
  }
}

TEST(OpenNI2, MissingRecordingIsAnInputErrorNamingIt) {
  OpenNI2Options o;
  o.uri = "/nonexistent/recording.oni";
  const std::string e = test::error_of([&] { OpenNI2Source s(o); });
  EXPECT_NE(e.find("/nonexistent/recording.oni"), std::string::npos) << e;
  if (openni2_built()) {
    EXPECT_NE(e.find("cannot open device"), std::string::npos) << e;
  } else {
    EXPECT_NE(e.find("no OpenNI2 support"), std::string::npos) << e;
  }
}

}  // namespace
}  // namespace fovea::server::capture
