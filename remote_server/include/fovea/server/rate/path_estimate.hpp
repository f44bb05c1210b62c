#pragma once
// What one operator's path delivers, for rate control (issue 18): from the kernel's TCP_INFO of the
// operator's region sockets and from the operator's own feedback (bytes received, complete share,
// latency), with every time injected (nanoseconds on the caller's monotonic clock).
// Owns: the estimate and the policy that makes hostile feedback harmless: feedback is rate-limited
// (FeedbackGate), must be finite and in range, and its one upward claim (the dispersion measure)
// is clamped to max_rate_Bps and dropped at the next queue, as is the estimate. Not thread-safe: one estimator per operator, on one thread.
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace fovea::rate {

/// The TCP_INFO fields rate control uses, of one socket.
struct TcpSample {
  std::uint64_t bytes_acked = 0;        ///< tcpi_bytes_acked: cumulative
  std::uint64_t delivery_rate_Bps = 0;  ///< tcpi_delivery_rate: the last delivery-rate sample
  bool app_limited = false;             ///< tcpi_delivery_rate_app_limited
  std::uint32_t notsent_bytes = 0;      ///< tcpi_notsent_bytes: queued, not yet sent
  std::uint32_t rtt_us = 0;             ///< tcpi_rtt (smoothed); 0: unknown
  std::uint32_t min_rtt_us = 0;         ///< tcpi_min_rtt; 0: unknown
  std::uint64_t pacing_rate_Bps = 0;    ///< tcpi_pacing_rate (statistics only)
  std::uint32_t snd_cwnd = 0;           ///< tcpi_snd_cwnd: congestion window, segments
  std::uint32_t snd_mss = 0;            ///< tcpi_snd_mss: bytes a segment
  std::uint32_t unacked = 0;            ///< tcpi_unacked: segments in flight
};

/// Reads TCP_INFO of a connected TCP socket; nullopt (with `error` set when given) when the call
/// fails or the kernel's struct lacks the fields.
std::optional<TcpSample> read_tcp_info(int fd, std::string* error = nullptr);

/// One feedback report of the operator, as it came off the wire (not trusted).
struct ClientFeedback {
  double received_bytes = 0;     ///< cumulative bytes of region chunks received
  double frames_released = 0;    ///< cumulative frames released by the sync buffer
  double frames_complete = 0;    ///< cumulative frames with every region new
  double latency_p50_ms = 0;     ///< motion-to-photon p50 over the last second
  double dispersion_Bps = 0;     ///< the frames' arrival rate (DispersionMeter); 0: none
};

/// Accepts at most one feedback per min_interval_ns and only finite, non-negative values; counts
/// what it refuses. A flood costs one comparison a message.
class FeedbackGate {
 public:
  explicit FeedbackGate(std::int64_t min_interval_ns = 50'000'000) : min_interval_ns_(min_interval_ns) {}
  /// Whether `f`, arriving at now_ns, should reach the estimator.
  bool admit(std::int64_t now_ns, const ClientFeedback& f);
  std::uint64_t admitted() const { return admitted_; }
  std::uint64_t rate_limited() const { return rate_limited_; }
  std::uint64_t malformed() const { return malformed_; }

 private:
  std::int64_t min_interval_ns_;
  std::optional<std::int64_t> last_ns_;
  std::uint64_t admitted_ = 0, rate_limited_ = 0, malformed_ = 0;
};

struct PathEstimatorConfig {
  double max_rate_Bps = 125e6;       ///< stream.max_rate_MBps: never estimate above it
  double min_rate_Bps = 64e3;        ///< floor, so that a lying client still gets its fovea
  double window_s = 0.5;             ///< throughput window over acknowledged bytes
  double up_time_constant_s = 0.3;   ///< how fast the estimate may rise (exponential)
  double capacity_window_s = 2.0;    ///< the delivery-rate samples' maximum is taken over this
  double congestion_decrease = 0.85; ///< a sample with a queue: at most this factor down
  double feedback_decrease = 0.9;    ///< an operator report of incomplete frames or rising latency ...
  double feedback_load_share = 0.5;  ///< ... counts while the throughput is at least this share of the estimate
  double probe_after_s = 1.0;        ///< uncongested this long: probe upwards ...
  double probe_per_s = 0.04;         ///< ... by this share a second
  std::uint64_t backlog_bytes = 16 * 1024;  ///< unsent bytes over all sockets that mean "queue building"
  /// A socket's unsent bytes are its own pacing's (BBR holding them back at an old, low pacing
  /// rate), not a queue on the path, while its smoothed RTT stays within this share of its minimum
  /// plus pacing_rtt_slack_us. Such a backlog is not congestion. Needs both RTTs (0: unknown, and
  /// the backlog counts as a queue); 0 here: every backlog counts as a queue.
  double pacing_rtt_share = 1.25;
  std::uint32_t pacing_rtt_slack_us = 2000;
  double latency_rise_ms = 60;       ///< operator's latency above its minimum that means congestion
  double incomplete_share = 0.2;     ///< share of incomplete frames in a feedback interval: congestion
  /// The path is quiet (quiet()) while every socket's smoothed RTT is within this share of its
  /// minimum plus quiet_rtt_slack_us, no chunk was dropped and the operator's last report showed
  /// whole frames (at most incomplete_share missing, latency not risen) for quiet_feedback_s.
  double quiet_rtt_share = 1.25;
  std::uint32_t quiet_rtt_slack_us = 2000;
  double quiet_feedback_s = 0.3;
};

class PathEstimator {
 public:
  explicit PathEstimator(PathEstimatorConfig cfg = {});

  /// TCP_INFO of the operator's region sockets at now_ns (one entry per socket, same order each
  /// call; a socket that could not be read is nullopt).
  void on_sockets(std::int64_t now_ns, std::span<const std::optional<TcpSample>> sockets);
  /// Chunks the server dropped for this operator (latest-wins) since the last call: congestion.
  void on_dropped(std::int64_t now_ns, std::uint64_t chunks);
  /// Feedback that passed a FeedbackGate. Values are clamped. A report of incomplete frames or rising
  /// latency lowers the estimate one step and pauses the probing; the dispersion measure is a
  /// capacity sample, clamped to max_rate_Bps, that counts like TCP's own until the next queue.
  void on_feedback(std::int64_t now_ns, const ClientFeedback& f);
  /// A capacity sample from the capacity probe (a timed padding train), clamped to max_rate_Bps:
  /// it counts like TCP's own until the next queue. While it is fresh (capacity_window_s), the
  /// slow upward probe of an uncongested path stops at it: the path was measured, not guessed.
  void on_capacity(std::int64_t now_ns, double capacity_Bps);

  /// The path's rate, bytes per second, in [min_rate_Bps, max_rate_Bps].
  double estimate_Bps() const { return estimate_Bps_; }
  /// Whether the last interval showed a queue, drops, incomplete frames or rising latency.
  bool congested() const { return congested_; }
  /// Whether the last sample showed a quiet path: every socket's RTT near its minimum (a socket
  /// with no RTT known is not quiet), no chunk dropped, and no operator report of incomplete
  /// frames or risen latency for quiet_feedback_s (whatever the load). Unsent bytes alone do not
  /// end it: with the RTT at its minimum they are the sender's own pacing. What allows the
  /// controller to probe a better level than the estimate says.
  bool quiet() const { return quiet_; }
  /// Throughput over the window (acknowledged bytes per second).
  double throughput_Bps() const { return throughput_Bps_; }
  /// What the operator says it received per second (on the server's clock; reported, not used).
  double operator_rate_Bps() const { return fb_rate_Bps_; }
  /// Complete share of the frames the operator reported on in its last admitted interval (1 if none).
  double complete_share() const { return complete_share_; }
  /// The operator's last dispersion measure (clamped to max_rate_Bps; 0: none yet).
  double dispersion_Bps() const { return dispersion_Bps_; }
  /// Unsent bytes of the last sample that count as a queue, and those held back by the senders'
  /// own pacing while the path shows no queue (RTT at its minimum): not congestion.
  std::uint64_t queue_backlog_bytes() const { return backlog_; }
  std::uint64_t pacing_backlog_bytes() const { return pacing_backlog_; }

 private:
  void update(std::int64_t now_ns, double capacity_Bps);

  PathEstimatorConfig cfg_;
  std::vector<std::uint64_t> last_acked_;
  struct Acked {
    std::int64_t t_ns;
    double bytes;
  };
  std::vector<Acked> window_;  ///< acknowledged bytes per sample within window_s
  std::vector<Acked> capacity_;  ///< delivery-rate samples (bytes = rate) within capacity_window_s
  bool sampled_ = false;
  std::optional<std::int64_t> last_ns_;
  double estimate_Bps_;
  double throughput_Bps_ = 0;
  bool congested_ = false;
  bool drops_pending_ = false;
  std::uint64_t backlog_ = 0;
  std::uint64_t pacing_backlog_ = 0;
  bool rtt_at_min_ = false, quiet_ = false;
  std::int64_t fb_unquiet_until_ns_ = 0;
  // feedback
  std::optional<std::int64_t> fb_last_ns_;
  ClientFeedback fb_last_{};
  double fb_rate_Bps_ = 0;          ///< operator-reported receive rate (statistics only)
  double dispersion_Bps_ = 0;       ///< operator-reported dispersion measure, clamped
  double uncongested_s_ = 0;
  bool fb_congested_ = false;
  std::int64_t fb_congested_until_ns_ = 0;
  double min_latency_ms_ = 1e300;
  double complete_share_ = 1;
  double measured_Bps_ = 0;                 ///< the capacity probe's last measure
  std::optional<std::int64_t> measured_ns_;  ///< ... and when
};

}  // namespace fovea::rate
