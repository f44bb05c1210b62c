#pragma once
// Motion-controller input for teleoperation (§3.1.3): the tracked controller's pose in Unreal's
// world frame U and its two buttons — button 1 engages/disengages (clutch), button 2 toggles the
// gripper.
//
// Frames and units: position in U (left-handed, x forward, y right, z up) in centimetres; the
// orientation is Unreal's FQuat (x, y, z, w) acting on U coordinates. Times in seconds (source
// time), local clock stamps in ns.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace fovea::client::teleop {

struct ControllerSample {
  double time_s = 0.0;  ///< source time (trace time, or the sender's clock)
  Eigen::Vector3d position_U_cm = Eigen::Vector3d::Zero();
  Eigen::Quaterniond orientation_U = Eigen::Quaterniond::Identity();  ///< unit quaternion
  bool engage = false;           ///< button 1 held: the robot follows the controller (clutch engaged)
  bool gripper = false;          ///< button 2 held; each press toggles the gripper
  std::int64_t received_ns = 0;  ///< local clock when the sample was obtained

  /// T_U_controller, translation in centimetres.
  Eigen::Isometry3d pose_U() const;
};

/// Anything the operator client can read controller samples from.
/// Thread-safety: per implementation (see each).
class ControllerSource {
 public:
  virtual ~ControllerSource() = default;
  /// The newest sample available at local time now_ns, or nullopt when there is none yet.
  virtual std::optional<ControllerSample> poll(std::int64_t now_ns) = 0;
};

/// A recorded controller trace. CSV, one sample per line, '#' starts a comment line, blank lines
/// ignored; the first other line is the header, exactly:
///     time_s,x_cm,y_cm,z_cm,qx,qy,qz,qw,engage,gripper
/// time_s ≥ 0 and strictly increasing; x/y/z the controller position in U (cm); qx..qw its
/// orientation (normalized on load; a zero quaternion is an error); engage and gripper 0 or 1.
struct ControllerTrace {
  std::vector<ControllerSample> samples;
  [[nodiscard]] double duration_s() const { return samples.empty() ? 0.0 : samples.back().time_s; }
  /// The controller at trace time t: position interpolated linearly and orientation by slerp
  /// between the samples around t, buttons held from the sample at or before t. Before the first
  /// sample: the first; after the last: the last. Requires a non-empty trace.
  [[nodiscard]] ControllerSample at(double t_s) const;
};

/// Throws InputError "<path>:<line>: <what>" (or "<path>: <what>") on any malformed content.
ControllerTrace load_controller_trace(const std::string& path);
ControllerTrace parse_controller_trace(const std::string& text, const std::string& where);

/// Replays a trace against the local clock: trace time 0 is start_ns.
/// Thread-safety: immutable after construction; poll() may be called from any thread.
class TraceControllerSource final : public ControllerSource {
 public:
  TraceControllerSource(ControllerTrace trace, std::int64_t start_ns);
  std::optional<ControllerSample> poll(std::int64_t now_ns) override;
  [[nodiscard]] bool finished(std::int64_t now_ns) const;
  [[nodiscard]] const ControllerTrace& trace() const { return trace_; }

 private:
  ControllerTrace trace_;
  std::int64_t start_ns_;
};

/// A place the end effector must reach during a scripted task, for scoring a run. CSV with header
///     name,time_s,x_m,y_m,z_m
/// time_s is the trace time at which the tool (TCP) must be there; x/y/z in the robot base frame, m.
struct TaskTarget {
  std::string name;
  double time_s = 0.0;
  Eigen::Vector3d position_base_m = Eigen::Vector3d::Zero();
};
/// Throws InputError "<path>:<line>: <what>".
std::vector<TaskTarget> load_task_targets(const std::string& path);
std::vector<TaskTarget> parse_task_targets(const std::string& text, const std::string& where);

}  // namespace fovea::client::teleop
