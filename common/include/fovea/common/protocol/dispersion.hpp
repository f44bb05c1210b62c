#pragma once
// The operator's measure of the path's capacity from the arrival of each frame's burst (rate
// control, docs/RATE.md "Dispersion"). The server offers a frame's manifest and all its region
// messages at once, so the bytes of one frame arrive back to back at the bottleneck's rate even
// when the server sends far less than the path carries (app-limited: TCP shows no capacity then).
// A frame's sample is the bytes that arrived after its first arrival (manifest or message) over
// the time from it to the frame's last message. Reported as the median of the samples since the
// last report: a read loop that stalls once does not make a sample. Times are injected
// (nanoseconds on the caller's monotonic clock); not thread-safe.
#include <cstdint>
#include <vector>

namespace fovea::protocol {

struct DispersionConfig {
  std::uint64_t min_bytes = 6000;          ///< a frame with fewer bytes after its first arrival gives no sample
  std::int64_t min_span_ns = 300'000;      ///< nor one whose bytes arrived within less than this
  std::size_t max_open_frames = 8;         ///< frames still measured (older ones are closed)
};

class DispersionMeter {
 public:
  explicit DispersionMeter(DispersionConfig cfg = {}) : cfg_(cfg) {}
  /// The frame's manifest arrived.
  void on_manifest(std::uint64_t frame_id, std::int64_t now_ns);
  /// A region message (chunk or "unchanged" record) of the frame arrived whole, `bytes` on the wire.
  void on_message(std::uint64_t frame_id, std::uint64_t bytes, std::int64_t now_ns);
  /// Closes every frame but the newest and returns the median of their samples, bytes per second
  /// (0: none since the last call).
  double take_Bps();
  /// A new session: frame ids start again.
  void reset();

 private:
  struct Open {
    std::uint64_t frame_id = 0;
    std::int64_t first_ns = 0, last_ns = 0;
    std::uint64_t bytes = 0;  ///< after the first arrival
  };
  /// The frame's entry (created: its first arrival); nullptr for a frame older than all measured.
  Open* open(std::uint64_t frame_id, std::int64_t now_ns, bool* created);
  void close_oldest();  ///< its sample, if it has one

  DispersionConfig cfg_;
  std::vector<Open> open_;  ///< ascending frame ids
  std::vector<double> samples_;
  std::uint64_t closed_up_to_ = 0;  ///< messages of frames up to this id are ignored
};

}  // namespace fovea::protocol
