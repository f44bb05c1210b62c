#include <gtest/gtest.h>
#include <unistd.h>

#include "fovea/client/handoff/shm_handoff.hpp"

extern "C" int fovea_c_read_latest(const void* base, size_t bytes, unsigned* points, unsigned* first_region);

namespace fovea::client::handoff {
namespace {

TEST(HandoffCHeader, ReadsAFramePublishedByTheWriter) {
  HandoffConfig c;
  c.name = "fovea_test_c_" + std::to_string(getpid());
  c.texture_width = 16;
  c.max_points = 256;
  ShmHandoffWriter w(c);
  unsigned points = 0, region = 0;
  EXPECT_EQ(fovea_c_read_latest(w.data(), w.size(), &points, &region), 0) << "nothing published";
  const Cloud a(5, Point{}), b(7, Point{});
  const std::vector<RegionView> regions = {{nullptr, 0, 0}, {a.data(), 5, 0.01f}, {b.data(), 7, 0.02f}};
  HandoffFrame f;
  f.regions = regions;
  w.publish(f);
  EXPECT_EQ(fovea_c_read_latest(w.data(), w.size(), &points, &region), 1);
  EXPECT_EQ(points, 12u);
  EXPECT_EQ(region, 1u) << "region 0 is empty: the first texel belongs to region 1";
  EXPECT_EQ(fovea_c_read_latest(w.data(), 100, &points, &region), -1) << "short mapping rejected";
}

}  // namespace
}  // namespace fovea::client::handoff
