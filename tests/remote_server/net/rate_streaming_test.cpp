// Rate control between the two daemons on loopback (docs/RATE.md): region reuse on a static map
// with a scripted gaze sends far fewer bytes while the operator's cloud stays what a from-scratch
// frame gives; hostile feedback neither lifts an operator over the cap nor hurts another.
#include <gtest/gtest.h>

#include <boost/asio.hpp>
#include <nlohmann/json.hpp>
#include <numbers>
#include <thread>

#include <spdlog/spdlog.h>

#include "fovea/client/net/client.hpp"
#include "fovea/common/acuity_error.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea_test_data.hpp"
#include "remote_server/net/hostile_client.hpp"
#include "remote_server/net/loopback_fixture.hpp"

namespace fovea {
namespace {

using test::RunningServer;

/// Fixations on three targets (0.8 s each, tremor of 0.05°) joined by saccades of 150 ms, a
/// deterministic stand-in for the scripted gaze.
class FixateAndSaccade final : public client::GazeSource {
 public:
  std::optional<client::Gaze> at(double t) override {
    static const Eigen::Vector3d targets[3] = {{0.1, 0.05, 1}, {-0.25, 0.1, 1}, {0.2, -0.15, 1}};
    const double phase = std::fmod(t, 2.85);
    const int i = static_cast<int>(phase / 0.95);
    const double in = phase - i * 0.95;
    Eigen::Vector3d d = targets[i].normalized();
    if (in < 0.15) {  // saccade from the previous target
      const Eigen::Vector3d from = targets[(i + 2) % 3].normalized();
      d = (from + (d - from) * (in / 0.15)).normalized();
    } else {
      const double a = 0.05 * std::numbers::pi / 180;
      d = (d + Eigen::Vector3d(a * std::sin(t * 37), a * std::cos(t * 53), 0)).normalized();
    }
    client::Gaze g;
    g.direction = frames::dir_U_from_O(d);
    return g;
  }
  double rate_hz() const override { return 120; }
  std::string describe() const override { return "fixate-and-saccade"; }
};

class RateStreaming : public test::OfficeMapTest {
 protected:
};

struct Kept {
  Cloud cloud;
  client::Gaze gaze;
  unsigned reused = 0;
};

/// The decoded cloud of a from-scratch F2 frame for `ray` (every region built and encoded).
Cloud from_scratch(std::span<const Point> map, const GazeRay& ray, const Profile& p) {
  const auto codec = codec::make_codec(p.codec, "F2");
  const FoveatedFrame f = foveate(map, ray, p);
  Cloud out;
  for (const FoveatedRegion& r : f.regions) {
    if (r.points.empty()) continue;
    const auto d = codec::decode(codec::encode(*codec, r.points, {r.voxel_size_m}));
    out.insert(out.end(), d.points.begin(), d.points.end());
  }
  return out;
}

TEST_F(RateStreaming, ReuseSendsAThirdOfTheBytesAndTheOperatorSeesTheSameFrames) {
  const Profile f2 = load_profile(test::source_dir() + "/config/profiles/F2.yaml");
  const auto snap = map_->latest();
  ASSERT_TRUE(snap);
  struct Run {
    client::RunSummary sum;
    std::vector<Kept> kept;
  };
  auto run = [&](const std::string& mode, std::uint16_t port) {
    auto cfg = test::loopback_server_config(port);
    cfg.rate_control = mode;
    RunningServer s(cfg, map_);
    auto ccfg = test::loopback_client_config(port, 4.5);
    client::Client c(ccfg, std::make_unique<FixateAndSaccade>());
    Run r;
    std::size_t n = 0;
    c.set_frame_callback([&](const client::FrameOut& f) {
      if (++n % 12 != 0 || !f.frame->complete || !f.gaze) return;
      Kept k;
      k.gaze = *f.gaze;
      k.reused = f.frame->reused;
      for (const auto& reg : f.frame->regions) k.cloud.insert(k.cloud.end(), reg->points.begin(), reg->points.end());
      r.kept.push_back(std::move(k));
    });
    r.sum = c.run(false);
    return r;
  };
  const Run off = run("off", 21400);
  const Run on = run("auto", 21410);
  ASSERT_TRUE(off.sum.fatal_error.empty() && on.sum.fatal_error.empty()) << off.sum.fatal_error << on.sum.fatal_error;
  ASSERT_GE(off.sum.frames, 30u);
  ASSERT_GE(on.sum.frames, 30u);
  EXPECT_GE(on.sum.complete_frames * 10, on.sum.frames * 9);
  // Bytes a second at the same frame rate: the frames' encoded bytes (manifests) over the frames.
  const double off_Bpf = off.sum.frame_bytes.mean(), on_Bpf = on.sum.frame_bytes.mean();
  EXPECT_LE(on_Bpf * 3, off_Bpf) << "F2 bytes a frame: off " << off_Bpf << ", auto " << on_Bpf;
  EXPECT_GT(on.sum.regions_reused, on.sum.frames) << "a static map and fixations: regions are reused";
  EXPECT_EQ(on.sum.quality_level.mean(), 0.0) << "loopback: level 0 throughout";

  // Each kept frame against a from-scratch frame for the same gaze: as many points (within 10 %)
  // and nothing the eye resolves lost beyond what the profile itself loses (+1 point in 100).
  const auto acuity = f2.acuity;
  std::size_t compared = 0, with_reuse = 0;
  for (const Kept& k : on.kept) {
    const GazeRay ray{frames::point_O_from_U(k.gaze.head_position_cm), frames::dir_O_from_U(k.gaze.direction)};
    const Cloud scratch = from_scratch(snap->points, ray, f2);
    ASSERT_FALSE(scratch.empty());
    EXPECT_NEAR(static_cast<double>(k.cloud.size()), static_cast<double>(scratch.size()), 0.1 * scratch.size());
    const double lost_scratch = acuity_error_share(snap->points, scratch, ray, acuity).share;
    const double lost_seen = acuity_error_share(snap->points, k.cloud, ray, acuity).share;
    EXPECT_LE(lost_seen, lost_scratch + 0.01) << "frame with " << k.reused << " regions reused";
    ++compared;
    with_reuse += k.reused > 0;
    if (compared == 8) break;
  }
  EXPECT_GE(compared, 4u);
  EXPECT_GE(with_reuse, 2u) << "the comparison covered frames with reused regions";
}

TEST_F(RateStreaming, HostileFeedbackNeitherLiftsTheCapNorHurtsAnotherOperator) {
  auto cfg = test::loopback_server_config(21420);
  cfg.rate_control = "auto";
  cfg.max_rate_MBps = 2.0;
  RunningServer s(cfg, map_);
  boost::asio::io_context ioc;
  test::HostileClient h(ioc, 21420);
  ASSERT_TRUE(h.handshake("liar"));
  h.send(test::HostileClient::gaze(1, {0, 0, 0}, {1, 0, 0}));
  // A victim on the same server, streaming all along.
  client::Client victim(test::loopback_client_config(21420, 3.0), std::make_unique<FixateAndSaccade>());
  client::RunSummary vsum;
  std::thread vt([&] { vsum = victim.run(false); });
  const auto t_end = std::chrono::steady_clock::now() + std::chrono::milliseconds(2500);
  std::uint64_t sent = 0;
  double claimed = 0;
  while (std::chrono::steady_clock::now() < t_end) {
    claimed += 1e15;
    protocol::RateFeedback fb{static_cast<std::uint64_t>(claimed), sent, sent, sent % 3 ? std::nanf("") : 1e30f};
    if (!h.try_send(fb)) break;
    // And capacity probe reports of absurd rates for trains never sent (ids guessed).
    if (!h.try_send(protocol::ProbeReport{sent, 0xFFFFFFFFu, 1})) break;
    ++sent;
    if (sent % 200 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  // The liar's statistics: the flood was refused, the estimate never passed the cap.
  std::optional<nlohmann::json> stats;
  for (int i = 0; i < 200 && !stats; ++i) {
    auto m = test::read_message(*h.control, 2000);
    if (!m) break;
    if (auto* st = std::get_if<protocol::Statistics>(&*m)) {
      auto j = nlohmann::json::parse(st->json);
      if (j.contains("rate")) stats = j;
    }
  }
  vt.join();
  ASSERT_TRUE(stats) << "no statistics with rate figures";
  EXPECT_GT(sent, 1000u);
  // One report per 50 ms gets through (2.5 s of flood: ~50), the rest is counted and dropped.
  const auto admitted = (*stats)["rate"]["feedback_admitted"].get<std::uint64_t>();
  const auto refused = (*stats)["rate"]["feedback_rate_limited"].get<std::uint64_t>() +
                       (*stats)["rate"]["feedback_malformed"].get<std::uint64_t>();
  EXPECT_LE(admitted, 60u);
  EXPECT_GT(refused, 1000u);
  EXPECT_LE((*stats)["rate_estimate_MBps"].get<double>(), 2.0);
  // No train was in flight for the liar (no probe stream): every probe report was refused.
  EXPECT_EQ((*stats)["rate"]["capacity_probe"]["reports"].get<std::uint64_t>(), 0u);
  EXPECT_GT((*stats)["rate"]["capacity_probe"]["reports_refused"].get<std::uint64_t>(), 1000u);
  // The other operator streamed as usual.
  EXPECT_TRUE(vsum.fatal_error.empty()) << vsum.fatal_error;
  EXPECT_GE(vsum.frames, 30u);
  EXPECT_GE(vsum.complete_frames * 10, vsum.frames * 9);
}

}  // namespace
}  // namespace fovea
