#pragma once
// The transport seam of the operator's connection: one byte stream to the server (the control
// session, or one region stream). Everything above it (connection.cpp: framing, handshake,
// reading, the write queue) sees only this class, so a secured stream replaces the plain one here
// and nowhere else.
//
//   Transport t(ioc);                          // a plain TCP stream (today's only kind)
//   t.socket()                                 // the lowest-layer tcp::socket: connect, options, TCP_INFO
//   co_await t.async_handshake()               // after connecting; a no-op for plain TCP
//   asio::async_read(t, ...), asio::async_write(t, ...), async_read_message(t, ...)
//                                              // it is an Asio AsyncReadStream + AsyncWriteStream
//   t.close()                                  // shutdown + close, idempotent
//
// TLS: hold an `ssl::stream<tcp::socket>` (e.g. a std::variant with the plain socket, chosen by a
// constructor taking the ssl::context), forward async_read_some / async_write_some to it, return its
// next_layer() from socket(), and run its client handshake in async_handshake(). Connection code does
// not change. Not thread-safe: used on the client's io thread only.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/awaitable.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>

namespace fovea::client::net {

class Transport {
 public:
  using tcp = boost::asio::ip::tcp;
  using executor_type = tcp::socket::executor_type;

  explicit Transport(boost::asio::io_context& ioc) : socket_(ioc) {}
  Transport(const Transport&) = delete;
  Transport& operator=(const Transport&) = delete;

  executor_type get_executor() { return socket_.get_executor(); }
  /// The TCP socket underneath: connect it, set options on it, read its kernel counters.
  tcp::socket& socket() { return socket_; }
  bool is_open() const { return socket_.is_open(); }

  /// After the TCP connection is made; for plain TCP there is nothing to agree on.
  boost::asio::awaitable<boost::system::error_code> async_handshake() { co_return boost::system::error_code{}; }

  template <typename MutableBuffers, typename Token>
  auto async_read_some(const MutableBuffers& b, Token&& token) {
    return socket_.async_read_some(b, std::forward<Token>(token));
  }
  template <typename ConstBuffers, typename Token>
  auto async_write_some(const ConstBuffers& b, Token&& token) {
    return socket_.async_write_some(b, std::forward<Token>(token));
  }

  void close() {
    boost::system::error_code ec;
    socket_.shutdown(tcp::socket::shutdown_both, ec);
    socket_.close(ec);
  }

 private:
  tcp::socket socket_;
};

}  // namespace fovea::client::net
