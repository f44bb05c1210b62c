// The pure parts of the viewer's drawing: the robot's stick figure (kinematics) and the region
// colours, shared with the Foxglove bridge (the GL side is renderer.cpp).
#include <algorithm>

#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/client/viewer/renderer.hpp"
#include "fovea/common/robot/panda.hpp"

namespace fovea::client::viewer {

Eigen::Vector3f region_color(std::size_t k) {
  // Fovea warm to periphery cold, distinct on a dark background.
  static const Eigen::Vector3f palette[] = {{1.00f, 0.25f, 0.20f}, {1.00f, 0.65f, 0.10f}, {0.95f, 0.95f, 0.20f},
                                            {0.30f, 0.90f, 0.35f}, {0.25f, 0.65f, 1.00f}, {0.70f, 0.40f, 1.00f},
                                            {0.80f, 0.80f, 0.80f}, {0.50f, 0.50f, 0.50f}};
  return palette[std::min<std::size_t>(k, 7)];
}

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
