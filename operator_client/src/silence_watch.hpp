#pragma once
// A live input (UDP gaze, UDP controller) that goes quiet is a warning at the default log level:
// once when nothing has come for kSilenceWarnS (since the start or the last sample), and an info
// line when samples come again. Not thread-safe: call under the source's own lock.
#include <spdlog/spdlog.h>

#include <chrono>
#include <optional>
#include <string>

namespace fovea::client {

inline constexpr double kSilenceWarnS = 3.0;

class SilenceWatch {
 public:
  using Clock = std::chrono::steady_clock;
  /// `what`: the source and what should be sending, e.g. "gaze udp:47900 (the eye tracker)".
  explicit SilenceWatch(std::string what, double limit_s = kSilenceWarnS) : what_(std::move(what)), limit_s_(limit_s) {}

  void sample(Clock::time_point now = Clock::now()) {
    if (warned_) spdlog::info("{}: samples again after {:.1f} s", what_, seconds(now - since()));
    warned_ = false;
    last_ = now;
  }
  /// Call where the source is read.
  void poll(Clock::time_point now = Clock::now()) {
    if (!start_) start_ = now;
    if (!warned_ && seconds(now - since()) > limit_s_) {
      warned_ = true;
      spdlog::warn("{}: {} for {:.0f} s", what_, last_ ? "no sample" : "no sample yet", limit_s_);
    }
  }
  bool warned() const { return warned_; }

 private:
  static double seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }
  Clock::time_point since() const { return last_ ? *last_ : start_.value_or(Clock::now()); }
  std::string what_;
  double limit_s_;
  std::optional<Clock::time_point> start_, last_;
  bool warned_ = false;
};

}  // namespace fovea::client
