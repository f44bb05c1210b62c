#include "fovea/server/rate/controller.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "fovea/common/profile_io.hpp"
#include "fovea/common/protocol/dispersion.hpp"
#include "fovea/server/rate/path_estimate.hpp"
#include "fovea_test_data.hpp"
#include "sim_link.hpp"

namespace fovea::rate {
namespace {

Profile load(const char* name) { return load_profile(test::source_dir() + "/config/profiles/" + name + ".yaml"); }

// F2 on office1 at level 0 (bench_rate_levels, docs/RATE.md): bytes of each region a frame.
const std::vector<double> kF2Bytes{20000, 15000, 30000, 27000, 25000};

// The server's per-operator loop against a SimLink, 30 fps. The link's true byte shares differ
// from the table's by `model_error` (the controller must learn, not trust). Records the level of
// every frame and the chunks dropped.
struct SimRun {
  std::vector<int> level;      // per frame
  std::vector<std::uint64_t> dropped;  // per frame
};

// How the path shows its capacity: TCP's delivery-rate samples (a path the frames fill), or, on
// an app-limited path that gives TCP no sample, nothing but the probe, or the operator's dispersion
// measure in its feedback, five times a second.
enum class Path { kTcpSamples, kAppLimited, kAppLimitedWithDispersion };

SimRun simulate(const Profile& profile, const std::vector<std::pair<double, double>>& phases /* seconds, rate_Bps */,
             double model_error = 1.1, Path path = Path::kTcpSamples) {
  PathEstimatorConfig ecfg;
  ecfg.max_rate_Bps = 50e6;
  PathEstimator est(ecfg);
  LevelController ctl(profile);
  sim::SimLink link(profile.regions.size(), phases.front().second, path != Path::kTcpSamples);
  protocol::DispersionMeter meter;
  FeedbackGate gate;
  SimRun run;
  std::uint64_t frame = 0, incomplete = 0, received = 0;
  for (const auto& [seconds, rate] : phases) {
    link.set_rate(rate);
    const int frames = static_cast<int>(seconds * 30 + 0.5);
    for (int i = 0; i < frames; ++i, ++frame) {
      for (const auto& a : link.take_arrivals()) {
        meter.on_message(a.frame_id, a.bytes, a.t_ns);
        received += a.bytes;
      }
      if (path == Path::kAppLimitedWithDispersion && frame % 6 == 0) {
        const ClientFeedback fb{static_cast<double>(received), static_cast<double>(frame),
                                static_cast<double>(frame - incomplete), 0, meter.take_Bps()};
        if (gate.admit(link.now_ns(), fb)) est.on_feedback(link.now_ns(), fb);
      }
      est.on_sockets(link.now_ns(), link.tcp_info());
      const int level = ctl.decide(link.now_ns(), est.estimate_Bps());
      std::vector<std::uint64_t> bytes(profile.regions.size(), 0);
      bool sent[16] = {};
      std::uint64_t dropped = 0;
      for (std::size_t r = 0; r < profile.regions.size(); ++r) {
        if (!region_due(profile, r, level, frame)) continue;
        const double share = profile.regions[r].sampled ? quality_levels()[level].sampled_bytes_share * (level ? model_error : 1.0) : 1.0;
        bytes[r] = static_cast<std::uint64_t>(kF2Bytes[r] * share);
        sent[r] = true;
        dropped += link.send(r, bytes[r], frame + 1);
      }
      meter.on_manifest(frame + 1, link.now_ns());  // sent with the chunks (the same delay: left out)
      incomplete += dropped > 0;
      est.on_dropped(link.now_ns(), dropped);
      ctl.observe(level, bytes, std::span<const bool>(sent, profile.regions.size()));
      run.level.push_back(level);
      run.dropped.push_back(dropped);
      link.run_ms(frame % 3 == 2 ? 34 : 33);
    }
  }
  return run;
}

int changes(const SimRun& r, std::size_t from, std::size_t to) {
  int c = 0;
  for (std::size_t i = from + 1; i < to && i < r.level.size(); ++i) c += r.level[i] != r.level[i - 1];
  return c;
}

// 100 Mbit/s for 4 s, 10 Mbit/s for 6 s, 100 Mbit/s for 4 s (bytes per second: /8): the level
// fits the slow link within 2 s and holds, and is back at 0 within 2 s of the recovery.
void expect_adapts_within_two_seconds_each_way(const SimRun& run) {
  ASSERT_EQ(run.level.size(), 14u * 30);
  // 100 Mbit/s: F2's ~3.5 MB/s fits, level 0 all along.
  for (std::size_t i = 0; i < 120; ++i) ASSERT_EQ(run.level[i], 0) << "frame " << i;
  // Down: within 2 s of the drop the level fits 10 Mbit/s (no chunk dropped from then on) ...
  const std::size_t down_by = 120 + 60;
  ASSERT_GT(run.level[down_by], 0);
  std::uint64_t late_drops = 0;
  for (std::size_t i = down_by; i < 300; ++i) late_drops += run.dropped[i];
  EXPECT_EQ(late_drops, 0u) << "whole frames fit the link 2 s after it slowed";
  // ... and holds without oscillation.
  EXPECT_EQ(changes(run, down_by, 300), 0) << "level " << run.level[down_by] << " then changes";
  const int slow_level = run.level[299];
  EXPECT_GE(slow_level, 2);
  // Up: level 0 again within 2 s of the link's recovery, and stays.
  for (std::size_t i = 300 + 60; i < run.level.size(); ++i) ASSERT_EQ(run.level[i], 0) << "frame " << i;
  // Each transition goes one way: down only while the link is slow, up only once it is fast.
  for (std::size_t i = 121; i < 300; ++i) EXPECT_GE(run.level[i], run.level[i - 1]) << "frame " << i;
  for (std::size_t i = 301; i < run.level.size(); ++i) EXPECT_LE(run.level[i], run.level[i - 1]) << "frame " << i;
}

const std::vector<std::pair<double, double>> k100To10To100{{4, 12.5e6}, {6, 1.25e6}, {4, 12.5e6}};

TEST(LevelController, AdaptsWithinTwoSecondsEachWayOn100To10To100Mbit) {
  expect_adapts_within_two_seconds_each_way(simulate(load("F2"), k100To10To100));
}

// An app-limited path gives TCP no capacity sample: only the operator's dispersion measure shows
// that the link got faster again. Without it the level stays up for more than 2 s.
TEST(LevelController, AdaptsWithinTwoSecondsEachWayOnAnAppLimitedPathWithTheDispersionMeasure) {
  const Profile f2 = load("F2");
  expect_adapts_within_two_seconds_each_way(simulate(f2, k100To10To100, 1.1, Path::kAppLimitedWithDispersion));
  const SimRun probe_only = simulate(f2, k100To10To100, 1.1, Path::kAppLimited);
  ASSERT_EQ(probe_only.level.size(), 14u * 30);
  EXPECT_GT(probe_only.level[300 + 60], 0) << "the probe alone would recover within 2 s: the test shows nothing";
}

TEST(LevelController, LinkBetweenTwoLevelsDoesNotMakeItOscillate) {
  const Profile f2 = load("F2");
  // A rate between what two levels need: the hysteresis band must hold one level.
  LevelController probe(f2);
  const std::vector<std::uint64_t> b0{20000, 15000, 30000, 27000, 25000};
  const bool all[5] = {true, true, true, true, true};
  probe.observe(0, b0, all);
  const double mid = 0.5 * (probe.expected_Bps(1) + probe.expected_Bps(2)) / 0.8;
  const SimRun run = simulate(f2, {{12, mid}});
  // After 3 s: one level, but for at most one probe of the better one (up, and back down at the
  // first queue) in 9 s: the estimator probes an uncongested path by 4 % a second.
  EXPECT_LE(changes(run, 90, run.level.size()), 2);
  EXPECT_LE(changes(run, 0, run.level.size()), 6);
}

TEST(LevelController, ProfilesWithoutSampledRegionsStayAtLevelZero) {
  Profile fovea_only = load("F2");
  for (RegionSpec& r : fovea_only.regions) r.sampled = false;
  LevelController ctl(fovea_only);
  const std::vector<std::uint64_t> b{100000, 100000, 100000, 100000, 100000};
  const bool all[5] = {true, true, true, true, true};
  ctl.observe(0, b, all);
  EXPECT_EQ(ctl.decide(0, 1e3), 0);
  EXPECT_EQ(ctl.decide(1'000'000'000, 1e3), 0);
}

TEST(LevelController, ExpectedRateCountsOuterRegionsAtTheirPeriod) {
  const Profile f2 = load("F2");
  LevelController ctl(f2);
  const std::vector<std::uint64_t> b{20000, 10000, 10000, 30000, 30000};
  const bool all[5] = {true, true, true, true, true};
  ctl.observe(0, b, all);
  EXPECT_DOUBLE_EQ(ctl.expected_Bps(0), 100000.0 * 30);
  const QualityLevel& q = quality_levels()[3];
  const double s = q.sampled_bytes_share;
  EXPECT_NEAR(ctl.expected_Bps(3), 30 * (20000 + 20000 * s + 60000 * s / q.outer_period), 1e-6);
}

}  // namespace
}  // namespace fovea::rate
