#include "fovea/server/robot/arbiter.hpp"

#include <algorithm>
#include <cmath>

#include <spdlog/spdlog.h>

#include "fovea/common/error.hpp"
#include "fovea/common/robot/dls.hpp"

namespace fovea::server::robot {
namespace {

using fovea::robot::GripperMode;
namespace cf = fovea::robot::command_flags;
namespace sf = fovea::robot::state_flags;

std::int64_t seconds_to_ns(double s) { return static_cast<std::int64_t>(std::llround(s * 1e9)); }

}  // namespace

void validate(const ArbiterConfig& c, const std::string& where) {
  auto positive = [&](const char* key, double v) {
    if (!(v > 0.0) || !std::isfinite(v)) throw_input_error(where, std::string(key) + " must be > 0");
  };
  positive("watchdog_timeout_s", c.watchdog_timeout_s);
  positive("max_command_age_s", c.max_command_age_s);
  positive("max_command_lead_s", c.max_command_lead_s);
  positive("state_rate_hz", c.state_rate_hz);
  if (!(c.velocity_limit_fraction > 0.0 && c.velocity_limit_fraction <= 1.0)) {
    throw_input_error(where, "velocity_limit_fraction must be in (0, 1]");
  }
}

const char* to_string(ControlReply r) {
  switch (r) {
    case ControlReply::kGranted:
      return "granted";
    case ControlReply::kAlreadyHolding:
      return "already holding";
    case ControlReply::kRefused:
      return "refused: another operator holds control";
    case ControlReply::kReleased:
      return "released";
    case ControlReply::kNotHolding:
      return "not holding control";
    case ControlReply::kInvalidOperator:
      return "invalid operator id";
  }
  return "?";
}

const char* to_string(CommandOutcome o) {
  switch (o) {
    case CommandOutcome::kApplied:
      return "applied";
    case CommandOutcome::kAppliedClamped:
      return "applied (clamped)";
    case CommandOutcome::kRefusedNotPilot:
      return "refused: not holding control";
    case CommandOutcome::kDroppedStale:
      return "dropped: stale";
    case CommandOutcome::kDroppedOutOfOrder:
      return "dropped: out of order";
    case CommandOutcome::kDroppedInvalid:
      return "dropped: invalid";
    case CommandOutcome::kIgnoredEmergencyStop:
      return "ignored: emergency stop latched";
    case CommandOutcome::kEmergencyStopEngaged:
      return "emergency stop engaged";
    case CommandOutcome::kEmergencyStopReset:
      return "emergency stop reset";
  }
  return "?";
}

RobotArbiter::RobotArbiter(RobotDriver& driver, ArbiterConfig config) : driver_(driver), config_(config) {
  validate(config_, "RobotArbiter");
  driver_.stop();
}

ControlReply RobotArbiter::request_control(OperatorId id, std::int64_t now_ns) {
  if (id == fovea::robot::kNoOperator) return ControlReply::kInvalidOperator;
  std::lock_guard lock(mutex_);
  watchdog_locked(now_ns);
  if (pilot_ == id) return ControlReply::kAlreadyHolding;
  if (pilot_ != fovea::robot::kNoOperator) return ControlReply::kRefused;
  pilot_ = id;
  session_has_command_ = false;  // a new control session: sequence numbers start afresh
  last_sequence_ = 0;
  last_alive_ns_ = now_ns;  // the watchdog runs from the grant
  return ControlReply::kGranted;
}

ControlReply RobotArbiter::release_control(OperatorId id, std::int64_t /*now_ns*/) {
  if (id == fovea::robot::kNoOperator) return ControlReply::kInvalidOperator;
  std::lock_guard lock(mutex_);
  if (pilot_ != id) return ControlReply::kNotHolding;
  pilot_ = fovea::robot::kNoOperator;
  driver_.stop();  // nobody commands: ramp down and hold
  return ControlReply::kReleased;
}

void RobotArbiter::operator_disconnected(OperatorId id, std::int64_t /*now_ns*/) {
  std::lock_guard lock(mutex_);
  clock_offset_ns_.erase(id);
  if (id != fovea::robot::kNoOperator && pilot_ == id) {
    pilot_ = fovea::robot::kNoOperator;
    stop_for_watchdog_locked("the pilot (operator " + std::to_string(id) + ") disconnected");
  }
}

void RobotArbiter::set_clock_offset(OperatorId id, std::int64_t offset_ns) {
  std::lock_guard lock(mutex_);
  clock_offset_ns_[id] = offset_ns;
}

void RobotArbiter::stop_for_watchdog_locked(const std::string& why) {
  driver_.stop();
  if (!watchdog_tripped_) {
    watchdog_tripped_ = true;
    ++trips_;
    // A safety stop is always on record (once per trip; spdlog is thread-safe, this is the 1 kHz thread).
    spdlog::warn("robot stopped by the watchdog: {} (trip {})", why, trips_);
  }
}

void RobotArbiter::watchdog_locked(std::int64_t now_ns) {
  if (pilot_ == fovea::robot::kNoOperator || watchdog_tripped_ || estop_latched_) return;
  if (now_ns - last_alive_ns_ > seconds_to_ns(config_.watchdog_timeout_s))
    stop_for_watchdog_locked("no command from the pilot (operator " + std::to_string(pilot_) + ") for " +
                             std::to_string((now_ns - last_alive_ns_) / 1'000'000) + " ms, more than robot.watchdog_timeout_s");
}

void RobotArbiter::tick(std::int64_t now_ns) {
  std::lock_guard lock(mutex_);
  watchdog_locked(now_ns);
}

CommandOutcome RobotArbiter::submit(OperatorId id, const RobotCommand& cmd, std::int64_t now_ns) {
  std::lock_guard lock(mutex_);
  if (id == fovea::robot::kNoOperator) return CommandOutcome::kRefusedNotPilot;
  // An emergency stop is never dropped: any connected operator may stop the robot.
  if (cmd.flags & cf::kEmergencyStop) {
    driver_.emergency_stop();
    estop_latched_ = true;
    return CommandOutcome::kEmergencyStopEngaged;
  }
  if (id != pilot_) {
    ++refused_;
    return CommandOutcome::kRefusedNotPilot;
  }
  watchdog_locked(now_ns);
  if (session_has_command_ && cmd.sequence <= last_sequence_) {
    ++out_of_order_;
    return CommandOutcome::kDroppedOutOfOrder;
  }
  const auto off = clock_offset_ns_.find(id);
  const std::int64_t stamped_server_ns = cmd.operator_timestamp_ns - (off == clock_offset_ns_.end() ? 0 : off->second);
  const std::int64_t age_ns = now_ns - stamped_server_ns;
  if (age_ns > seconds_to_ns(config_.max_command_age_s) || -age_ns > seconds_to_ns(config_.max_command_lead_s)) {
    ++stale_;
    return CommandOutcome::kDroppedStale;
  }
  JointVector dq;
  for (int i = 0; i < fovea::robot::kPandaJoints; ++i) dq[i] = cmd.joint_velocity_rad_s[static_cast<std::size_t>(i)];
  if (!dq.allFinite() || (cmd.gripper.mode == GripperMode::kWidth && !std::isfinite(cmd.gripper.width_m))) {
    return CommandOutcome::kDroppedInvalid;
  }
  // In order and fresh: it counts as a sign of life of the pilot.
  session_has_command_ = true;
  last_sequence_ = cmd.sequence;
  last_command_timestamp_ns_ = cmd.operator_timestamp_ns;
  last_alive_ns_ = now_ns;

  if (cmd.flags & cf::kResetEmergencyStop) {
    if (estop_latched_) {
      estop_latched_ = false;
      driver_.release_emergency_stop();
    }
    watchdog_tripped_ = false;
    return CommandOutcome::kEmergencyStopReset;
  }
  if (estop_latched_) return CommandOutcome::kIgnoredEmergencyStop;

  bool clamped =
      fovea::robot::clamp_velocity_uniform(dq, config_.velocity_limit_fraction * driver_.limits().dq_max_rad_s) < 1.0;
  const double max_w = driver_.gripper_max_width_m();
  switch (cmd.gripper.mode) {
    case GripperMode::kNone:
      break;
    case GripperMode::kOpen:
      driver_.command_gripper_width(max_w);
      break;
    case GripperMode::kClose:
      driver_.command_gripper_width(0.0);
      break;
    case GripperMode::kWidth: {
      const double w = std::clamp(cmd.gripper.width_m, 0.0, max_w);
      clamped = clamped || w != cmd.gripper.width_m;
      driver_.command_gripper_width(w);
      break;
    }
  }
  driver_.command_velocity(dq);
  watchdog_tripped_ = false;
  last_clamped_ = clamped;
  if (clamped) {
    ++clamped_;
    return CommandOutcome::kAppliedClamped;
  }
  return CommandOutcome::kApplied;
}

bool RobotArbiter::reset_emergency_stop(OperatorId id, std::int64_t now_ns) {
  std::lock_guard lock(mutex_);
  if (id == fovea::robot::kNoOperator || id != pilot_) return false;
  if (estop_latched_) {
    estop_latched_ = false;
    driver_.release_emergency_stop();
  }
  last_alive_ns_ = now_ns;
  watchdog_tripped_ = false;
  return true;
}

RobotState RobotArbiter::make_state_locked(std::int64_t now_ns) const {
  const DriverState d = driver_.read();
  RobotState s;
  s.sequence = published_;
  s.server_timestamp_ns = now_ns;
  for (int i = 0; i < fovea::robot::kPandaJoints; ++i) {
    s.q_rad[static_cast<std::size_t>(i)] = d.q_rad[i];
    s.dq_rad_s[static_cast<std::size_t>(i)] = d.dq_rad_s[i];
  }
  s.gripper_width_m = d.gripper_width_m;
  s.pilot = pilot_;
  if (pilot_ != fovea::robot::kNoOperator) s.flags |= sf::kControlTaken;
  if (watchdog_tripped_) s.flags |= sf::kWatchdogTripped;
  if (estop_latched_ || d.emergency_stopped) s.flags |= sf::kEmergencyStop;
  if (last_clamped_) s.flags |= sf::kLastCommandClamped;
  if (d.gripper_target_m < 0.5 * driver_.gripper_max_width_m()) s.flags |= sf::kGripperClosed;
  s.last_command_sequence = session_has_command_ ? last_sequence_ : 0;
  s.last_command_operator_timestamp_ns = session_has_command_ ? last_command_timestamp_ns_ : 0;
  s.clamped_count = clamped_;
  s.dropped_stale_count = stale_;
  s.dropped_out_of_order_count = out_of_order_;
  s.refused_count = refused_;
  s.watchdog_trip_count = trips_;
  return s;
}

std::optional<RobotState> RobotArbiter::poll_state(std::int64_t now_ns) {
  std::lock_guard lock(mutex_);
  watchdog_locked(now_ns);
  const std::int64_t period = seconds_to_ns(1.0 / config_.state_rate_hz);
  if (next_publish_ns_ && now_ns < *next_publish_ns_) return std::nullopt;
  // Keep the cadence (next = previous + period); after a stall, restart from now rather than burst.
  next_publish_ns_ =
      (next_publish_ns_ && now_ns - *next_publish_ns_ < period) ? *next_publish_ns_ + period : now_ns + period;
  ++published_;
  return make_state_locked(now_ns);
}

RobotState RobotArbiter::snapshot(std::int64_t now_ns) const {
  std::lock_guard lock(mutex_);
  return make_state_locked(now_ns);
}

OperatorId RobotArbiter::pilot() const {
  std::lock_guard lock(mutex_);
  return pilot_;
}

}  // namespace fovea::server::robot
