#include "fovea/common/robot/panda.hpp"

#include <cmath>

namespace fovea::robot {
namespace {

// Modified DH (Craig): T = RotX(alpha) · TransX(a) · RotZ(theta) · TransZ(d), written out.
Eigen::Isometry3d dh_transform(const DhRow& row, double theta) {
  const double ct = std::cos(theta), st = std::sin(theta);
  const double ca = std::cos(row.alpha_rad), sa = std::sin(row.alpha_rad);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() << ct, -st, 0.0,  //
      st * ca, ct * ca, -sa,   //
      st * sa, ct * sa, ca;
  T.translation() << row.a_m, -sa * row.d_m, ca * row.d_m;
  return T;
}

}  // namespace

Eigen::Isometry3d franka_hand_tcp() {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(kHandRotationZRad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(0.0, 0.0, kHandTcpOffsetM);
  return T;
}

JointLimits panda_limits() {
  JointLimits l;
  l.q_max_rad << 2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973;
  l.q_min_rad << -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973;
  l.dq_max_rad_s << 2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100;
  l.ddq_max_rad_s2 << 15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0;
  l.dddq_max_rad_s3 << 7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0;
  return l;
}

JointVector panda_ready_pose() {
  JointVector q;
  q << 0.0, -EIGEN_PI / 4, 0.0, -3 * EIGEN_PI / 4, 0.0, EIGEN_PI / 2, EIGEN_PI / 4;
  return q;
}

std::array<Eigen::Isometry3d, kPandaJoints + 2> panda_frames(const JointVector& q,
                                                             const Eigen::Isometry3d& T_flange_tool) {
  std::array<Eigen::Isometry3d, kPandaJoints + 2> frames;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int i = 0; i < kPandaJoints; ++i) {
    T = T * dh_transform(kPandaDh[i], q[i] + kPandaDh[i].theta_offset_rad);
    frames[i] = T;
  }
  Eigen::Isometry3d flange = Eigen::Isometry3d::Identity();
  flange.translation().z() = kFlangeOffsetM;
  frames[kPandaJoints] = T * flange;
  frames[kPandaJoints + 1] = frames[kPandaJoints] * T_flange_tool;
  return frames;
}

Eigen::Isometry3d panda_forward_kinematics(const JointVector& q, const Eigen::Isometry3d& T_flange_tool) {
  return panda_frames(q, T_flange_tool)[kPandaJoints + 1];
}

void panda_fk_and_jacobian(const JointVector& q, const Eigen::Isometry3d& T_flange_tool, Eigen::Isometry3d& T_base_tool,
                           Jacobian& J) {
  const auto frames = panda_frames(q, T_flange_tool);
  T_base_tool = frames[kPandaJoints + 1];
  const Eigen::Vector3d p_tool = T_base_tool.translation();
  for (int i = 0; i < kPandaJoints; ++i) {
    // Joint i+1 turns about z of frame i+1 (modified DH puts RotZ(theta_i) in frame i's own transform).
    const Eigen::Vector3d z = frames[i].linear().col(2);
    const Eigen::Vector3d p = frames[i].translation();
    J.block<3, 1>(0, i) = z.cross(p_tool - p);
    J.block<3, 1>(3, i) = z;
  }
}

Jacobian panda_jacobian(const JointVector& q, const Eigen::Isometry3d& T_flange_tool) {
  Eigen::Isometry3d T;
  Jacobian J;
  panda_fk_and_jacobian(q, T_flange_tool, T, J);
  return J;
}

bool within_position_limits(const JointVector& q, const JointLimits& limits) {
  return (q.array() >= limits.q_min_rad.array()).all() && (q.array() <= limits.q_max_rad.array()).all();
}

}  // namespace fovea::robot
