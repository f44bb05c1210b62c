// The robot a server drives (robot_service.hpp).
#include "fovea/server/robot/robot_service.hpp"

#include <chrono>

#include "fovea/server/robot/simulated_panda.hpp"
#include "fovea/common/clock.hpp"

namespace fovea::server::robot {

RobotService::RobotService(std::unique_ptr<RobotDriver> driver, ArbiterConfig config, ControlLoop loop, std::string name)
    : driver_(std::move(driver)),
      arbiter_(std::make_unique<RobotArbiter>(*driver_, config)),
      loop_(std::move(loop)),
      name_(std::move(name)) {
  if (loop_.start) loop_.start([a = arbiter_.get()](std::int64_t now_ns) { a->tick(now_ns); });
}

RobotService::~RobotService() {
  if (loop_.stop) loop_.stop();
}

std::unique_ptr<RobotService> RobotService::simulated_panda(ArbiterConfig config) {
  auto panda = std::make_unique<SimulatedPanda>();
  SimulatedPanda* p = panda.get();
  ControlLoop loop{[p](std::function<void(std::int64_t)> tick) {
                     p->start_realtime([tick = std::move(tick)](std::int64_t) { tick(system_now_ns()); });
                   },
                   [p] { p->stop_realtime(); }};
  return std::make_unique<RobotService>(std::move(panda), config, std::move(loop), "simulated Panda");
}

}  // namespace fovea::server::robot
