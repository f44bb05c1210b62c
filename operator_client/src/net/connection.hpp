#pragma once
// One connection of the operator client to a remote_server: the control session and the region
// streams of one session, over Transport (transport.hpp: plain TCP or TLS 1.3).
//
// Owns: resolving and connecting (with the connect timeout), the handshake (Hello, the optional
// authentication challenge, Welcome, one StreamHello per region stream), reading whole protocol
// messages from the control session and the region streams, and the control session's writes (one
// in flight, the protocol's SendQueue and its drop rule: a server that does not read even the
// messages that cannot be dropped gets this connection closed, and the client connects again).
// Knows nothing of frames, gaze or statistics: client.cpp runs a session on top of it.
// Not thread-safe: the client's io thread only. Held by shared_ptr: pending writes keep it alive.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/awaitable.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fovea/client/config.hpp"
#include "fovea/common/protocol/asio_framing.hpp"
#include "fovea/common/protocol/auth.hpp"
#include "fovea/common/protocol/messages.hpp"
#include "fovea/common/protocol/probe_train.hpp"
#include "fovea/common/protocol/send_queue.hpp"
#include "transport.hpp"

namespace fovea::client::net {

/// One message of the probe stream: a padding train and its measure (rate control's capacity
/// probe), or why the stream ended.
struct ProbeRead {
  std::string error;                               ///< set: the stream ended (closed, refused, bad bytes)
  std::optional<protocol::ProbePadding> padding;   ///< the train
  std::optional<protocol::ProbeMeasure> measure;   ///< its arrival, when it could be timed
};

/// How an attempt to open a session ended.
struct OpenResult {
  enum class Kind { welcomed, problem, fatal } kind = Kind::problem;
  std::string what;             ///< the problem (logged by the caller); empty when welcomed
  protocol::Welcome welcome;    ///< when welcomed
};

class Connection : public std::enable_shared_from_this<Connection> {
 public:
  /// `tls`: the TLS context for every socket of the connection (null: plain TCP).
  Connection(boost::asio::io_context& ioc, const ClientConfig& cfg, const protocol::Key& key,
             std::shared_ptr<const ::fovea::net::TlsContext> tls = nullptr);

  /// Resolves cfg.server, connects the control session, says Hello (asking for `profile`),
  /// answers the authentication challenge if any, reads the Welcome, then connects and binds the
  /// region streams it lists. `fatal` for what retrying cannot fix (version, key, profile, a server
  /// whose TLS certificate is refused or that refuses this operator's).
  boost::asio::awaitable<OpenResult> open(const std::string& profile);

  boost::asio::awaitable<protocol::ReadResult> read_control();
  boost::asio::awaitable<protocol::ReadResult> read_region(std::size_t k);
  std::size_t region_streams() const { return streams_.size(); }
  /// The probe stream (stream.capacity_probe, plain TCP): attached when open() could connect it.
  /// A server without one refuses its hello; read_probe() then returns that error, and the session
  /// goes on without it.
  bool has_probe() const { return probe_ != nullptr; }
  /// The next message of the probe stream, each of its reads timed by the kernel's receive
  /// timestamp (SO_TIMESTAMPNS). Anything but a probe_padding ends it; so does a message over
  /// kMaxProbePayload (checked in its header, before anything is read into memory).
  boost::asio::awaitable<ProbeRead> read_probe();

  /// Queues a message on the control session (dropped when the connection is closed).
  void send(const protocol::Message& m);
  /// Called (io thread) when the connection closes itself because the server does not read.
  std::function<void(const std::string&)> on_problem;

  bool alive() const { return alive_; }
  void close();
  /// Bytes the kernel received on this connection's sockets (TCP_INFO), so far (kept at close).
  std::uint64_t socket_bytes();

 private:
  /// "" when connected (and the transport's handshake done), else why not.
  boost::asio::awaitable<std::string> connect(Transport& t, const boost::asio::ip::tcp::resolver::results_type& eps);
  std::unique_ptr<Transport> make_transport();
  boost::asio::awaitable<bool> write_now(Transport& t, const std::vector<std::uint8_t>& bytes);
  void write_next();

  boost::asio::io_context& ioc_;
  const ClientConfig& cfg_;
  const protocol::Key& key_;
  std::shared_ptr<const ::fovea::net::TlsContext> tls_;
  std::string tls_host_;  ///< the name the server's certificate must carry
  std::unique_ptr<Transport> control_;
  std::vector<std::unique_ptr<Transport>> streams_;
  std::unique_ptr<Transport> probe_;
  std::vector<std::uint8_t> probe_buf_;
  std::vector<std::uint8_t> control_buf_;
  std::vector<std::vector<std::uint8_t>> stream_bufs_;
  protocol::SendQueue queue_;
  bool writing_ = false, alive_ = true;
  std::uint64_t closed_socket_bytes_ = 0;
};

}  // namespace fovea::client::net
