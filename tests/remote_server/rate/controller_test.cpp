#include "fovea/server/rate/controller.hpp"

#include <gtest/gtest.h>

#include <algorithm>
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

// The probe upwards, against synthetic path signals: the estimate is what an app-limited path
// shows (a lower bound), `quiet` what the RTT and the operator's reports say. Each frame is sent
// whole at the level chosen, but for the regions from `reused_from` on (the operator holds them).
struct ProbeRun {
  explicit ProbeRun(const Profile& p, ControllerConfig cfg = {}) : profile(p), ctl(p, cfg) {
    const bool all[5] = {true, true, true, true, true};
    ctl.observe(0, std::vector<std::uint64_t>(kF2Bytes.begin(), kF2Bytes.end()), all);
  }
  // One frame at t; returns the level.
  int frame(double estimate_Bps, bool quiet, std::size_t reused_from = 16) {
    const int level = ctl.decide(t_ns, estimate_Bps, quiet);
    std::vector<std::uint64_t> bytes(profile.regions.size(), 0);
    bool sent[16] = {};
    for (std::size_t r = 0; r < profile.regions.size(); ++r) {
      if (r >= reused_from || !region_due(profile, r, level, frame_id)) continue;
      const double s = profile.regions[r].sampled ? quality_levels()[level].sampled_bytes_share : 1.0;
      bytes[r] = static_cast<std::uint64_t>(kF2Bytes[r] * s);
      sent[r] = true;
    }
    ctl.observe(level, bytes, std::span<const bool>(sent, profile.regions.size()));
    ++frame_id;
    t_ns += 33'333'333;
    levels.push_back(level);
    return level;
  }
  double t_s() const { return static_cast<double>(t_ns) * 1e-9; }
  Profile profile;
  LevelController ctl;
  std::int64_t t_ns = 0;
  std::uint64_t frame_id = 0;
  std::vector<int> levels;
};

// What fits level 4 and no better (the estimate of a path that shows only what it is sent).
double fits_level(const LevelController& ctl, int level) { return 1.01 * ctl.expected_Bps(level) / 0.85; }

TEST(LevelController, ProbesUpALevelAtATimeWhileThePathIsQuietAndHoldsWhatItProved) {
  const Profile f2 = load("F2");
  ProbeRun run(f2);
  const double low = fits_level(run.ctl, 4);
  for (int i = 0; i < 30; ++i) run.frame(low, false);
  ASSERT_EQ(run.levels.back(), 4) << "the estimate alone fits level 4";
  // The path got faster, but the estimate (app-limited) does not show it: only the probe does.
  ProbeRun no_probe = run;
  for (int i = 0; i < 90; ++i) no_probe.frame(low, false);
  EXPECT_EQ(no_probe.levels.back(), 4) << "without a quiet path there is no probe";
  EXPECT_EQ(no_probe.ctl.probes(), 0u);

  const double quiet_from = run.t_s();
  std::vector<double> step_at;
  for (int i = 0; i < 120; ++i) {
    const int before = run.levels.back();
    const int now = run.frame(low, true);
    EXPECT_LE(now, before) << "only up while quiet, frame " << i;
    EXPECT_GE(now, before - 1) << "one level at a time";
    if (now < before) step_at.push_back(run.t_s() - quiet_from);
  }
  ASSERT_EQ(step_at.size(), 4u);
  for (std::size_t i = 1; i < step_at.size(); ++i)
    EXPECT_GE(step_at[i] - step_at[i - 1], 0.25 - 1e-9) << "a step every probe interval, not faster";
  EXPECT_LE(step_at.back(), 1.5) << "level 0 within 1.5 s of the path being quiet";
  EXPECT_EQ(run.levels.back(), 0) << "held at 0 while quiet, although the estimate fits only level 4";
  EXPECT_EQ(run.ctl.probe_floor_level(), 0);
  EXPECT_EQ(run.ctl.probes(), 4u);
  EXPECT_EQ(run.ctl.probes_failed(), 0u);

  // The path slows for real (RTT up, incomplete frames): the floor is dropped and the estimate
  // takes over at once.
  const double fit5 = fits_level(run.ctl, 5);
  int frames_to_5 = 0;
  while (run.frame(fit5 * 0.5, false) < 5 && frames_to_5 < 60) ++frames_to_5;
  EXPECT_LE(frames_to_5, 1) << "a slowed path is followed at once";
  run.frame(fit5 * 0.5, false);
  EXPECT_EQ(run.ctl.probe_floor_level(), -1);
}

