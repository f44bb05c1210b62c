// The operator's connection to a remote_server: connect, handshake, read, write. See connection.hpp.
#include "connection.hpp"

#include <spdlog/spdlog.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/asio/write.hpp>
#include <chrono>

#include "fovea/common/protocol/socket_counters.hpp"

namespace fovea::client::net {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace fovea::protocol;
using asio::awaitable;
using asio::use_awaitable;

Connection::Connection(asio::io_context& ioc, const ClientConfig& cfg, const Key& key)
    : ioc_(ioc), cfg_(cfg), key_(key), control_(ioc) {}

awaitable<bool> Connection::connect(Transport& t, const tcp::resolver::results_type& eps) {
  asio::steady_timer timer(ioc_);
  timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg_.connect_timeout_s * 1000)));
  timer.async_wait([&t](boost::system::error_code ec) {
    if (!ec) t.close();
  });
  boost::system::error_code ec;
  co_await asio::async_connect(t.socket(), eps, asio::redirect_error(use_awaitable, ec));
  timer.cancel();
  if (ec) co_return false;
  t.socket().set_option(tcp::no_delay(true), ec);
  ec = co_await t.async_handshake();
  co_return !ec;
}

awaitable<bool> Connection::write_now(Transport& t, const std::vector<std::uint8_t>& bytes) {
  boost::system::error_code ec;
  co_await asio::async_write(t, asio::buffer(bytes), asio::redirect_error(use_awaitable, ec));
  co_return !ec;
}

awaitable<OpenResult> Connection::open(const std::string& profile) {
  auto self = shared_from_this();
  auto problem = [](std::string what) { return OpenResult{OpenResult::Kind::problem, std::move(what), {}}; };
  auto fatal = [](std::string what) { return OpenResult{OpenResult::Kind::fatal, std::move(what), {}}; };
  const auto colon = cfg_.server.rfind(':');
  const std::string host = cfg_.server.substr(0, colon), port = cfg_.server.substr(colon + 1);
  tcp::resolver resolver(ioc_);
  boost::system::error_code ec;
  const auto eps = co_await resolver.async_resolve(host, port, asio::redirect_error(use_awaitable, ec));
  if (ec) co_return problem(fmt::format("cannot resolve {}: {}", cfg_.server, ec.message()));
  if (!co_await connect(control_, eps)) co_return problem(fmt::format("cannot connect to {}", cfg_.server));

  // Named buffers, not temporaries or messages by value, across co_await: GCC 12 destroys those wrongly.
  const auto hello = encode(Hello{kProtocolVersion, cfg_.name, 0, profile});
  co_await write_now(control_, hello);
  ReadResult r = co_await read_control();
  Nonce nonce{};  // the session's challenge; zeros without authentication
  if (r.ok() && std::holds_alternative<AuthChallenge>(std::get<Message>(r.value))) {
    if (!key_.enabled()) co_return fatal("the server requires authentication and no auth_key_file is configured");
    nonce = std::get<AuthChallenge>(std::get<Message>(r.value)).nonce;
    const auto response = encode(AuthResponse{auth_mac(key_, nonce, cfg_.name)});
    co_await write_now(control_, response);
    r = co_await read_control();
  }
  if (!r.ok()) {
    close();
    co_return problem(fmt::format("handshake with {} failed: {}", cfg_.server, r.error()));
  }
  const Message& first = std::get<Message>(r.value);
  if (const auto* e = std::get_if<Error>(&first)) {
    close();
    const bool hopeless = e->code == ErrorCode::auth_failed || e->code == ErrorCode::version_mismatch ||
                          e->code == ErrorCode::unknown_profile;
    co_return (hopeless ? fatal : problem)("server refused the connection: " + e->reason);
  }
  const auto* w = std::get_if<Welcome>(&first);
  if (!w) {
    close();
    co_return problem("expected welcome, got " + std::string(to_string(type_of(first))));
  }
  if (w->version != kProtocolVersion) co_return fatal("server speaks protocol " + std::to_string(w->version));
  OpenResult out{OpenResult::Kind::welcomed, "", *w};

  for (std::size_t k = 0; k < out.welcome.region_ports.size(); ++k) {
    auto s = std::make_unique<Transport>(ioc_);
    const std::string region_port = std::to_string(out.welcome.region_ports[k]);
    const auto reps = co_await resolver.async_resolve(host, region_port, asio::redirect_error(use_awaitable, ec));
    if (ec || !co_await connect(*s, reps)) {
      close();
      co_return problem(fmt::format("cannot connect region stream {} (port {})", k, out.welcome.region_ports[k]));
    }
    const auto k8 = static_cast<std::uint8_t>(k);
    const auto stream_hello =
        encode(StreamHello{out.welcome.session_id, k8, stream_token(key_, nonce, out.welcome.stream_secret, out.welcome.session_id, k8)});
    co_await write_now(*s, stream_hello);
    streams_.push_back(std::move(s));
  }
  stream_bufs_.resize(streams_.size());
  co_return out;
}

awaitable<ReadResult> Connection::read_control() { return async_read_message(control_, 1u << 20, control_buf_); }

awaitable<ReadResult> Connection::read_region(std::size_t k) {
  return async_read_message(*streams_[k], cfg_.max_message_bytes, stream_bufs_[k]);
}

void Connection::send(const Message& m) {
  if (!alive_) return;
  // A server that does not read its control session must not grow the client: stale kinds are
  // dropped, and when even the others pile up the connection is closed (and made again).
  if (queue_.push(std::make_shared<std::vector<std::uint8_t>>(encode(m)), droppable(m)) == SendQueue::Push::overflow) {
    if (on_problem)
      on_problem(fmt::format("the server at {} does not read its control session ({} messages queued), reconnecting",
                             cfg_.server, queue_.size()));
    close();
    return;
  }
  if (!writing_) write_next();
}

void Connection::write_next() {
  if (queue_.empty() || !alive_) return;
  writing_ = true;
  asio::async_write(control_, asio::buffer(*queue_.front()), [self = shared_from_this()](boost::system::error_code ec, std::size_t) {
    self->writing_ = false;
    self->queue_.pop_front();
    if (ec) return self->close();
    self->write_next();
  });
}

std::uint64_t Connection::socket_bytes() {
  if (!alive_) return closed_socket_bytes_;
  std::uint64_t n = 0;
  auto add = [&](Transport& t) {
    if (t.is_open()) n += tcp_counters(t.socket().native_handle()).bytes_received;
  };
  add(control_);
  for (auto& s : streams_) add(*s);
  return n;
}

void Connection::close() {
  if (alive_) closed_socket_bytes_ = socket_bytes();
  alive_ = false;
  control_.close();
  for (auto& s : streams_) s->close();
}

}  // namespace fovea::client::net
