#include "fovea/client/sync_buffer.hpp"

#include <gtest/gtest.h>

namespace fovea::client {
namespace {

constexpr std::int64_t kMs = 1'000'000;

std::shared_ptr<DecodedRegion> region(std::uint64_t frame, std::uint8_t index, std::uint8_t count, std::size_t points = 1) {
  auto r = std::make_shared<DecodedRegion>();
  r->frame_id = frame;
  r->index = index;
  r->count = count;
  r->capture_time_ns = static_cast<std::int64_t>(frame) * 33 * kMs;
  r->gaze_sequence = frame * 4;
  r->points.resize(points);
  return r;
}

TEST(SyncBuffer, ReleasesAFrameWhenAllRegionsArrivedInAnyOrder) {
  SyncBuffer b;
  EXPECT_TRUE(b.add(region(1, 2, 3), 0).empty());
  EXPECT_TRUE(b.add(region(1, 0, 3), 1).empty());
  const auto out = b.add(region(1, 1, 3), 2);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].frame_id, 1u);
  EXPECT_TRUE(out[0].complete);
  EXPECT_EQ(out[0].capture_time_ns, 33 * kMs);
  EXPECT_EQ(out[0].gaze_sequence, 4u);
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(out[0].regions[k]) << k;
  EXPECT_EQ(b.counters().frames_complete, 1u);
}

TEST(SyncBuffer, DeadlineReleasesWithLateRegionsFilledFromTheirPreviousVersion) {
  SyncBuffer b(SyncConfig{50, 16});
  b.add(region(1, 0, 2, 10), 0);
  b.add(region(1, 1, 2, 20), 0);                  // frame 1 complete
  EXPECT_TRUE(b.add(region(2, 0, 2, 11), 100 * kMs).empty());  // frame 2 misses region 1
  EXPECT_TRUE(b.poll(140 * kMs).empty());          // 40 ms: still waiting
  const auto out = b.poll(150 * kMs);             // 50 ms: deadline
  ASSERT_EQ(out.size(), 1u);
  EXPECT_FALSE(out[0].complete);
  EXPECT_EQ(out[0].filled_from_previous, 1u);
  EXPECT_EQ(out[0].regions[1]->frame_id, 1u);     // the previous version of region 1
  EXPECT_EQ(out[0].regions[1]->points.size(), 20u);
  // The straggler arrives after its frame was shown: late, not shown again.
  EXPECT_TRUE(b.add(region(2, 1, 2), 160 * kMs).empty());
  EXPECT_EQ(b.counters().late_chunks, 1u);
  EXPECT_EQ(b.counters().filled_regions, 1u);
}

TEST(SyncBuffer, ANewerCompleteFrameSupersedesOlderPendingOnes) {
  SyncBuffer b;
  b.add(region(1, 0, 2), 0);  // frame 1 never completes
  b.add(region(2, 0, 2), 1);
  const auto out = b.add(region(2, 1, 2), 2);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].frame_id, 2u);
  // Frame 1's straggler arrives after frame 2 was shown: late.
  EXPECT_TRUE(b.add(region(1, 1, 2), 3).empty());
  EXPECT_EQ(b.counters().late_chunks, 1u);
  b.add(region(5, 0, 1), 4);  // frames 3 and 4 never arrived
  EXPECT_EQ(b.counters().dropped_frames, 2u);
}

TEST(SyncBuffer, CountsOutOfOrderChunksPerRegion) {
  SyncBuffer b;
  b.add(region(3, 0, 2), 0);
  b.add(region(2, 0, 2), 0);  // older than frame 3 on the same region stream
  EXPECT_EQ(b.counters().out_of_order_chunks, 1u);
}

TEST(SyncBuffer, ARegionCountChangeNeverFillsFromTheOtherLayout) {
  SyncBuffer b(SyncConfig{10, 16});
  b.add(region(1, 0, 2), 0);
  b.add(region(1, 1, 2), 0);
  b.add(region(2, 0, 3), 0);  // profile switched: 3 regions now
  const auto out = b.poll(20 * kMs);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].filled_from_previous, 0u);
  EXPECT_EQ(out[0].missing, 2u);
}

