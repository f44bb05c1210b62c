// The operator's connection to a remote_server: connect, handshake, read, write. See connection.hpp.
#include "connection.hpp"

#include <spdlog/spdlog.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/asio/write.hpp>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstring>

#include "fovea/common/protocol/socket_counters.hpp"

namespace fovea::client::net {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace fovea::protocol;
using asio::awaitable;
using asio::use_awaitable;

namespace {
/// The host part of "HOST:PORT" ("[::1]:47800" → "::1").
std::string host_of(const std::string& server) {
  std::string host = server.substr(0, server.rfind(':'));
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  return host;
}
/// TLS failures that retrying cannot fix: the server's certificate refused here, a server that
/// does not speak TLS 1.3, or this operator's certificate refused there (an alert).
bool tls_hopeless(const std::string& why) {
  for (const char* p : {"untrusted", "expired", "not yet valid", "wrong name", "not TLS", "TLS version", "refused by the peer"})
    if (why.rfind(p, 0) == 0) return true;
  return false;
}
}  // namespace

Connection::Connection(asio::io_context& ioc, const ClientConfig& cfg, const Key& key,
                       std::shared_ptr<const ::fovea::net::TlsContext> tls)
    : ioc_(ioc),
      cfg_(cfg),
      key_(key),
      tls_(std::move(tls)),
      tls_host_(cfg.tls.server_name.empty() ? host_of(cfg.server) : cfg.tls.server_name),
      control_(make_transport()) {}

std::unique_ptr<Transport> Connection::make_transport() {
  if (!tls_) return std::make_unique<Transport>(ioc_);
  return std::make_unique<Transport>(ioc_, tls_, tls_host_,
                                     std::chrono::milliseconds(static_cast<int>(cfg_.connect_timeout_s * 1000)));
}

awaitable<std::string> Connection::connect(Transport& t, const tcp::resolver::results_type& eps) {
  asio::steady_timer timer(ioc_);
  timer.expires_after(std::chrono::milliseconds(static_cast<int>(cfg_.connect_timeout_s * 1000)));
  timer.async_wait([&t](boost::system::error_code ec) {
    if (!ec) t.close();
  });
  boost::system::error_code ec;
  co_await asio::async_connect(t.socket(), eps, asio::redirect_error(use_awaitable, ec));
  timer.cancel();
  std::string why;
  if (ec) {
    why = "tcp: " + ec.message();
    co_return why;
  }
  t.socket().set_option(tcp::no_delay(true), ec);
  why = co_await t.async_handshake();
  if (why.empty()) co_return why;
  t.close();
  why = "tls: " + why;
  co_return why;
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
  std::string why = co_await connect(*control_, eps);
  if (!why.empty()) {
    if (why.rfind("tls: ", 0) != 0) co_return problem(fmt::format("cannot connect to {}", cfg_.server));
    if (tls_hopeless(why.substr(5))) co_return fatal(fmt::format("{}: {}", cfg_.server, why));
    co_return problem(fmt::format("cannot connect to {}: {}", cfg_.server, why));
  }

  // Named buffers, not temporaries or messages by value, across co_await: GCC 12 destroys those wrongly.
  const auto hello = encode(Hello{kProtocolVersion, cfg_.name, 0, profile});
  co_await write_now(*control_, hello);
  ReadResult r = co_await read_control();
  Nonce nonce{};  // the session's challenge; zeros without authentication
  if (r.ok() && std::holds_alternative<AuthChallenge>(std::get<Message>(r.value))) {
    if (!key_.enabled()) co_return fatal("the server requires authentication and no auth_key_file is configured");
    nonce = std::get<AuthChallenge>(std::get<Message>(r.value)).nonce;
    const auto response = encode(AuthResponse{auth_mac(key_, nonce, cfg_.name)});
    co_await write_now(*control_, response);
    r = co_await read_control();
  }
  if (!r.ok()) {
    close();
    // Under TLS 1.3 the server's verdict on this operator's certificate arrives here, as an alert.
    if (tls_ && r.error().find("alert") != std::string::npos)
      co_return fatal(fmt::format("{}: tls: refused by the peer (this operator's certificate): {}", cfg_.server, r.error()));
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
    auto s = make_transport();
    const std::string region_port = std::to_string(out.welcome.region_ports[k]);
    const auto reps = co_await resolver.async_resolve(host, region_port, asio::redirect_error(use_awaitable, ec));
    // No temporaries in an expression with co_await (GCC 12 destroys them wrongly).
    std::string why;
    if (ec) why = "cannot resolve";
    else why = co_await connect(*s, reps);
    if (!why.empty()) {
      close();
      co_return problem(fmt::format("cannot connect region stream {} (port {}): {}", k, out.welcome.region_ports[k], why));
    }
    const auto k8 = static_cast<std::uint8_t>(k);
    const auto stream_hello =
        encode(StreamHello{out.welcome.session_id, k8, stream_token(key_, nonce, out.welcome.stream_secret, out.welcome.session_id, k8)});
    co_await write_now(*s, stream_hello);
    streams_.push_back(std::move(s));
  }
  stream_bufs_.resize(streams_.size());
  if (cfg_.capacity_probe && !tls_ && !out.welcome.region_ports.empty()) {
    // The probe stream, on region 0's port. Not under TLS: its trains are timed on the raw socket.
    auto p = make_transport();
    const std::string probe_port = std::to_string(out.welcome.region_ports[0]);
    const auto peps = co_await resolver.async_resolve(host, probe_port, asio::redirect_error(use_awaitable, ec));
    std::string why;
    if (ec) why = "cannot resolve";
    else why = co_await connect(*p, peps);
    if (why.empty()) {
      const int one = 1;
      ::setsockopt(p->socket().native_handle(), SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one);
      const auto probe_hello = encode(StreamHello{out.welcome.session_id, kProbeStreamIndex,
                                                  stream_token(key_, nonce, out.welcome.stream_secret, out.welcome.session_id,
                                                               kProbeStreamIndex)});
      co_await write_now(*p, probe_hello);
      probe_ = std::move(p);
    } else {
      spdlog::info("no probe stream (port {}): {}", out.welcome.region_ports[0], why);
    }
  }
  co_return out;
}

awaitable<ProbeRead> Connection::read_probe() {
  ProbeRead out;
  tcp::socket& sock = probe_->socket();
  std::array<std::uint8_t, kHeaderSize> head{};
  std::optional<Header> h;
  ProbeTrain train;
  std::size_t got = 0, total = kHeaderSize;
  while (got < total) {
    boost::system::error_code ec;
    co_await sock.async_wait(tcp::socket::wait_read, asio::redirect_error(use_awaitable, ec));
    if (ec || !sock.is_open()) {
      out.error = ec ? ec.message() : "closed";
      co_return out;
    }
    while (got < total) {
      // Reads of at most one segment, so that each read's timestamp is its own packet's.
      std::uint8_t* dst = got < kHeaderSize ? head.data() + got : probe_buf_.data() + (got - kHeaderSize);
      const std::size_t want = got < kHeaderSize ? kHeaderSize - got : std::min<std::size_t>(total - got, 1448);
      iovec iov{dst, want};
      alignas(cmsghdr) char control[CMSG_SPACE(sizeof(timespec))];
      msghdr msg{};
      msg.msg_iov = &iov;
      msg.msg_iovlen = 1;
      msg.msg_control = control;
      msg.msg_controllen = sizeof control;
      const ssize_t n = ::recvmsg(sock.native_handle(), &msg, MSG_DONTWAIT);
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
      if (n <= 0) {
        out.error = n == 0 ? "closed by the server" : std::string("recvmsg: ") + std::strerror(errno);
        co_return out;
      }
      timespec ts{};
      bool stamped = false;
      for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c))
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS && c->cmsg_len >= CMSG_LEN(sizeof ts)) {
          std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
          stamped = true;
        }
      if (!stamped) ::clock_gettime(CLOCK_REALTIME, &ts);  // the kernel's stamps are on this clock too
      got += static_cast<std::size_t>(n);
      if (!h && got == kHeaderSize) {
        auto parsed = parse_header(head, kMaxProbePayload);
        if (auto* e = std::get_if<std::string>(&parsed)) {
          out.error = *e;
          co_return out;
        }
        h = std::get<Header>(parsed);
        total = kHeaderSize + h->payload_size;
        probe_buf_.resize(h->payload_size);
        train.start(total);
      }
      if (h) train.on_read(got, static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec);
    }
  }
  auto decoded = decode_payload(*h, head, probe_buf_);
  if (auto* e = std::get_if<std::string>(&decoded)) {
    out.error = *e;
    co_return out;
  }
  const Message& m = std::get<Message>(decoded);
  if (const auto* p = std::get_if<ProbePadding>(&m)) {
    out.padding = *p;
    out.measure = train.result();
  } else if (const auto* e = std::get_if<Error>(&m)) {
    out.error = "refused by the server: " + e->reason;
  } else {
    out.error = std::string("unexpected ") + to_string(type_of(m)) + " on the probe stream";
  }
  co_return out;
}

awaitable<ReadResult> Connection::read_control() { return async_read_message(*control_, 1u << 20, control_buf_); }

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
  asio::async_write(*control_, asio::buffer(*queue_.front()), [self = shared_from_this()](boost::system::error_code ec, std::size_t) {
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
  add(*control_);
  for (auto& s : streams_) add(*s);
  if (probe_) add(*probe_);
  return n;
}

void Connection::close() {
  if (alive_) closed_socket_bytes_ = socket_bytes();
  alive_ = false;
  control_->close();
  for (auto& s : streams_) s->close();
  if (probe_) probe_->close();
}

}  // namespace fovea::client::net
