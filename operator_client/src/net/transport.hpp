#pragma once
// The transport seam of the operator's connection: one byte stream to the server (the control
// session, or one region stream). Everything above it (connection.cpp: framing, handshake,
// reading, the write queue) sees only this class: plain TCP, or TLS 1.3 with mutual authentication
// when the client has a TLS context (tls.* set; common/net/tls.hpp).
//
//   Transport t(ioc);                          // a plain TCP stream
//   Transport t(ioc, tls, "robot-site.lab");   // TLS: the server's certificate must name that host
//   t.socket()                                 // the lowest-layer tcp::socket: connect, options, TCP_INFO
//   co_await t.async_handshake()               // after connecting: "" or why (TLS: untrusted, wrong name, ...)
//   asio::async_read(t, ...), asio::async_write(t, ...), async_read_message(t, ...)
//                                              // it is an Asio AsyncReadStream + AsyncWriteStream
//   t.close()                                  // shutdown + close, idempotent
//
// Not thread-safe: used on the client's io thread only.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/async_result.hpp>
#include <boost/asio/awaitable.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <chrono>
#include <memory>
#include <string>

#include "fovea/common/net/tls.hpp"

namespace fovea::client::net {

class Transport {
 public:
  using tcp = boost::asio::ip::tcp;
  using executor_type = tcp::socket::executor_type;

  /// Plain TCP.
  explicit Transport(boost::asio::io_context& ioc) : socket_(ioc) {}
  /// TLS over TCP when `tls` is set (else plain): `host` is the name or IP address the server's
  /// certificate must carry; the handshake gives up after `timeout`.
  Transport(boost::asio::io_context& ioc, std::shared_ptr<const ::fovea::net::TlsContext> tls, std::string host,
            std::chrono::milliseconds timeout)
      : socket_(ioc), ctx_(std::move(tls)), host_(std::move(host)), timeout_(timeout) {
    if (ctx_) tls_ = std::make_unique<::fovea::net::TlsSocket>(std::move(socket_), ctx_->native());
  }
  Transport(const Transport&) = delete;
  Transport& operator=(const Transport&) = delete;

  executor_type get_executor() { return socket().get_executor(); }
  /// The TCP socket underneath: connect it, set options on it, read its kernel counters.
  tcp::socket& socket() { return tls_ ? tls_->next_layer() : socket_; }
  bool is_open() const { return tls_ ? tls_->next_layer().is_open() : socket_.is_open(); }
  bool secure() const { return tls_ != nullptr; }

  /// After the TCP connection is made: "" when the stream is ready, else why not. Plain TCP has
  /// nothing to agree on; TLS verifies the server (chain to tls.ca_file, its name) and presents this
  /// operator's certificate (which the server checks after this returns: its refusal comes as an
  /// alert on the first read).
  boost::asio::awaitable<std::string> async_handshake() {
    if (!tls_) co_return std::string();
    const auto h = co_await ::fovea::net::tls_connect(*tls_, *ctx_, host_, timeout_);
    co_return h.error;
  }

  template <typename MutableBuffers, typename Token>
  auto async_read_some(const MutableBuffers& b, Token&& token) {
    return boost::asio::async_initiate<Token, void(boost::system::error_code, std::size_t)>(
        [this](auto handler, const MutableBuffers& buffers) {
          if (tls_) tls_->async_read_some(buffers, std::move(handler));
          else socket_.async_read_some(buffers, std::move(handler));
        },
        token, b);
  }
  template <typename ConstBuffers, typename Token>
  auto async_write_some(const ConstBuffers& b, Token&& token) {
    return boost::asio::async_initiate<Token, void(boost::system::error_code, std::size_t)>(
        [this](auto handler, const ConstBuffers& buffers) {
          if (tls_) tls_->async_write_some(buffers, std::move(handler));
          else socket_.async_write_some(buffers, std::move(handler));
        },
        token, b);
  }

  void close() {
    boost::system::error_code ec;
    socket().shutdown(tcp::socket::shutdown_both, ec);
    socket().close(ec);
  }

 private:
  tcp::socket socket_;  ///< the connection without TLS (moved into tls_ with it)
  std::shared_ptr<const ::fovea::net::TlsContext> ctx_;
  std::unique_ptr<::fovea::net::TlsSocket> tls_;
  std::string host_;
  std::chrono::milliseconds timeout_{3000};
};

}  // namespace fovea::client::net
