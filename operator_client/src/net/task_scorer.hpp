#pragma once
// The score of a scripted teleoperation run: each task target (teleop.targets CSV: a name, a time
// on the controller trace's clock, a position in the robot's base frame) is compared, when its
// time comes, with the tool centre point of the newest joint state the server sent (forward
// kinematics of the Panda), and the task time runs from the first engage to the last target.
// Pure logic with time injected; not thread-safe (the client's io thread).
#include <cstdint>
#include <vector>

#include "fovea/client/net/client.hpp"
#include "fovea/client/teleop/controller.hpp"

namespace fovea::client::net {

class TaskScorer {
 public:
  explicit TaskScorer(std::vector<teleop::TaskTarget> targets) : targets_(std::move(targets)) {}

  /// The controller trace's time 0 (the first welcome); targets are not scored before it.
  void start(std::int64_t now_ns) { start_ns_ = now_ns; }
  std::int64_t started_ns() const { return start_ns_; }
  /// The operator engaged the robot (the first call counts).
  void engaged(std::int64_t now_ns) {
    if (!first_engage_ns_) first_engage_ns_ = now_ns;
  }
  /// A joint state arrived: scores the targets whose time has come into `sum` (targets, task time).
  void on_state(const robot::RobotState& st, std::int64_t now_ns, RunSummary& sum);

 private:
  std::vector<teleop::TaskTarget> targets_;
  std::size_t next_ = 0;
  std::int64_t start_ns_ = 0, first_engage_ns_ = 0;
};

}  // namespace fovea::client::net
