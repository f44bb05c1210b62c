// The protocol's one clock-offset estimator (operator − server), as each daemon feeds it.
#include "fovea/common/protocol/clock_offset.hpp"

#include <gtest/gtest.h>

namespace fovea::protocol {
namespace {

constexpr std::int64_t kMs = 1'000'000;

// A simulated exchange: the operator's clock reads `offset` more than the server's; the ping takes
// `up` to arrive, the server answers after `hold`, the pong takes `down` back.
struct Exchange {
  std::int64_t t1, t2, t3, t4;
};
Exchange exchange(std::int64_t server_now, std::int64_t offset, std::int64_t up, std::int64_t hold, std::int64_t down) {
  const std::int64_t t1 = server_now + offset;
  const std::int64_t t2 = server_now + up;
  const std::int64_t t3 = t2 + hold;
  const std::int64_t t4 = t3 + down + offset;
  return {t1, t2, t3, t4};
}

TEST(ClockOffset, UnknownUntilTheFirstSample) {
  ClockOffsetEstimator c;
  EXPECT_FALSE(c.known());
  EXPECT_EQ(c.offset_ns(), 0);
  EXPECT_EQ(c.to_operator(5), 5);
}

TEST(ClockOffset, RoundTripWithSymmetricDelaysIsExactAndSigned) {
  for (const std::int64_t offset : {-3'000 * kMs, std::int64_t{0}, 7'500 * kMs}) {
    ClockOffsetEstimator c;
    const auto e = exchange(1'000'000 * kMs, offset, 4 * kMs, 1 * kMs, 4 * kMs);
    c.add_round_trip(e.t1, e.t2, e.t3, e.t4);
    ASSERT_TRUE(c.known());
    EXPECT_EQ(c.offset_ns(), offset);  // operator − server
    EXPECT_EQ(c.delay_ns(), 8 * kMs);  // the round trip without the server's hold
    // A server timestamp in the operator's clock, and back.
    EXPECT_EQ(c.to_operator(e.t2), e.t1 + 4 * kMs);
    EXPECT_EQ(c.to_server(c.to_operator(123)), 123);
  }
}

TEST(ClockOffset, RoundTripKeepsTheLeastQueuedSampleOfTheWindow) {
  const std::int64_t offset = 2'000 * kMs;
  ClockOffsetEstimator c(4);
  std::int64_t now = 0;
  // A clean exchange (1 ms each way), then queueing on the way up (skews the estimate by half of it).
  auto e = exchange(now += 100 * kMs, offset, 1 * kMs, 0, 1 * kMs);
  c.add_round_trip(e.t1, e.t2, e.t3, e.t4);
  for (int i = 0; i < 3; ++i) {
    e = exchange(now += 100 * kMs, offset, 41 * kMs, 0, 1 * kMs);
    c.add_round_trip(e.t1, e.t2, e.t3, e.t4);
    EXPECT_EQ(c.offset_ns(), offset) << "the clean sample is still in the window";
  }
  // The clean sample leaves the window: the best of the queued ones is 20 ms off.
  e = exchange(now += 100 * kMs, offset, 41 * kMs, 0, 1 * kMs);
  c.add_round_trip(e.t1, e.t2, e.t3, e.t4);
  EXPECT_EQ(c.offset_ns(), offset - 20 * kMs);
  c.reset();
  EXPECT_FALSE(c.known());
}

TEST(ClockOffset, PingsGiveTheLowerBoundWithTheSmallestDelay) {
  // The server's view: t1 − t2 = offset − one-way delay; the least-delayed ping is the estimate.
  const std::int64_t offset = -1'500 * kMs;
  ClockOffsetEstimator c;
  std::int64_t now = 0;
  for (const std::int64_t up : {30 * kMs, 2 * kMs, 50 * kMs, 9 * kMs}) {
    const auto e = exchange(now += 100 * kMs, offset, up, 0, 0);
    c.add_ping(e.t1, e.t2);
  }
  EXPECT_EQ(c.offset_ns(), offset - 2 * kMs);
  EXPECT_LE(c.offset_ns(), offset);  // never ahead of the truth
}

TEST(ClockOffset, BothSidesAgreeOnTheSign) {
  // The same exchange seen by each side: both estimates are within the delay of operator − server.
  const std::int64_t offset = 900 * kMs;
  const auto e = exchange(10'000 * kMs, offset, 3 * kMs, 1 * kMs, 3 * kMs);
  ClockOffsetEstimator op, srv;
  op.add_round_trip(e.t1, e.t2, e.t3, e.t4);
  srv.add_ping(e.t1, e.t2);
  EXPECT_EQ(op.offset_ns(), offset);
  EXPECT_EQ(srv.offset_ns(), offset - 3 * kMs);
}

}  // namespace
}  // namespace fovea::protocol
