#pragma once
// The one clock-offset estimator of the protocol, used by both daemons.
//
// Convention (the only one in Fovea):
//     offset_ns = operator clock − server clock,   so   operator_time = server_time + offset_ns.
// `to_operator` / `to_server` do the conversion, so callers never write the sign themselves.
//
// Samples come from the ClockPing / ClockPong exchange (t1: the operator sends the ping, t2: the
// server receives it, t3: the server sends the pong, t4: the operator receives it):
//   - the operator sees the whole round trip: add_round_trip(t1, t2, t3, t4) gives the NTP estimate
//     ((t1 − t2) + (t4 − t3)) / 2 with the round trip's queueing (t4 − t1) − (t3 − t2) as its error;
//   - the server sees only the ping: add_ping(t1, t2). t1 − t2 = offset − one-way delay, a lower
//     bound on the offset whose error is that delay (unknown, so the sample with the largest
//     t1 − t2, i.e. the smallest delay, is the best).
// Either way the estimate is the sample with the least delay among the last `window` samples: it has
// the least queueing in it, and the window lets the estimate follow clocks that drift.
// Pure logic, no I/O; not thread-safe (one owner).
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <limits>

namespace fovea::protocol {

class ClockOffsetEstimator {
 public:
  static constexpr std::size_t kDefaultWindow = 8;
  explicit ClockOffsetEstimator(std::size_t window = kDefaultWindow) : window_(std::max<std::size_t>(window, 1)) {}

  /// The operator's view of one ping/pong round trip (t1, t4: operator clock; t2, t3: server clock).
  void add_round_trip(std::int64_t t1, std::int64_t t2, std::int64_t t3, std::int64_t t4) {
    const std::int64_t rtt = (t4 - t1) - (t3 - t2);
    add({std::max<std::int64_t>(rtt, 0), ((t1 - t2) + (t4 - t3)) / 2});
  }

  /// The server's view of one ping: the operator stamped it t1 (operator clock), it arrived at t2
  /// (server clock). Its error is the one-way delay, offset − (t1 − t2), unknown: samples are
  /// ranked by −(t1 − t2), so the largest t1 − t2 wins, as the smallest delay does.
  void add_ping(std::int64_t t1, std::int64_t t2) { add({-(t1 - t2), t1 - t2}); }

  bool known() const { return !samples_.empty(); }
  /// operator clock − server clock; 0 until a sample arrives.
  std::int64_t offset_ns() const { return best_.offset; }
  /// The chosen sample's delay: the round trip's queueing (add_round_trip); not meaningful for add_ping.
  std::int64_t delay_ns() const { return best_.delay; }
  std::int64_t to_operator(std::int64_t server_ns) const { return server_ns + offset_ns(); }
  std::int64_t to_server(std::int64_t operator_ns) const { return operator_ns - offset_ns(); }
  /// A new session (another server, perhaps another clock): forget the samples.
  void reset() {
    samples_.clear();
    best_ = {};
  }

 private:
  struct Sample {
    std::int64_t delay = 0;   ///< the sample's error bound (smaller is better)
    std::int64_t offset = 0;  ///< operator − server
  };
  void add(Sample s) {
    samples_.push_back(s);
    if (samples_.size() > window_) samples_.pop_front();
    best_ = *std::min_element(samples_.begin(), samples_.end(), [](const Sample& a, const Sample& b) { return a.delay < b.delay; });
  }

  std::size_t window_;
  std::deque<Sample> samples_;
  Sample best_;  ///< the least-delay sample of the window (zeros when none)
};

}  // namespace fovea::protocol
