// Scoring of a scripted teleoperation run's task targets. See task_scorer.hpp.
#include "task_scorer.hpp"

#include <spdlog/spdlog.h>

#include "fovea/common/robot/panda.hpp"

namespace fovea::client::net {

void TaskScorer::on_state(const robot::RobotState& st, std::int64_t now, RunSummary& sum) {
  while (next_ < targets_.size() && start_ns_ && (now - start_ns_) / 1e9 >= targets_[next_].time_s) {
    robot::JointVector q;
    for (int i = 0; i < robot::kPandaJoints; ++i) q[i] = st.q_rad[i];
    const Eigen::Vector3d tcp = robot::panda_forward_kinematics(q).translation();
    const auto& tg = targets_[next_];
    sum.targets.push_back({tg.name, (tcp - tg.position_base_m).norm() * 1000.0});
    spdlog::info("target {}: TCP error {:.2f} mm", tg.name, sum.targets.back().error_mm);
    if (first_engage_ns_) sum.task_time_s = (now - first_engage_ns_) / 1e9;
    ++next_;
  }
}

}  // namespace fovea::client::net
