#pragma once
// The transport seam of the server's sessions. ControlSession<Stream> and RegionStream<Stream> are
// written against a stream type, not a socket: today `tcp::socket` (PlainStream); an encrypted
// transport is `ssl::stream<tcp::socket>`, with no change to the sessions' logic. What a session
// needs of its Stream, and the only places it touches it:
//   - asio::async_read / async_write / stream.async_read_some (both types are AsyncStreams);
//   - lowest_socket(stream): the TCP socket underneath, for TCP_NODELAY, SO_SNDBUF,
//     TCP_NOTSENT_LOWAT, TCP_INFO, the peer's address, shutdown and close;
//   - co_await transport_handshake(stream): after accept, before the first protocol byte. A no-op for
//     plain TCP; an encrypted transport adds an overload (its server-side handshake) here;
//   - get_executor() for the session's timers.
// Accepting yields a tcp::socket; make_stream() turns it into the session's Stream (identity for
// plain TCP; an ssl::stream adds an overload that takes its context).
//
// Owns: socket options of every accepted connection, the peer's printable address, closing.
// Threads: io thread only.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio.hpp>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>

#include <string>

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

/// The transport's own handshake; plain TCP has none. Returns the error that ends the connection.
inline asio::awaitable<boost::system::error_code> transport_handshake(PlainStream&) { co_return boost::system::error_code{}; }

/// The accepted socket as the session's stream.
inline PlainStream make_stream(tcp::socket s) { return s; }

/// Socket options of every accepted connection (on the lowest layer).
struct SocketOptions {
  int send_buffer_bytes = 1 << 20;
  int notsent_lowat_bytes = 128 << 10;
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
