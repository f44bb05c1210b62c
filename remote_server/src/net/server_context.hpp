#pragma once
// What the sessions of one server share and talk to: the configuration, the key, the map, the
// profile registry, the operator registry, the robot (optional) and the server-wide defence
// counters. The server (server.cpp) owns one and hands every session a shared reference to it.
//
// Owns: nothing but the wiring; each part owns its own state (see its header).
// Threads: io thread only, except what the parts state of themselves (ProfileRegistry, the
// robot's arbiter and MapSource are thread-safe).
#include <cstdint>
#include <memory>

#include "fovea/common/protocol/auth.hpp"
#include "fovea/server/config.hpp"
#include "fovea/server/map_source.hpp"
#include "fovea/server/robot/robot_service.hpp"
#include "operator_registry.hpp"
#include "../profile_registry.hpp"

namespace fovea::server::net {

/// Server-wide counters of defended events (io thread), in every operator's statistics.
struct Defences {
  std::uint64_t accept_errors = 0, refused_stream_hellos = 0, slow_peer_disconnects = 0, refused_gaze = 0,
                idle_disconnects = 0, session_failures = 0;
};

class ServerContext {
 public:
  ServerContext(ServerConfig c, std::shared_ptr<MapSource> m, std::unique_ptr<robot::RobotService> r);
  virtual ~ServerContext() = default;

  const ServerConfig cfg;
  const std::shared_ptr<MapSource> map;
  protocol::Key key;
  ProfileRegistry profiles;
  std::unique_ptr<robot::RobotService> robot;  ///< null: this server drives no robot
  OperatorRegistry operators;
  Defences defences;
  bool stopping = false;

  robot::RobotArbiter* arbiter() { return robot ? &robot->arbiter() : nullptr; }
  /// Starts the per-frame pipeline thread of a newly registered operator.
  virtual void start_pipeline(const std::shared_ptr<Operator>& op) = 0;
};

}  // namespace fovea::server::net
