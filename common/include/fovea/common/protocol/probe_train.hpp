#pragma once
// The operator's measure of one capacity probe train (rate control, docs/RATE.md "The capacity
// probe"). The server writes a probe_padding message at once on a socket it does not pace, so its
// packets cross the bottleneck back to back and arrive spread by the bottleneck's rate. The client
// reads the train in small pieces and notes, for each, the bytes read so far and the kernel's
// receive timestamp of the last packet the read took (SO_TIMESTAMPNS): a client that is late to
// read does not make the train look faster. The first quarter of the train is left out (a token
// bucket at the bottleneck lets its first bytes through at once), and the measure is the bytes
// from the first read past that quarter to the train's end, over their time.
// Times are injected (nanoseconds, any clock); not thread-safe.
#include <cstdint>
#include <optional>

namespace fovea::protocol {

struct ProbeTrainConfig {
  double skip_share = 0.25;            ///< the train's first bytes, left out
  std::uint64_t min_bytes = 4000;      ///< fewer bytes measured: no sample
  std::int64_t min_span_ns = 20'000;   ///< nor when they all carry (nearly) one timestamp
};

struct ProbeMeasure {
  std::uint64_t bytes = 0;  ///< measured bytes (after the first quarter's read)
  std::int64_t span_ns = 0;
};

class ProbeTrain {
 public:
  explicit ProbeTrain(ProbeTrainConfig cfg = {}) : cfg_(cfg) {}
  /// A new train of `total_bytes` on the wire (header included).
  void start(std::uint64_t total_bytes);
  /// A read: `bytes_so_far` of the train read in all, the last of them received at `ts_ns`.
  void on_read(std::uint64_t bytes_so_far, std::int64_t ts_ns);
  /// Once the train is read whole: its measure, or nullopt (too few bytes after the skipped
  /// quarter, or no time between them, or timestamps that went back).
  std::optional<ProbeMeasure> result() const;

 private:
  ProbeTrainConfig cfg_;
  std::uint64_t total_ = 0, from_bytes_ = 0, last_bytes_ = 0;
  std::int64_t from_ns_ = 0, last_ns_ = 0;
  bool from_set_ = false, went_back_ = false;
};

}  // namespace fovea::protocol
