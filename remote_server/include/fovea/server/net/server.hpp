#pragma once
// The streaming daemon: one control session per operator plus one TCP stream per foveal region,
// a foveation pipeline per operator (its own gaze, partition, sampling and encoding), latest-wins
// delivery. Boost.Asio stays inside src/net/ (see server.cpp for the layout of the parts).
#include <memory>

#include "fovea/server/config.hpp"
#include "fovea/server/map_source.hpp"
#include "fovea/server/robot/robot_service.hpp"

namespace fovea::server {

class Server {
 public:
  /// Loads the profiles and the auth key (throws InputError for bad ones) and binds the ports
  /// (throws std::system_error when a port is taken). `robot`: the robot to drive; null with
  /// robot.enabled = the simulated Panda (RobotService::simulated_panda); none without robot.enabled.
  Server(ServerConfig config, std::shared_ptr<MapSource> map, std::unique_ptr<robot::RobotService> robot = nullptr);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  /// Serves until stop() or SIGINT/SIGTERM (when handle_signals). SIGHUP reloads the profiles.
  void run(bool handle_signals = true);
  /// Thread-safe; makes run() return.
  void stop();

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace fovea::server