TEST(SyncBuffer, PendingFramesAreBounded) {
  SyncBuffer b(SyncConfig{1e9, 4});
  std::size_t released = 0;
  for (std::uint64_t f = 1; f <= 20; ++f) released += b.add(region(f, 0, 2), 0).size();
  EXPECT_GT(released, 0u);  // beyond 4 pending frames the oldest is released, never queued forever
}

// A reconnect starts a new session whose frame ids restart at 1: without the reset every frame up
// to the previous session's last id was counted late and never shown.
TEST(SyncBuffer, ANewSessionsFrameIdsRestartAfterAReset) {
  SyncBuffer b;
  for (std::uint64_t f = 1; f <= 300; ++f) ASSERT_EQ(b.add(region(f, 0, 1), 0).size(), 1u);
  b.reset_session();
  const auto out = b.add(region(1, 0, 1), 1);
  ASSERT_EQ(out.size(), 1u) << "the new session's first frame must be released";
  EXPECT_EQ(out[0].frame_id, 1u);
  EXPECT_EQ(b.counters().late_chunks, 0u);
  EXPECT_EQ(b.counters().frames_released, 301u) << "counters are kept over sessions";
  // Nothing of the old session fills the new one's regions.
  b.reset_session();
  b.add(region(1, 0, 2), 2);
  const auto polled = b.poll(1000 * kMs);
  ASSERT_EQ(polled.size(), 1u);
  EXPECT_EQ(polled[0].missing, 1u);
}

UnchangedRegion unchanged(std::uint64_t frame, std::uint8_t index, std::uint8_t count, std::uint64_t since) {
  return {frame, index, count, since, static_cast<std::int64_t>(frame) * 33 * kMs, frame * 4};
}

TEST(SyncBuffer, UnchangedRecordsShowTheHeldCopyWithTheFramesOwnStamps) {
  SyncBuffer b;
  const auto outer = region(1, 1, 2, 50);
  b.add(region(1, 0, 2, 10), 0);
  ASSERT_EQ(b.add(outer, 0).size(), 1u);
  // Frame 2: a new fovea, the outer region unchanged since frame 1 (record first).
  EXPECT_TRUE(b.add_unchanged(unchanged(2, 1, 2, 1), 30 * kMs).empty());
  const auto out = b.add(region(2, 0, 2, 12), 31 * kMs);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_TRUE(out[0].complete);
  EXPECT_EQ(out[0].reused, 1u);
  EXPECT_EQ(out[0].filled_from_previous, 0u);
  EXPECT_EQ(out[0].regions[1], outer) << "the very copy decoded at frame 1";
  EXPECT_EQ(out[0].capture_time_ns, 2 * 33 * kMs) << "the frame's stamps, not the reused region's";
  EXPECT_EQ(out[0].gaze_sequence, 8u);
  // Frame 3: both regions unchanged (a fixation): released complete with no chunk at all.
  b.add_unchanged(unchanged(3, 1, 2, 1), 60 * kMs);
  const auto whole = b.add_unchanged(unchanged(3, 0, 2, 2), 60 * kMs);
  ASSERT_EQ(whole.size(), 1u);
  EXPECT_TRUE(whole[0].complete);
  EXPECT_EQ(whole[0].reused, 2u);
  EXPECT_EQ(whole[0].regions[0]->points.size(), 12u);
  EXPECT_EQ(b.counters().reused_regions, 3u);
  EXPECT_EQ(b.counters().reuse_misses, 0u);
}

TEST(SyncBuffer, AnUnchangedRecordForACopyNotHeldMakesTheFrameIncomplete) {
  SyncBuffer b;
  b.add(region(1, 0, 2, 10), 0);
  b.add(region(1, 1, 2, 50), 0);
  // The server says "unchanged since 5", a frame this client never received.
  b.add_unchanged(unchanged(6, 1, 2, 5), 10 * kMs);
  const auto out = b.add(region(6, 0, 2, 10), 11 * kMs);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_FALSE(out[0].complete);
  EXPECT_EQ(out[0].reused, 0u);
  EXPECT_EQ(out[0].filled_from_previous, 1u) << "shown from the newest copy held";
  EXPECT_EQ(b.counters().reuse_misses, 1u);
  // A record for a frame already released is late.
  EXPECT_TRUE(b.add_unchanged(unchanged(6, 1, 2, 1), 12 * kMs).empty());
  EXPECT_EQ(b.counters().late_chunks, 1u);
}

}  // namespace
}  // namespace fovea::client
