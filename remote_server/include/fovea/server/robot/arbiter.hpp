#pragma once
// RobotArbiter: the safety and control-ownership logic between operator sessions and a RobotDriver.
// Pure logic: no sockets, no threads, no clock of its own — every call takes the server's
// monotonic time `now_ns` (the daemon passes steady-clock ns, tests pass simulated time).
//
//  * Control: one operator (by the id the authenticated control session assigned) holds control at
//    a time. request_control() grants it when nobody holds it; everybody else is refused, but every
//    operator still receives the published RobotState (the others see the robot move).
//  * Commands from the pilot are dropped when out of order (sequence not greater than the last
//    accepted one in this control session) or stale (operator timestamp, corrected by the
//    operator's clock offset, older than max_command_age_s or more than max_command_lead_s in the
//    future). Non-finite velocities are dropped as invalid. Velocities beyond the limits are scaled
//    down uniformly (direction kept) and counted.
//  * Watchdog: when the pilot's last accepted command is older than watchdog_timeout_s, or the pilot
//    disconnects, the driver is told to stop (zero velocity, ramped within the acceleration limits);
//    the next accepted command from a pilot resumes motion.
//  * Emergency stop: a command with command_flags::kEmergencyStop — from any connected operator, and
//    never dropped for its sequence or age — stops the robot at once and latches; motion commands
//    are ignored until the pilot sends kResetEmergencyStop (or calls reset_emergency_stop()).
//  * State: poll_state() returns a RobotState at state_rate_hz for publication to every operator
//    (personalize it with fovea::robot::state_for_recipient()).
//
// Thread-safety: every public method may be called concurrently (one internal mutex; the driver is
// called with it held, so a driver must not call back into the arbiter).
#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

#include "fovea/common/robot/messages.hpp"
#include "fovea/server/robot/driver.hpp"

namespace fovea::server::robot {

using fovea::robot::OperatorId;
using fovea::robot::RobotCommand;
using fovea::robot::RobotState;

struct ArbiterConfig {
  double watchdog_timeout_s = 0.1;       ///< stop when the pilot's commands stop this long
  double max_command_age_s = 0.1;        ///< drop commands older than this (server clock)
  double max_command_lead_s = 0.05;      ///< drop commands stamped further in the future (clock fault)
  double state_rate_hz = 100.0;          ///< RobotState publication rate
  double velocity_limit_fraction = 1.0;  ///< clamp commands to this fraction of q̇_max, in (0, 1]
};

/// Throws InputError "<where>: <field> ..." for a non-positive timeout, age, rate or fraction > 1.
void validate(const ArbiterConfig& config, const std::string& where);

enum class ControlReply : std::uint8_t {
  kGranted = 0,          ///< the caller now holds control
  kAlreadyHolding = 1,   ///< the caller held it already (idempotent request)
  kRefused = 2,          ///< another operator holds it
  kReleased = 3,         ///< the caller released it
  kNotHolding = 4,       ///< release by an operator that did not hold it
  kInvalidOperator = 5,  ///< id 0 (kNoOperator)
};

enum class CommandOutcome : std::uint8_t {
  kApplied = 0,
  kAppliedClamped = 1,        ///< applied after scaling to the limits (counted)
  kRefusedNotPilot = 2,       ///< sender does not hold control (counted)
  kDroppedStale = 3,          ///< too old or too far ahead (counted)
  kDroppedOutOfOrder = 4,     ///< sequence not increasing (counted)
  kDroppedInvalid = 5,        ///< non-finite velocity or width
  kIgnoredEmergencyStop = 6,  ///< in order, but the e-stop is latched: no motion
  kEmergencyStopEngaged = 7,
  kEmergencyStopReset = 8,
};

const char* to_string(ControlReply r);
const char* to_string(CommandOutcome o);

class RobotArbiter {
 public:
  explicit RobotArbiter(RobotDriver& driver, ArbiterConfig config = {});

  ControlReply request_control(OperatorId id, std::int64_t now_ns);
  ControlReply release_control(OperatorId id, std::int64_t now_ns);
  /// The operator's session ended: if it was the pilot, control is freed and the robot stops
  /// (watchdog trip). Forgets its clock offset.
  void operator_disconnected(OperatorId id, std::int64_t now_ns);
  /// operator clock − server clock in ns, as the control session's clock ping estimates it
  /// (0 by default: NTP-synchronized clocks).
  void set_clock_offset(OperatorId id, std::int64_t offset_ns);

  CommandOutcome submit(OperatorId id, const RobotCommand& command, std::int64_t now_ns);
  /// Clears a latched emergency stop; only the pilot may. Returns false (and changes nothing) otherwise.
  bool reset_emergency_stop(OperatorId id, std::int64_t now_ns);

  /// Runs the watchdog. Call it at the control rate (the simulator's real-time hook does, 1 kHz).
  void tick(std::int64_t now_ns);

  /// A state when one is due at state_rate_hz (the first call always publishes), else nullopt.
  std::optional<RobotState> poll_state(std::int64_t now_ns);
  /// The current state, without consuming a publication slot (sequence = last published).
  RobotState snapshot(std::int64_t now_ns) const;

  OperatorId pilot() const;
  const ArbiterConfig& config() const { return config_; }

 private:
  RobotState make_state_locked(std::int64_t now_ns) const;
  void watchdog_locked(std::int64_t now_ns);
  void stop_for_watchdog_locked(const std::string& why);

  RobotDriver& driver_;
  ArbiterConfig config_;
  mutable std::mutex mutex_;
  OperatorId pilot_ = fovea::robot::kNoOperator;
  std::unordered_map<OperatorId, std::int64_t> clock_offset_ns_;
  bool session_has_command_ = false;
  std::uint64_t last_sequence_ = 0;
  std::int64_t last_command_timestamp_ns_ = 0;
  std::int64_t last_alive_ns_ = 0;
  bool watchdog_tripped_ = false;
  bool estop_latched_ = false;
  bool last_clamped_ = false;
  bool gripper_closed_ = false;
  std::uint64_t clamped_ = 0, stale_ = 0, out_of_order_ = 0, refused_ = 0, trips_ = 0;
  std::uint64_t published_ = 0;
  std::optional<std::int64_t> next_publish_ns_;
};

}  // namespace fovea::server::robot
