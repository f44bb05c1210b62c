#pragma once
// Franka Emika Panda kinematics and limits (§3.1.3 of the paper; the robot of its Teleop trial, §6).
//
// Frames: every pose and vector is in the robot base frame "base" (Franka's frame 0, "O" in Franka's
// documentation — not the map frame O of frames.hpp): right-handed, z up along joint 1, x forward,
// metres. Angles in radians, angular rates in rad/s.
//
// Source of the parameters: Franka Control Interface documentation, "Robot and interface
// specifications" → "Denavit–Hartenberg parameters" (modified DH, Craig's convention) and "Limits for
// Panda" (frankaemika.github.io/docs/control_parameters.html). The same numbers ship in libfranka's
// model and in franka_description (panda_arm.xacro). Between frame i−1 and frame i:
//     T_{i−1,i} = RotX(alpha_i) · TransX(a_i) · RotZ(theta_i) · TransZ(d_i),
// with (a_i, alpha_i) the values Franka lists on row i (they are Craig's a_{i−1}, alpha_{i−1}).
//
// Thread-safety: everything here is a pure function of its arguments.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>

namespace fovea::robot {

inline constexpr int kPandaJoints = 7;

using JointVector = Eigen::Matrix<double, kPandaJoints, 1>;
using Vector6 = Eigen::Matrix<double, 6, 1>;
/// Geometric Jacobian in the base frame: rows 0–2 map q̇ to the linear velocity of the tool point
/// (m/s), rows 3–5 to the angular velocity of the tool frame (rad/s). Linear over angular.
using Jacobian = Eigen::Matrix<double, 6, kPandaJoints>;

/// One row of Franka's modified-DH table. theta_offset_rad is 0 for every Panda joint.
struct DhRow {
  double a_m;
  double d_m;
  double alpha_rad;
  double theta_offset_rad;
};

/// Franka's published table, joints 1–7 (theta_i = q_i).
inline constexpr std::array<DhRow, kPandaJoints> kPandaDh{{
    {0.0, 0.333, 0.0, 0.0},
    {0.0, 0.0, -EIGEN_PI / 2, 0.0},
    {0.0, 0.316, EIGEN_PI / 2, 0.0},
    {0.0825, 0.0, EIGEN_PI / 2, 0.0},
    {-0.0825, 0.384, -EIGEN_PI / 2, 0.0},
    {0.0, 0.0, EIGEN_PI / 2, 0.0},
    {0.088, 0.0, EIGEN_PI / 2, 0.0},
}};
/// Flange row of the table: a = 0, d = 0.107 m, alpha = 0, theta = 0 (frame 7 → flange F).
inline constexpr double kFlangeOffsetM = 0.107;
/// Franka Hand: the TCP (between the fingertips) is 0.1034 m along the flange z axis, and the hand is
/// mounted rotated −45° (−π/4) about z. This is the default F_T_EE of Franka Desk/libfranka with the
/// hand installed ({0.7071, −0.7071, 0, 0, 0.7071, 0.7071, 0, 0, 0, 0, 1, 0, 0, 0, 0.1034, 1},
/// column-major).
inline constexpr double kHandTcpOffsetM = 0.1034;
inline constexpr double kHandRotationZRad = -EIGEN_PI / 4;

/// T_flange_tcp of the Franka Hand (the default tool of every function below).
Eigen::Isometry3d franka_hand_tcp();

/// Joint-space limits of the Panda (Franka's "Limits for Panda" table, per joint 1–7).
struct JointLimits {
  JointVector q_min_rad;
  JointVector q_max_rad;
  JointVector dq_max_rad_s;     ///< symmetric: |q̇_i| ≤ dq_max_i
  JointVector ddq_max_rad_s2;   ///< symmetric: |q̈_i| ≤ ddq_max_i
  JointVector dddq_max_rad_s3;  ///< symmetric jerk limit (reported; the simulator does not use it)
};

/// q_max = [2.8973, 1.7628, 2.8973, −0.0698, 2.8973, 3.7525, 2.8973] rad,
/// q_min = [−2.8973, −1.7628, −2.8973, −3.0718, −2.8973, −0.0175, −2.8973] rad,
/// q̇_max = [2.1750 ×4, 2.6100 ×3] rad/s, q̈_max = [15, 7.5, 10, 12.5, 15, 20, 20] rad/s²,
/// q⃛_max = [7500, 3750, 5000, 6250, 7500, 10000, 10000] rad/s³.
JointLimits panda_limits();

/// Franka's "ready" configuration [0, −π/4, 0, −3π/4, 0, π/2, π/4] (franka_ros, libfranka examples).
JointVector panda_ready_pose();

/// Pose of every joint frame in the base frame: frames[i] = T_base_i for i = 1..7 at index i−1,
/// frames[7] = T_base_flange, frames[8] = T_base_tool. Joint i rotates about the z axis of frames[i−1].
/// This is what the operator's virtual robot model needs to draw its links.
std::array<Eigen::Isometry3d, kPandaJoints + 2> panda_frames(
    const JointVector& q_rad, const Eigen::Isometry3d& T_flange_tool = franka_hand_tcp());

/// Forward kinematics: T_base_tool (the Franka Hand TCP by default; pass Identity for the flange).
Eigen::Isometry3d panda_forward_kinematics(const JointVector& q_rad,
                                           const Eigen::Isometry3d& T_flange_tool = franka_hand_tcp());

/// Geometric Jacobian of the tool point, base frame, linear over angular (see Jacobian).
Jacobian panda_jacobian(const JointVector& q_rad, const Eigen::Isometry3d& T_flange_tool = franka_hand_tcp());

/// FK and Jacobian in one pass (the DLS step needs both).
void panda_fk_and_jacobian(const JointVector& q_rad, const Eigen::Isometry3d& T_flange_tool,
                           Eigen::Isometry3d& T_base_tool, Jacobian& J);

/// True when every q_i is within [q_min_i, q_max_i] (inclusive).
bool within_position_limits(const JointVector& q_rad, const JointLimits& limits);

}  // namespace fovea::robot
