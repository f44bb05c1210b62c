#pragma once
// The streaming daemon: one control session per operator plus one TCP stream per foveal region,
// a foveation pipeline per operator (its own gaze, partition, sampling and encoding), latest-wins
// delivery. Boost.Asio stays inside server.cpp.
#include <memory>

#include "fovea/server/config.hpp"
#include "fovea/server/map_source.hpp"

namespace fovea::server {

class Server {
 public:
  /// Loads the profiles and the auth key (throws InputError for bad ones) and binds the ports
  /// (throws std::system_error when a port is taken).
  Server(ServerConfig config, std::shared_ptr<MapSource> map);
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
