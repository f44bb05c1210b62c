#include "fovea/server/rate/operator_rate.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numbers>

#include "fovea/common/profile_io.hpp"
#include "fovea/server/rate/quality.hpp"
#include "fovea_test_data.hpp"

namespace fovea::rate {
namespace {

Profile load(const char* name) { return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml"); }

GazeRay gaze(double yaw_deg) {
  const double a = yaw_deg * std::numbers::pi / 180;
  return {Eigen::Vector3d::Zero(), Eigen::Vector3d(std::sin(a), 0, std::cos(a))};
}

TEST(OperatorRate, ReusesWhatTheOperatorHoldsAndForgetsItAfterADrop) {
  const Profile f3 = load("F3");
  OperatorRate rate(f3, {});
  const std::vector<std::uint64_t> bytes(6, 1000);
  EXPECT_EQ(rate.plan_reuse(1, 0, 1, gaze(0), 2.0), 6u) << "nothing sent yet";
  EXPECT_FALSE(rate.reuse_possible(1, 0, 1, gaze(0)));
  rate.on_frame_built(1, 0, 1, gaze(0), 2.0, 6, bytes);
  EXPECT_TRUE(rate.reuse_possible(2, 0, 1, gaze(0.1)));
  EXPECT_EQ(rate.plan_reuse(2, 0, 1, gaze(0.1), 2.0), 0u) << "fixation: the whole frame";
  rate.on_frame_built(2, 0, 1, gaze(0.1), 2.0, 0, bytes);
  EXPECT_EQ(rate.anchor(5).frame_id, 1u) << "reused regions keep their anchor";
  EXPECT_EQ(rate.plan_reuse(3, 0, 1, gaze(1.0), 2.0), 3u) << "1°: near peripheral and beyond stay";
  rate.on_frame_built(3, 0, 1, gaze(1.0), 2.0, 3, bytes);
  EXPECT_EQ(rate.anchor(0).frame_id, 3u);
  EXPECT_EQ(rate.anchor(3).frame_id, 1u);
  EXPECT_EQ(rate.regions_reused(), 6u + 3u);
  EXPECT_EQ(rate.plan_reuse(4, 0, 2, gaze(1.0), 2.0), 6u) << "the map changed";
  rate.on_dropped(0, 5000);
  EXPECT_EQ(rate.plan_reuse(4, 0, 1, gaze(1.0), 2.0), 6u) << "a dropped chunk: rebuild everything";
}

TEST(OperatorRate, ALevelWithAnOuterPeriodKeepsTheOuterRegionsBetweenUpdates) {
  const Profile f2 = load("F2");  // outer (>= 18°): near peripheral (3) and remainder (4)
  RateSettings s;
  s.reuse = false;  // the period alone
  OperatorRate rate(f2, s);
  int level = -1;
  for (int l = 0; l <= max_quality_level(); ++l)
    if (quality_levels()[l].outer_period == 2) level = l;
  ASSERT_GT(level, 0);
  const std::vector<std::uint64_t> bytes(5, 1000);
  int outer_rebuilt = 0;
  for (std::uint64_t frame = 0; frame < 20; ++frame) {
    const GazeRay g = gaze(10.0 * static_cast<double>(frame));  // large moves: no gaze reuse
    const std::size_t k = rate.plan_reuse(frame, level, 1, g, 2.0);
    EXPECT_TRUE(k == 3 || k == 5) << "frame " << frame << ": k " << k;
    if (frame > 0) {
      EXPECT_EQ(k == 5, frame % 2 == 0) << "frame " << frame;
    }
    outer_rebuilt += k == 5;
    rate.on_frame_built(frame, level, 1, g, 2.0, k, bytes);
  }
  EXPECT_EQ(outer_rebuilt, 10);
}

TEST(OperatorRate, TheCapHoldsOverEverySecond) {
  RateSettings s;
  s.max_rate_Bps = 1e6;
  OperatorRate rate(load("F2"), s);
  std::vector<std::pair<std::int64_t, std::uint64_t>> sent;
  for (int f = 0; f < 90; ++f) {
    const std::int64_t t = f * 33'333'333LL;
    if (rate.admit_frame(t, 100'000)) sent.emplace_back(t, 100'000);
  }
  EXPECT_EQ(rate.frames_over_cap(), 90u - sent.size());
  EXPECT_GE(sent.size(), 27u);  // 10 a second over 3 s
  for (const auto& [t0, b0] : sent) {
    std::uint64_t in_second = 0;
    for (const auto& [t, b] : sent)
      if (t >= t0 && t < t0 + 1'000'000'000) in_second += b;
    EXPECT_LE(in_second, 1'000'000u);
  }
}

TEST(OperatorRate, FeedbackGoesThroughTheGate) {
  RateSettings s;
  s.max_rate_Bps = 2e6;
  OperatorRate rate(load("F2"), s);
  int admitted = 0;
  for (int i = 0; i < 500; ++i) {
    ClientFeedback f{1e15 * i, 1.0 * i, 1.0 * i, i % 2 ? std::numeric_limits<double>::quiet_NaN() : 10.0};
    admitted += rate.on_feedback(i * 1'000'000LL, f) ? 1 : 0;
  }
  EXPECT_LE(admitted, 10);
  EXPECT_GT(rate.feedback_gate().malformed(), 0u);
  EXPECT_LE(rate.estimate_MBps(), 2.0);
}

// The capacity probe: a train only when a better level could be used and the path is quiet; only
// the report of the train in flight counts, once, and its rate is bounded by the cap whatever it
// claims; a flood of reports is refused at one comparison each.
TEST(OperatorRate, OnlyTheProbeTrainInFlightCountsOnceAndItsRateStaysUnderTheCap) {
  RateSettings s;
  s.max_rate_Bps = 5e6;
  OperatorRate rate(load("F2"), s);
  const std::vector<std::uint64_t> bytes(5, 20000);
  std::int64_t t = 0;
  std::uint64_t acked = 0;
  auto frame = [&](std::uint32_t notsent) {
    const std::optional<TcpSample> sock = TcpSample{acked += 1000, 0, true, notsent, 40'000, 40'000, 0};
    rate.on_sockets(t, std::span(&sock, 1));
    const int level = rate.choose_level(t);
    rate.on_frame_built(static_cast<std::uint64_t>(t / 33'333'333 + 1), level, 1, gaze(0), 2.0, 5, bytes);
    t += 33'333'333;
    return level;
  };
  frame(0);
  EXPECT_FALSE(rate.probe_due(t)) << "level 0: nothing better to find";
  for (int i = 0; i < 60; ++i) frame(200'000);  // a backlog: the estimate falls, the level rises
  ASSERT_GT(rate.quality_level(), 0);
  auto probe_socket = [](std::uint32_t cwnd, std::uint32_t unacked) {
    TcpSample p;
    p.snd_cwnd = cwnd;
    p.snd_mss = 1448;
    p.unacked = unacked;
    return std::optional<TcpSample>(p);
  };
  EXPECT_FALSE(rate.probe_due(t, probe_socket(10, 2))) << "the last train still in flight";
  EXPECT_FALSE(rate.probe_due(t, probe_socket(3, 0))) << "a window too small for a train";
  const auto due = rate.probe_due(t, probe_socket(5, 0));
  ASSERT_TRUE(due);
  EXPECT_EQ(due->bytes, 5u * 1448u) << "one flight: reno's window after a loss";
  EXPECT_FALSE(rate.probe_due(t + 1000)) << "one train in flight";
  EXPECT_FALSE(rate.on_probe_report(t, due->id + 1, 10000, 1'000'000)) << "another train's id";
  const int before = rate.quality_level();
  ASSERT_TRUE(rate.on_probe_report(t, due->id, 4'000'000'000u, 1));
  EXPECT_LE(rate.probe_MBps(), 5.0) << "bytes bounded by the train, the rate by the cap";
  EXPECT_LT(rate.quality_level(), before) << "the jump";
  EXPECT_FALSE(rate.on_probe_report(t, due->id, 10000, 1'000'000)) << "a train counts once";
  for (int i = 0; i < 1000; ++i) EXPECT_FALSE(rate.on_probe_report(t, due->id + static_cast<std::uint64_t>(i % 3), 1u << 30, 1));
  EXPECT_EQ(rate.probe_reports(), 1u);
  EXPECT_EQ(rate.probe_reports_refused(), 1002u);
  EXPECT_LE(rate.estimate_MBps(), 5.0);
  RateSettings off = s;
  off.capacity_probe = false;
  OperatorRate none(load("F2"), off);
  EXPECT_FALSE(none.probe_due(t)) << "capacity probe off";
}

}  // namespace
}  // namespace fovea::rate
