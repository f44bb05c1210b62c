// The robot's stick figure for the viewer (pure kinematics; the GL side is renderer.cpp).
#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/client/viewer/renderer.hpp"
#include "fovea/common/robot/panda.hpp"

namespace fovea::client::viewer {

std::vector<Eigen::Vector3f> robot_polyline_O(const robot::RobotState& st) {
  robot::JointVector q;
  for (int i = 0; i < robot::kPandaJoints; ++i) q[i] = st.q_rad[i];
  const Eigen::Isometry3d T_map_base = teleop::default_base_in_map();
  const auto frames = robot::panda_frames(q);
  std::vector<Eigen::Vector3f> out;
  out.reserve(frames.size() + 1);
  out.push_back((T_map_base * Eigen::Vector3d::Zero()).cast<float>());
  for (const auto& T : frames) out.push_back((T_map_base * T.translation()).cast<float>());
  return out;
}

}  // namespace fovea::client::viewer
