// The capacity probe train's measure (fovea/common/protocol/probe_train.hpp).
#include <gtest/gtest.h>

#include "fovea/common/protocol/probe_train.hpp"

namespace fovea::protocol {
namespace {

/// A train of `total` bytes read in 1448-byte packets through a bottleneck of `rate_Bps`, whose
/// token bucket lets its first `bucket` bytes through at once; `read_every` packets are taken by
/// one read (the read's timestamp is its last packet's).
std::optional<ProbeMeasure> train(std::uint64_t total, double rate_Bps, std::uint64_t bucket, int read_every = 1) {
  ProbeTrain t;
  t.start(total);
  std::uint64_t got = 0;
  int n = 0;
  while (got < total) {
    got = std::min<std::uint64_t>(total, got + 1448);
    const double after_bucket = got > bucket ? static_cast<double>(got - bucket) : 0.0;
    const auto ts = static_cast<std::int64_t>(1e9 * after_bucket / rate_Bps) + 5'000'000;
    if (++n % read_every == 0 || got == total) t.on_read(got, ts);
  }
  return t.result();
}

double rate_of(const ProbeMeasure& m) { return static_cast<double>(m.bytes) / (static_cast<double>(m.span_ns) * 1e-9); }

TEST(ProbeTrain, MeasuresTheBottleneckPastItsTokenBucket) {
  // 10 and 20 Mbit/s with the netlink.sh bucket (3028 bytes): within 10 % of the link.
  for (double mbit : {10.0, 20.0}) {
    const auto m = train(14000, mbit * 1e6 / 8, 3028);
    ASSERT_TRUE(m) << mbit;
    EXPECT_NEAR(rate_of(*m), mbit * 1e6 / 8, 0.1 * mbit * 1e6 / 8) << mbit;
  }
  // 100 Mbit/s: its 12.5 kB bucket lets most of a 14 kB train through at once, so the measure
  // overstates the link, which is still more than any level needs (it is clamped to the cap).
  const auto fast = train(14000, 12.5e6, 12500);
  ASSERT_TRUE(fast);
  EXPECT_GT(rate_of(*fast), 12.5e6);
  // Reads of several packets at once keep the packets' own timestamps: the same rate.
  const auto batched = train(14000, 1.25e6, 3028, 4);
  ASSERT_TRUE(batched);
  EXPECT_NEAR(rate_of(*batched), 1.25e6, 0.15e6);
}

TEST(ProbeTrain, GivesNoSampleForAnUnfinishedTrainOneInstantOrTimeGoingBack) {
  ProbeTrain t;
  t.start(14000);
  t.on_read(5000, 1000);
  t.on_read(10000, 5'000'000);
  EXPECT_FALSE(t.result()) << "not read whole";
  t.on_read(14000, 5'000'000);
  EXPECT_TRUE(t.result());
  t.start(14000);
  t.on_read(4000, 1000);
  t.on_read(14000, 1000);
  EXPECT_FALSE(t.result()) << "every byte at one instant";
  t.start(14000);
  t.on_read(4000, 9'000'000);
  t.on_read(9000, 5'000'000);
  t.on_read(14000, 10'000'000);
  EXPECT_FALSE(t.result()) << "a timestamp went back";
}

}  // namespace
}  // namespace fovea::protocol