TEST(LevelController, AFailedProbeGoesBackAtOnceAndThatLevelWaitsLongerEachTime) {
  const Profile f2 = load("F2");
  ProbeRun run(f2);
  // A steady link that carries level 2 and no better: a frame at level 1 makes the path queue two
  // frames later (RTT up), until it drained again.
  const double est = fits_level(run.ctl, 2);
  int queue_frames = 0;
  std::vector<double> probe_at;
  for (int i = 0; i < 30 * 40; ++i) {
    const bool quiet = queue_frames == 0;
    const std::size_t n = run.levels.size();
    if (n >= 2 && run.levels[n - 2] < 2) queue_frames = 4;
    else if (queue_frames > 0) --queue_frames;
    const int before = n ? run.levels.back() : 0;
    const int level = run.frame(est, quiet);
    if (level < before && level == 1) probe_at.push_back(run.t_s());
  }
  std::size_t at_1 = 0;
  for (int l : run.levels) at_1 += l < 2;
  EXPECT_TRUE(std::none_of(run.levels.begin() + 30, run.levels.end(), [](int l) { return l == 0; })) << "never two levels above what fits";
  // Backoffs of 2, 4, 8, 16 s (the last one capped): five probes of level 1 in 40 s.
  ASSERT_GE(probe_at.size(), 3u);
  EXPECT_LE(probe_at.size(), 5u);
  for (std::size_t i = 1; i < probe_at.size(); ++i)
    EXPECT_GE(probe_at[i] - probe_at[i - 1], std::min(2.0 * (1 << (i - 1)), 16.0)) << "each failure doubles the wait";
  EXPECT_EQ(run.ctl.probes(), probe_at.size());
  EXPECT_EQ(run.ctl.probes_failed(), probe_at.size());
  EXPECT_LE(at_1, 3 * probe_at.size()) << "a failed probe goes back at the first frame that is not quiet";
  EXPECT_EQ(run.levels.back(), 2);
}

// The capacity probe's measure (a timed padding train): one jump to the best level it carries,
// held while the path stays quiet whatever the estimate; a jump that ends the quiet goes back at
// once, and the levels it reached wait out a failed probe's backoff.
TEST(LevelController, JumpsToTheLevelAMeasuredCapacityCarriesAndBacksOffWhenTheQuietEnds) {
  const Profile f2 = load("F2");
  ControllerConfig cfg;
  cfg.step_probe = false;
  ProbeRun run(f2, cfg);
  const double low = fits_level(run.ctl, 4);
  for (int i = 0; i < 60; ++i) run.frame(low, true);
  ASSERT_EQ(run.levels.back(), 4) << "quiet, but no step probe";
  EXPECT_EQ(run.ctl.probes(), 0u);
  EXPECT_FALSE(run.ctl.on_capacity(run.t_ns, low)) << "a capacity that carries no better level";
  const double carries_1 = 1.01 * run.ctl.expected_Bps(1) / cfg.up_headroom;
  ASSERT_LT(carries_1, run.ctl.expected_Bps(0) / cfg.up_headroom);
  ASSERT_TRUE(run.ctl.on_capacity(run.t_ns, carries_1));
  EXPECT_EQ(run.ctl.level(), 1) << "straight to the best level it carries, not one step";
  for (int i = 0; i < 30; ++i) EXPECT_EQ(run.frame(low, true), 1) << "held while quiet, frame " << i;
  EXPECT_EQ(run.ctl.probe_floor_level(), 1);
  EXPECT_EQ(run.ctl.capacity_jumps(), 1u);
  // The path stops being quiet: the estimate decides at once, and levels 0 and 1 wait.
  EXPECT_EQ(run.frame(low, false), 4);
  EXPECT_EQ(run.ctl.probes_failed(), 1u);
  EXPECT_FALSE(run.ctl.could_improve(run.t_ns) && run.ctl.level() == 1);
  run.frame(low, true);
  ASSERT_TRUE(run.ctl.on_capacity(run.t_ns, 100 * run.ctl.expected_Bps(0)));
  EXPECT_EQ(run.ctl.level(), 2) << "levels 0 and 1 are in their backoff";
  run.frame(low, false);  // that jump fails at once: back to 4
  EXPECT_EQ(run.levels.back(), 4);
  for (int i = 0; i < 30 * 5; ++i) run.frame(low, true);  // the backoffs (2 s, then 4 s for 2) run out
  ASSERT_TRUE(run.ctl.on_capacity(run.t_ns, 100 * run.ctl.expected_Bps(0)));
  EXPECT_EQ(run.ctl.level(), 0);
}

TEST(LevelController, AProbeOfMostlyReusedFramesProvesNothingWhenItMustCarryItsLevelsBytes) {
  const Profile f2 = load("F2");
  ControllerConfig cfg;
  cfg.probe_load_share = 0.7;
  ProbeRun run(f2, cfg);
  const double low = fits_level(run.ctl, 4);
  for (int i = 0; i < 30; ++i) run.frame(low, false);
  ASSERT_EQ(run.levels.back(), 4);
  // A fixation: the operator holds every region but the fovea, the frames carry its bytes only.
  // The first probe stays open at level 3 and goes no further.
  for (int i = 0; i < 60; ++i) run.frame(low, true, 1);
  EXPECT_EQ(run.levels.back(), 3);
  EXPECT_EQ(run.ctl.probes(), 1u);
  // The gaze moves on and the frames are whole again: the probes go on.
  for (int i = 0; i < 60; ++i) run.frame(low, true);
  EXPECT_EQ(run.levels.back(), 0);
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
