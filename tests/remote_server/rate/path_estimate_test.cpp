#include "fovea/server/rate/path_estimate.hpp"

#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <thread>
#include <vector>

#include "sim_link.hpp"

namespace fovea::rate {
namespace {

struct Fd {
  int fd = -1;
  explicit Fd(int f) : fd(f) {}
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

TEST(TcpInfo, ReadsAckedBytesAndDeliveryRateOfALoopbackSocket) {
  Fd listener(::socket(AF_INET, SOCK_STREAM, 0));
  ASSERT_GE(listener.fd, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;  // any free port
  ASSERT_EQ(::bind(listener.fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  ASSERT_EQ(::listen(listener.fd, 1), 0);
  socklen_t len = sizeof addr;
  ASSERT_EQ(::getsockname(listener.fd, reinterpret_cast<sockaddr*>(&addr), &len), 0);
  Fd sender(::socket(AF_INET, SOCK_STREAM, 0));
  ASSERT_EQ(::connect(sender.fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
  Fd receiver(::accept(listener.fd, nullptr, nullptr));
  ASSERT_GE(receiver.fd, 0);

  const auto before = read_tcp_info(sender.fd);
  ASSERT_TRUE(before);
  constexpr std::size_t kBytes = 4u << 20;
  std::thread reader([&] {
    std::vector<char> buf(1 << 16);
    std::size_t got = 0;
    while (got < kBytes) {
      const ssize_t n = ::read(receiver.fd, buf.data(), buf.size());
      if (n <= 0) break;
      got += static_cast<std::size_t>(n);
    }
  });
  std::vector<char> data(kBytes, 'x');
  std::size_t sent = 0;
  while (sent < kBytes) {
    const ssize_t n = ::write(sender.fd, data.data() + sent, kBytes - sent);
    ASSERT_GT(n, 0);
    sent += static_cast<std::size_t>(n);
  }
  reader.join();
  std::optional<TcpSample> after;
  for (int i = 0; i < 200; ++i) {  // the last ACKs may trail the reader by a moment
    after = read_tcp_info(sender.fd);
    ASSERT_TRUE(after);
    if (after->bytes_acked - before->bytes_acked >= kBytes) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_GE(after->bytes_acked - before->bytes_acked, kBytes);
  EXPECT_GT(after->delivery_rate_Bps, 1'000'000u) << "loopback delivers far more than 1 MB/s";
  EXPECT_EQ(after->notsent_bytes, 0u);
  EXPECT_GT(after->rtt_us, 0u);

  // Not a TCP socket: a clear error, no sample.
  int pipe_fds[2];
  ASSERT_EQ(::pipe(pipe_fds), 0);
  std::string error;
  EXPECT_FALSE(read_tcp_info(pipe_fds[0], &error));
  EXPECT_NE(error.find("TCP_INFO"), std::string::npos) << error;
  ::close(pipe_fds[0]);
  ::close(pipe_fds[1]);
}

// Frames of `bytes` split over the sockets, at 30 fps, through a SimLink; TCP_INFO is read just
// before each frame is queued. Returns the estimate after `seconds`.
double run_frames(PathEstimator& est, sim::SimLink& link, const std::vector<std::uint64_t>& bytes, double seconds) {
  const int frames = static_cast<int>(seconds * 30);
  for (int f = 0; f < frames; ++f) {
    const auto info = link.tcp_info();
    est.on_sockets(link.now_ns(), info);
    std::uint64_t dropped = 0;
    for (std::size_t s = 0; s < bytes.size(); ++s) dropped += link.send(s, bytes[s]);
    est.on_dropped(link.now_ns(), dropped);
    link.run_ms(f % 3 == 2 ? 34 : 33);
  }
  return est.estimate_Bps();
}

TEST(PathEstimator, FindsTheRateOfASaturatedLinkAndOfAnIdleOne) {
  PathEstimatorConfig cfg;
  cfg.max_rate_Bps = 50e6;
  {
    // 10 Mbit/s = 1.25 MB/s, offered 3.5 MB/s (F2 at level 0): saturated.
    PathEstimator est(cfg);
    sim::SimLink link(5, 1.25e6);
    const double e = run_frames(est, link, {30000, 20000, 25000, 20000, 22000}, 3.0);
    EXPECT_TRUE(est.congested());
    EXPECT_NEAR(e, 1.25e6, 0.1 * 1.25e6);
  }
  {
    // 100 Mbit/s = 12.5 MB/s, offered 1.2 MB/s: never congested, so nothing lowers the optimistic
    // start (the cap); in particular not the sending rate.
    PathEstimator est(cfg);
    sim::SimLink link(5, 12.5e6);
    const double e = run_frames(est, link, {10000, 8000, 8000, 7000, 7000}, 3.0);
    EXPECT_FALSE(est.congested());
    EXPECT_GE(e, 12.5e6) << "at least what the link carries, never the 1.2 MB/s sent";
  }
  {
    // The cap holds whatever the link: loopback-fast, cap 2 MB/s.
    PathEstimatorConfig capped = cfg;
    capped.max_rate_Bps = 2e6;
    PathEstimator est(capped);
    sim::SimLink link(5, 1e9);
    EXPECT_LE(run_frames(est, link, {30000, 20000, 25000, 20000, 22000}, 2.0), 2e6);
  }
}

TEST(PathEstimator, HostileFeedbackCannotRaiseTheEstimateNorFloodIt) {
  PathEstimatorConfig cfg;
  cfg.max_rate_Bps = 5e6;
  PathEstimator est(cfg);
  FeedbackGate gate;  // one report per 50 ms
  sim::SimLink link(5, 1.25e6);
  const std::vector<std::uint64_t> bytes{30000, 20000, 25000, 20000, 22000};
  run_frames(est, link, bytes, 2.0);
  const double honest = est.estimate_Bps();
  ASSERT_NEAR(honest, 1.25e6, 0.15e6);

  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  std::int64_t t = link.now_ns();
  double claimed = 0;
  // A flood: 1000 reports in 1 s, claiming absurd rates, NaN, infinities, negative counters.
  for (int i = 0; i < 1000; ++i) {
    t += 1'000'000;
    claimed += 1e12;  // a terabyte a millisecond
    ClientFeedback f{claimed, 30.0 * i, 30.0 * i, 1.0, 1e15};  // and a petabyte a second of dispersion
    if (i % 7 == 1) f.received_bytes = nan;
    if (i % 7 == 4) f.dispersion_Bps = i % 2 ? nan : -inf;
    if (i % 7 == 2) f.latency_p50_ms = inf;
    if (i % 7 == 3) f.frames_complete = -5;
    if (gate.admit(t, f)) est.on_feedback(t, f);
    if (i % 33 == 0) {
      link.run_ms(1);
      est.on_sockets(link.now_ns(), link.tcp_info());
      for (std::size_t s = 0; s < bytes.size(); ++s) est.on_dropped(link.now_ns(), link.send(s, bytes[s]));
    }
  }
  EXPECT_LE(gate.admitted(), 21u) << "at most one report per 50 ms gets through";
  EXPECT_GE(gate.rate_limited() + gate.malformed(), 979u);
  EXPECT_GT(gate.malformed(), 0u);
  EXPECT_LE(est.estimate_Bps(), 1.1 * honest) << "claims of a huge rate must not raise the estimate while the path queues";
  EXPECT_LE(est.estimate_Bps(), cfg.max_rate_Bps);
  EXPECT_TRUE(std::isfinite(est.estimate_Bps()));

  // Where the path does not queue, the dispersion claim lifts the estimate to the cap, not beyond,
  // and the first queue takes it down again to what gets through.
  PathEstimator lifted(cfg);
  FeedbackGate gate2;
  sim::SimLink link3(5, 1.25e6);
  run_frames(lifted, link3, bytes, 2.0);
  link3.run_ms(2000);  // drained: no queue from here
  const double before = lifted.estimate_Bps();
  for (int i = 0; i < 40; ++i) {
    link3.run_ms(50);
    const std::int64_t now = link3.now_ns();
    const ClientFeedback f{0, 0, 0, 0, 1e15};
    if (gate2.admit(now, f)) lifted.on_feedback(now, f);
    lifted.on_sockets(now, link3.tcp_info());
    EXPECT_LE(lifted.estimate_Bps(), cfg.max_rate_Bps);
  }
  EXPECT_EQ(lifted.dispersion_Bps(), cfg.max_rate_Bps) << "the claim is clamped to the cap";
  EXPECT_GT(lifted.estimate_Bps(), 2 * before) << "an uncongested path: the claim counts, up to the cap";
  run_frames(lifted, link3, bytes, 2.0);
  EXPECT_LE(lifted.estimate_Bps(), 1.1 * 1.25e6) << "the queue wins over the claim: no more than the link carries";

  // A client that claims it received nothing only lowers its own estimate, never below the floor.
  PathEstimator low(cfg);
  sim::SimLink link2(5, 1.25e6);
  run_frames(low, link2, bytes, 1.0);
  for (int i = 0; i < 20; ++i) {
    const std::int64_t now = link2.now_ns() + 100'000'000LL * i;
    low.on_feedback(now, ClientFeedback{0, 0, 0, 0});
  }
  run_frames(low, link2, bytes, 0.5);
  EXPECT_GE(low.estimate_Bps(), cfg.min_rate_Bps);
  EXPECT_LE(low.estimate_Bps(), 1.25e6 * 1.1);
}

TEST(PathEstimator, IncompleteFramesAndRisingLatencyReportedByTheOperatorMeanCongestion) {
  {
    // A stream far below the estimate (loopback): a late frame is the machine's, not the path's.
    PathEstimator idle;
    idle.on_feedback(0, {0, 0, 0, 40});
    idle.on_feedback(200'000'000, {1e5, 6, 1, 400});
    idle.on_sockets(200'000'000, std::vector<std::optional<TcpSample>>{TcpSample{}});
    EXPECT_FALSE(idle.congested());
  }
  PathEstimatorConfig cfg;
  cfg.feedback_load_share = 0;  // the reports themselves
  PathEstimator est(cfg);
  std::int64_t t = 0;
  est.on_feedback(t, {0, 0, 0, 40});
  t += 200'000'000;
  est.on_feedback(t, {1e5, 6, 6, 40});
  EXPECT_DOUBLE_EQ(est.complete_share(), 1.0);
  est.on_sockets(t, std::vector<std::optional<TcpSample>>{TcpSample{}});
  EXPECT_FALSE(est.congested());
  t += 200'000'000;
  est.on_feedback(t, {2e5, 12, 8, 40});  // 2 of 6 frames complete
  EXPECT_NEAR(est.complete_share(), 2.0 / 6, 1e-12);
  est.on_sockets(t, std::vector<std::optional<TcpSample>>{TcpSample{}});
  EXPECT_TRUE(est.congested());
  t += 1'000'000'000;
  est.on_feedback(t, {3e5, 42, 38, 40});
  est.on_sockets(t, std::vector<std::optional<TcpSample>>{TcpSample{}});
  EXPECT_FALSE(est.congested()) << "the signal expires";
  t += 200'000'000;
  est.on_feedback(t, {4e5, 48, 44, 140});  // latency 100 ms above its minimum
  est.on_sockets(t, std::vector<std::optional<TcpSample>>{TcpSample{}});
  EXPECT_TRUE(est.congested());
}

// TCP_INFO as BBR shows it on a link that went 10 → 40 Mbit/s: the sender paces at its old, low
// rate, so unsent bytes wait in its kernel while the path stays empty (RTT at its minimum). That
// backlog is not a queue: the estimate follows the non-app-limited delivery rate up. A backlog with
// the RTT risen (a queue on the path), or with no RTT known, still means congestion.
// quiet(): what lets the controller probe a better level than the (app-limited) estimate.
// The slow upward guess of an uncongested, app-limited path stops at a fresh measure of the
// capacity probe (a timed padding train), and goes on once the measure is older than 2 s.
TEST(PathEstimator, TheUpwardGuessStopsAtAFreshCapacityMeasure) {
  PathEstimatorConfig cfg;
  cfg.max_rate_Bps = 50e6;
  cfg.pacing_rtt_share = 0;  // stream.pacing_backlog: false (the default): unsent bytes are a queue
  PathEstimator est(cfg);
  std::int64_t t = 0;
  std::uint64_t acked = 0;
  auto sample = [&](PathEstimator& e, std::uint32_t notsent) {
    acked += 33'333;  // 1 MB/s gets through
    e.on_sockets(t, std::vector<std::optional<TcpSample>>{TcpSample{acked, 0, true, notsent, 40'000, 40'000, 0}});
  };
  for (int i = 0; i < 60; ++i, t += 33'333'333) sample(est, 100'000);  // a queue: down to what gets through
  ASSERT_LT(est.estimate_Bps(), 1.1e6);
  PathEstimator guessing = est;
  const std::int64_t t0 = t;
  for (int i = 0; i < 180; ++i, t += 33'333'333) {
    if (i % 15 == 0) est.on_capacity(t, 1.15e6);
    sample(est, 0);
  }
  t = t0;
  acked -= 180 * 33'333;
  for (int i = 0; i < 180; ++i, t += 33'333'333) sample(guessing, 0);
  EXPECT_LE(est.estimate_Bps(), 1.15e6 + 1) << "measured: no guess above the measure";
  EXPECT_GT(guessing.estimate_Bps(), 1.2e6) << "without a measure the guess goes on (4 %/s)";
}

TEST(PathEstimator, QuietNeedsTheRttAtItsMinimumNoDropsAndWholeFrames) {
  PathEstimator est;
  std::int64_t t = 0;
  std::uint64_t acked = 0;
  auto sample = [&](std::uint32_t rtt_us, std::uint32_t min_rtt_us, std::uint32_t notsent = 0) {
    t += 33'333'333;
    acked += 30'000;
    TcpSample s;
    s.bytes_acked = acked;
    s.delivery_rate_Bps = 900'000;
    s.app_limited = true;
    s.notsent_bytes = notsent;
    s.rtt_us = rtt_us;
    s.min_rtt_us = min_rtt_us;
    TcpSample other = s;
    other.rtt_us = 40'500;  // a second socket, always at its minimum
    other.min_rtt_us = 40'000;
    est.on_sockets(t, std::vector<std::optional<TcpSample>>{s, other});
    return est.quiet();
  };
  EXPECT_TRUE(sample(41'000, 40'000)) << "RTT at its minimum";
  EXPECT_TRUE(sample(41'000, 40'000, 60'000)) << "unsent bytes with the RTT at its minimum: the sender's own pacing";
  EXPECT_FALSE(sample(53'000, 40'000)) << "13 ms over the minimum on one socket: a queue on the path";
  EXPECT_FALSE(sample(0, 0)) << "no RTT known";
  EXPECT_TRUE(sample(51'000, 40'000)) << "within 1.25 x minimum + 2 ms";
  est.on_dropped(t, 1);
  EXPECT_FALSE(sample(41'000, 40'000)) << "a chunk dropped by latest-wins";
  EXPECT_TRUE(sample(41'000, 40'000));
  // The operator reports incomplete frames. The stream is far below the estimate (the cap), so the
  // report does not lower the estimate, but it ends the quiet for 0.3 s.
  const double cap = est.estimate_Bps();
  est.on_feedback(t, {1e6, 10, 10, 60, 0});
  est.on_feedback(t + 200'000'000, {2e6, 16, 12, 60, 0});
  t += 200'000'000;
  EXPECT_FALSE(sample(41'000, 40'000)) << "a third of the frames incomplete";
  EXPECT_EQ(est.estimate_Bps(), cap);
  for (int i = 0; i < 7; ++i) sample(41'000, 40'000);
  EXPECT_FALSE(est.quiet()) << "still within 0.3 s of the report";
  for (int i = 0; i < 3; ++i) sample(41'000, 40'000);
  EXPECT_TRUE(est.quiet());
}

TEST(PathEstimator, APacingBacklogWithTheRttAtItsMinimumIsNotCongestion) {
  struct Step {
    double rate_Bps;  // delivery rate and acknowledged bytes a second
    std::uint32_t rtt_us;
  };
  auto run = [](PathEstimator& est, std::uint64_t& acked, std::int64_t& t, Step step, double seconds, std::uint32_t min_rtt_us,
                int* congested_samples = nullptr) {
    for (int i = 0; i < static_cast<int>(seconds * 30); ++i) {
      t += 33'333'333;
      acked += static_cast<std::uint64_t>(step.rate_Bps / 30);
      TcpSample s;
      s.bytes_acked = acked;
      s.delivery_rate_Bps = static_cast<std::uint64_t>(step.rate_Bps);
      s.app_limited = false;  // the socket has a backlog: not app-limited
      s.notsent_bytes = 60'000;
      s.rtt_us = step.rtt_us;
      s.min_rtt_us = min_rtt_us;
      est.on_sockets(t, std::vector<std::optional<TcpSample>>{s});
      if (congested_samples && est.congested()) ++*congested_samples;
    }
  };
  auto scenario = [&](PathEstimatorConfig cfg, std::uint32_t min_rtt_us, int* congested_after) {
    PathEstimator est(cfg);
    std::uint64_t acked = 0;
    std::int64_t t = 0;
    run(est, acked, t, {1.25e6, 140'000}, 1.5, min_rtt_us);  // 10 Mbit/s, a queue on the path: RTT 140 ms
    EXPECT_TRUE(est.congested());
    EXPECT_LE(est.estimate_Bps(), 1.3e6);
    // The link recovers: the queue drains (RTT back at 41 ms) and BBR's pacing rate climbs; the
    // frames, sized for the old rate, still leave 60 kB unsent.
    for (double r : {1.25e6, 1.6e6, 2.0e6, 2.5e6, 3.2e6, 4.0e6, 5.0e6}) run(est, acked, t, {r, 41'000}, 0.25, min_rtt_us, congested_after);
    return est.estimate_Bps();
  };
  PathEstimatorConfig cfg;
  int congested = 0;
  const double paced = scenario(cfg, 40'000, &congested);
  EXPECT_EQ(congested, 0) << "a backlog with the RTT at its minimum is the sender's pacing";
  EXPECT_GE(paced, 4.0e6) << "the estimate follows the delivery rate up";

  int congested_unknown = 0;
  const double unknown = scenario(cfg, 0, &congested_unknown);  // no minimum RTT known: a queue
  EXPECT_GT(congested_unknown, 40);
  EXPECT_LE(unknown, 1.3e6);

  PathEstimatorConfig off = cfg;
  off.pacing_rtt_share = 0;  // stream.pacing_backlog: false
  int congested_off = 0;
  const double held = scenario(off, 40'000, &congested_off);
  EXPECT_GT(congested_off, 40);
  EXPECT_LE(held, 1.3e6) << "without the distinction the backlog holds the estimate at the old rate";

  // BBR on a slow link keeps the path's queue empty too: its pacing backlog is then what the path
  // gives, and the estimate follows what gets through down to it (from the cap, where it starts).
  PathEstimator slow(cfg);
  std::uint64_t slow_acked = 0;
  std::int64_t slow_t = 0;
  run(slow, slow_acked, slow_t, {1.25e6, 41'000}, 1.0, 40'000);
  EXPECT_NEAR(slow.estimate_Bps(), 1.25e6, 0.1e6) << "a pacing backlog: the estimate is what gets through";
  EXPECT_EQ(slow.pacing_backlog_bytes(), 60'000u);

  // Loopback: the RTT is always near its minimum, and with app-limited samples only there is no
  // capacity sample. A backlog then holds the estimate (at the cap): the throughput alone is the
  // sending rate, and following it would talk the controller into ever lower levels.
  PathEstimator loop(cfg);
  std::uint64_t loop_acked = 0;
  for (int i = 1; i <= 30; ++i) {
    loop_acked += 100'000;
    TcpSample s;
    s.bytes_acked = loop_acked;
    s.delivery_rate_Bps = 3'000'000;
    s.app_limited = true;
    s.notsent_bytes = 60'000;
    s.rtt_us = 60;
    s.min_rtt_us = 40;
    loop.on_sockets(i * 33'333'333LL, std::vector<std::optional<TcpSample>>{s});
    EXPECT_FALSE(loop.congested());
  }
  EXPECT_EQ(loop.estimate_Bps(), cfg.max_rate_Bps);

  // The same backlog while the path queues (RTT 90 ms over a 40 ms minimum): congestion.
  PathEstimator queued(cfg);
  std::uint64_t acked = 0;
  std::int64_t t = 0;
  int queued_samples = 0;
  run(queued, acked, t, {1.25e6, 90'000}, 1.0, 40'000, &queued_samples);
  EXPECT_EQ(queued_samples, 30);
  EXPECT_EQ(queued.pacing_backlog_bytes(), 0u);
  EXPECT_EQ(queued.queue_backlog_bytes(), 60'000u);
  EXPECT_LE(queued.estimate_Bps(), 1.3e6);
}

}  // namespace
}  // namespace fovea::rate
