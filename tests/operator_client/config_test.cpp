#include "fovea/client/config.hpp"

#include <gtest/gtest.h>

#include <filesystem>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/common/error.hpp"
#include "fovea_test_data.hpp"

namespace fovea::client {
namespace {

TEST(ClientConfig, ShippedFileParsesToTheDefaults) {
  const ClientConfig c = load_client_config(test::source_dir() + "/config/client.yaml", {});
  const ClientConfig d;
  EXPECT_EQ(c.server, d.server);
  EXPECT_EQ(c.gaze, "scripted");
  EXPECT_EQ(c.sync_deadline_ms, d.sync_deadline_ms);
  EXPECT_EQ(c.max_frames, d.max_frames);
  EXPECT_FALSE(describe(c).empty());
}

TEST(ClientConfig, OverridesAndErrors) {
  const ClientConfig c = load_client_config("", {"operator.server=10.1.2.3:5000", "stream.sync_deadline_ms=20"});
  EXPECT_EQ(c.server, "10.1.2.3:5000");
  EXPECT_EQ(c.sync_deadline_ms, 20);
  EXPECT_THROW(load_client_config("", {"operator.server=nohost"}), InputError);
  for (const char* bad : {"operator.server=127.0.0.1:99999", "operator.server=127.0.0.1:0", "operator.server=h:",
                          "operator.server=h:80x", "logging.level=bogus"})
    EXPECT_THROW(load_client_config("", {bad}), InputError) << bad;
  EXPECT_EQ(load_client_config("", {"operator.server=localhost:65535"}).server, "localhost:65535");
  EXPECT_THROW(load_client_config("", {"stream.decode_threads=0"}), InputError);
  EXPECT_THROW(load_client_config("", {"stream.colour=1"}), InputError);
  EXPECT_EQ(load_client_config("", {"operator.max_frames=60"}).max_frames, 60u);
  EXPECT_THROW(load_client_config("", {"operator.max_frames=-3"}), InputError);
  EXPECT_THROW(load_client_config("", {"operator.max_frames=many"}), InputError);
}

TEST(GazeTraces, ShippedTracesLoad) {
  for (const char* name : {"sweep.csv", "fixations.csv"}) {
    auto g = make_trace_gaze(test::source_dir() + "/config/gaze/" + name, false);
    const auto s = g->at(0.25);
    ASSERT_TRUE(s) << name;
    EXPECT_NEAR(s->direction.norm(), 1.0, 1e-9);
  }
}

}  // namespace
}  // namespace fovea::client
