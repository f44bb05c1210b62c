#pragma once
// The robot a server drives: an injected RobotDriver (driver.hpp), the RobotArbiter that decides
// which operator commands it, and the control loop that runs the arbiter's watchdog at the
// driver's control rate, independent of the network (a silent pilot's arm stops on time even
// while the io thread is busy).
//
// Owns: the driver, the arbiter, starting and stopping the control loop.
// Extension point: a real arm is a RobotDriver plus a ControlLoop (its own 1 kHz callback or a
// thread); simulated_panda() is the one wired in by default (robot.enabled).
// Threads: arbiter() is thread-safe (RobotArbiter locks); construction and destruction on one thread.
#include <functional>
#include <memory>
#include <string>

#include "fovea/server/robot/arbiter.hpp"
#include "fovea/server/robot/driver.hpp"

namespace fovea::server::robot {

class RobotService {
 public:
  /// start(tick): calls tick(system clock ns) at the driver's control rate until stop() (which joins).
  struct ControlLoop {
    std::function<void(std::function<void(std::int64_t)>)> start;
    std::function<void()> stop;
  };

  /// Starts the loop. `name` is for the start-up log ("simulated Panda").
  RobotService(std::unique_ptr<RobotDriver> driver, ArbiterConfig config, ControlLoop loop, std::string name);
  ~RobotService();
  RobotService(const RobotService&) = delete;
  RobotService& operator=(const RobotService&) = delete;

  /// The simulated Panda stepping at 1 kHz on its own real-time thread, which also runs the watchdog.
  static std::unique_ptr<RobotService> simulated_panda(ArbiterConfig config);

  RobotArbiter& arbiter() { return *arbiter_; }
  RobotDriver& driver() { return *driver_; }
  const std::string& name() const { return name_; }

 private:
  std::unique_ptr<RobotDriver> driver_;
  std::unique_ptr<RobotArbiter> arbiter_;
  ControlLoop loop_;
  std::string name_;
};

}  // namespace fovea::server::robot
