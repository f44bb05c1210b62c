#pragma once
// The transport seam of the server's sessions. ControlSession<Stream> and RegionStream<Stream> are
// written against a stream type, not a socket: `tcp::socket` (PlainStream) or, when tls.* is set,
// `ssl::stream<tcp::socket>` (TlsStream), with no change to the sessions' logic. What a session
// needs of its Stream, and the only places it touches it:
//   - asio::async_read / async_write / stream.async_read_some (both types are AsyncStreams);
//   - lowest_socket(stream): the TCP socket underneath, for TCP_NODELAY, SO_SNDBUF,
//     TCP_NOTSENT_LOWAT, TCP_INFO, the peer's address, shutdown and close;
//   - co_await transport_handshake(stream, security): after accept, before the first protocol byte. A
//     no-op for plain TCP; for TLS (TlsStream) the server side of the TLS 1.3 handshake;
//   - get_executor() for the session's timers.
// Accepting yields a tcp::socket; make_stream() turns it into the session's Stream (identity for
// plain TCP; the TLS overload takes the TLS context).
//
// Owns: socket options of every accepted connection, the peer's printable address, closing.
// Threads: io thread only.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio.hpp>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>

#include <chrono>
#include <memory>
#include <string>

#include "fovea/common/net/tls.hpp"

namespace fovea::server::net {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;

/// The plain TCP transport.
using PlainStream = tcp::socket;

/// The TCP socket under any stream (a tcp::socket is its own lowest layer).
template <class Stream>
auto& lowest_socket(Stream& s) {
  return s.lowest_layer();
}

/// The TLS transport (tls.* set): TLS 1.3, the operator's certificate required and checked
/// (common/net/tls.hpp). Socket options still go on lowest_socket(); one record at most is
/// buffered inside, so one write in flight and latest-wins above it behave as on plain TCP.
using TlsStream = ::fovea::net::TlsSocket;

/// What the transport handshake needs: the TLS context (null: plain TCP) and its time limit.
struct TransportSecurity {
  std::shared_ptr<const ::fovea::net::TlsContext> tls;
  std::chrono::milliseconds timeout{5000};
};

/// What the transport handshake found: why the peer is refused (error), or who it is (identity:
/// its verified certificate's CN under TLS, empty for plain TCP).
struct TransportPeer {
  std::string error, identity;
  bool ok() const { return error.empty(); }
};

/// The transport's own handshake; plain TCP has none.
inline asio::awaitable<TransportPeer> transport_handshake(PlainStream&, const TransportSecurity&) { co_return TransportPeer{}; }

/// The server side of the TLS handshake: the refusal's reason (no certificate, untrusted, expired,
/// not allowed, not TLS, timed out, ...) or the operator certificate's name.
inline asio::awaitable<TransportPeer> transport_handshake(TlsStream& s, const TransportSecurity& t) {
  const ::fovea::net::TlsHandshake h = co_await ::fovea::net::tls_accept(s, *t.tls, t.timeout);
  co_return TransportPeer{h.error, h.peer_name};
}

/// The accepted socket as the session's stream.
inline PlainStream make_stream(tcp::socket s) { return s; }
inline TlsStream make_stream(tcp::socket s, const ::fovea::net::TlsContext& tls) { return TlsStream(std::move(s), tls.native()); }

/// Socket options of every accepted connection (on the lowest layer).
struct SocketOptions {
  int send_buffer_bytes = 1 << 20;
  int notsent_lowat_bytes = 128 << 10;
  std::string congestion;  ///< TCP_CONGESTION; "" = the system's default (checked at start: config.cpp)
};

template <class Socket>
void configure_socket(Socket& s, const SocketOptions& o) {
  boost::system::error_code ec;
  s.set_option(tcp::no_delay(true), ec);
  s.set_option(asio::socket_base::send_buffer_size(o.send_buffer_bytes), ec);
  // The socket reports writable only while little is still unsent, so a chunk waits in our
  // latest-wins slot (where a newer one can replace it) instead of in the kernel's queue.
  const int lowat = o.notsent_lowat_bytes;
  ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_NOTSENT_LOWAT, &lowat, sizeof lowat);
  if (!o.congestion.empty())
    ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_CONGESTION, o.congestion.data(), static_cast<socklen_t>(o.congestion.size()));
}

/// "address:port" of the peer, "?" when the socket has none.
template <class Socket>
std::string peer_of(const Socket& s) {
  boost::system::error_code ec;
  const auto ep = s.remote_endpoint(ec);
  return ec ? std::string("?") : ep.address().to_string() + ":" + std::to_string(ep.port());
}

/// Shuts down and closes the TCP socket under `stream` (errors ignored: the peer may be gone).
template <class Stream>
void close_stream(Stream& stream) {
  boost::system::error_code ec;
  auto& s = lowest_socket(stream);
  s.shutdown(tcp::socket::shutdown_both, ec);
  s.close(ec);
}

}  // namespace fovea::server::net
