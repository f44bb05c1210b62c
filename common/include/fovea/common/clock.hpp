#pragma once
// The system clock in nanoseconds since the epoch: the time base of every stamp on the wire
// (capture, encode, gaze and robot command times). Pure cores take time as a parameter instead.
#include <chrono>
#include <cstdint>

namespace fovea {

inline std::int64_t system_now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

/// A monotonic clock in nanoseconds, for durations measured in one process (rate control); never
/// on the wire.
inline std::int64_t steady_now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

}  // namespace fovea
