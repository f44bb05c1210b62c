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
#include "transport.hpp"
#include "../profile_registry.hpp"

namespace fovea::server::net {

/// Server-wide counters of defended events (io thread), in every operator's statistics.
struct Defences {
  std::uint64_t accept_errors = 0, refused_stream_hellos = 0, slow_peer_disconnects = 0, refused_gaze = 0,
                idle_disconnects = 0, session_failures = 0, tls_refusals = 0;
};

class ServerContext {
 public:
  ServerContext(ServerConfig c, std::shared_ptr<MapSource> m, std::unique_ptr<robot::RobotService> r);
  virtual ~ServerContext() = default;

  const ServerConfig cfg;
  const std::shared_ptr<MapSource> map;
  protocol::Key key;
  TransportSecurity transport;  ///< TLS context (null: plain TCP) and the handshake's time limit
  ProfileRegistry profiles;
  std::unique_ptr<robot::RobotService> robot;  ///< null: this server drives no robot
  OperatorRegistry operators;
  Defences defences;
  bool stopping = false;
  /// The capacity probe's stream attaches on region 0's port, whose listener uses reno: a socket
  /// that never ran BBR is not paced by the kernel (a socket switched away from BBR still is). A
  /// region stream accepted there is switched to stream_congestion after its hello. Empty: the
  /// probe is off and every listener keeps the streams' congestion control.
  std::string stream_congestion;
  bool probe_listener() const { return !stream_congestion.empty(); }

  robot::RobotArbiter* arbiter() { return robot ? &robot->arbiter() : nullptr; }
  /// Starts the per-frame pipeline thread of a newly registered operator.
  virtual void start_pipeline(const std::shared_ptr<Operator>& op) = 0;
};

}  // namespace fovea::server::net
