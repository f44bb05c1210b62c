#pragma once
// Robot teleoperation messages exchanged between operator_client and remote_server (issue 7).
// Plain structs with fixed-width fields; the wire protocol serializes them field by field in the
// order declared here. They carry no behaviour.
//
// Units: joint positions rad, velocities rad/s, widths m, timestamps ns. The operator timestamp is
// the operator's clock (system clock, NTP-synchronized as in the paper, §5); the server timestamp is
// the server's clock. Joint order is Panda joints 1–7.
#include <array>
#include <cstddef>
#include <cstdint>

namespace fovea::robot {

inline constexpr std::size_t kJointCount = 7;

/// Operator ids are assigned by the authenticated control session; 0 means "nobody".
using OperatorId = std::uint32_t;
inline constexpr OperatorId kNoOperator = 0;

enum class GripperMode : std::uint8_t {
  kNone = 0,   ///< leave the gripper as it is
  kOpen = 1,   ///< open fully (0.08 m on the Franka Hand)
  kClose = 2,  ///< close (grasp)
  kWidth = 3,  ///< move to width_m
};

struct GripperCommand {
  GripperMode mode = GripperMode::kNone;
  double width_m = 0.0;  ///< only for kWidth
};

/// RobotCommand::flags bits.
namespace command_flags {
inline constexpr std::uint32_t kEmergencyStop = 1u << 0;       ///< stop at once and latch (any operator)
inline constexpr std::uint32_t kResetEmergencyStop = 1u << 1;  ///< clear the latch (pilot only; no motion)
}  // namespace command_flags

/// One joint-velocity command from the operator (100 Hz by default).
struct RobotCommand {
  std::uint64_t sequence = 0;              ///< strictly increasing per operator session
  std::int64_t operator_timestamp_ns = 0;  ///< when it was produced, operator clock
  std::array<double, kJointCount> joint_velocity_rad_s{};
  GripperCommand gripper;
  std::uint32_t flags = 0;  ///< command_flags
};

/// RobotState::flags bits.
namespace state_flags {
inline constexpr std::uint32_t kHoldingControl = 1u << 0;      ///< the recipient of this state holds control
inline constexpr std::uint32_t kControlTaken = 1u << 1;        ///< some operator holds control
inline constexpr std::uint32_t kWatchdogTripped = 1u << 2;     ///< stopped: commands lost or pilot gone
inline constexpr std::uint32_t kEmergencyStop = 1u << 3;       ///< e-stop latched
inline constexpr std::uint32_t kLastCommandClamped = 1u << 4;  ///< the last accepted command was clamped
inline constexpr std::uint32_t kGripperClosed = 1u << 5;       ///< the gripper target is closed
}  // namespace state_flags

/// Joint state of the remote robot, published to every operator (100 Hz by default).
struct RobotState {
  std::uint64_t sequence = 0;            ///< publication counter of the server
  std::int64_t server_timestamp_ns = 0;  ///< when it was sampled, server clock
  std::array<double, kJointCount> q_rad{};
  std::array<double, kJointCount> dq_rad_s{};
  double gripper_width_m = 0.0;
  std::uint32_t flags = 0;                              ///< state_flags
  OperatorId pilot = kNoOperator;                       ///< who holds control (kNoOperator: nobody)
  std::uint64_t last_command_sequence = 0;              ///< last accepted command of the pilot (0: none)
  std::int64_t last_command_operator_timestamp_ns = 0;  ///< its operator timestamp (latency probes)
  std::uint64_t clamped_count = 0;                      ///< commands clamped to the limits so far
  std::uint64_t dropped_stale_count = 0;                ///< commands dropped as too old (or too far ahead)
  std::uint64_t dropped_out_of_order_count = 0;         ///< commands dropped for a non-increasing sequence
  std::uint64_t refused_count = 0;                      ///< commands from operators not holding control
  std::uint64_t watchdog_trip_count = 0;                ///< watchdog stops so far
};

/// The state as a given operator should receive it: kHoldingControl set iff it is the pilot.
inline RobotState state_for_recipient(RobotState s, OperatorId recipient) {
  if (recipient != kNoOperator && s.pilot == recipient) {
    s.flags |= state_flags::kHoldingControl;
  } else {
    s.flags &= ~state_flags::kHoldingControl;
  }
  return s;
}

}  // namespace fovea::robot
