#pragma once
// One region's stream to one operator, and the stream hello that attaches it to its session.
//
// Owns: the connection of one region stream: one write in flight and a latest-wins slot (while a
// chunk is being written, a newer one replaces the waiting one, counted as dropped), so lag never
// grows; the watch that ends the stream on any byte or EOF from the client (it sends nothing after
// its hello); its counters.
// Transport seam: templated on the Stream (transport.hpp); the logic never names a socket type.
// Threads: io thread only.
#include <array>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "fovea/common/protocol/asio_framing.hpp"
#include "operator_registry.hpp"
#include "server_context.hpp"
#include "transport.hpp"

namespace fovea::server::net {

template <class Stream>
class RegionStream final : public RegionSink, public std::enable_shared_from_this<RegionStream<Stream>> {
 public:
  RegionStream(Stream s, std::uint8_t index) : stream_(std::move(s)), index_(index) {}

  void start_watch() {
    auto self = this->shared_from_this();
    stream_.async_read_some(asio::buffer(probe_), [self](boost::system::error_code ec, std::size_t) {
      if (!self->closed_) {
        if (!ec)
          spdlog::warn("region stream {} from {}: unexpected bytes, closing", self->index_,
                       peer_of(lowest_socket(self->stream_)));
        self->close();
      }
    });
  }

  void offer(std::shared_ptr<const OutChunk> c) override {
    if (closed_) return;
    if (!writing_) return write(std::move(c));
    if (c->unchanged_since && pending_ && !pending_->unchanged_since && pending_->frame_id == c->unchanged_since) {
      // "Unchanged since N" behind the waiting chunk of frame N: both go (a record is ~50 bytes).
      pending_record_ = std::move(c);
      return;
    }
    // Latest wins. A waiting record replaced by a newer one loses nothing the operator needs; a
    // waiting chunk does (counted: rate control then rebuilds every region).
    if (pending_ && !pending_->unchanged_since) ++dropped_;
    pending_ = std::move(c);
    pending_record_.reset();
  }

  void close() override {
    if (closed_) return;
    closed_ = true;
    close_stream(stream_);
  }
  std::uint64_t dropped() const override { return dropped_; }
  std::uint64_t bytes() const override { return bytes_; }
  std::uint64_t sent() const override { return sent_; }
  void restart_congestion(const std::string& cc) override {
    if (closed_) return;
    static constexpr char kReno[] = "reno";
    const int fd = lowest_socket(stream_).native_handle();
    ::setsockopt(fd, IPPROTO_TCP, TCP_CONGESTION, kReno, sizeof kReno - 1);
    ::setsockopt(fd, IPPROTO_TCP, TCP_CONGESTION, cc.data(), static_cast<socklen_t>(cc.size()));
  }
  std::optional<rate::TcpSample> tcp_sample() override {
    if (closed_) return std::nullopt;
    return rate::read_tcp_info(lowest_socket(stream_).native_handle());
  }

 private:
  void write(std::shared_ptr<const OutChunk> c) {
    writing_ = true;
    current_ = std::move(c);
    static const std::vector<std::uint8_t> kNone;
    const std::array<asio::const_buffer, 2> bufs{asio::buffer(current_->prefix),
                                                 asio::buffer(current_->data ? *current_->data : kNone)};
    auto self = this->shared_from_this();
    asio::async_write(stream_, bufs, [self](boost::system::error_code ec, std::size_t n) {
      self->writing_ = false;
      self->current_.reset();
      if (ec) {
        self->close();
        return;
      }
      self->bytes_ += n;
      ++self->sent_;
      if (self->pending_) {
        self->write(std::exchange(self->pending_, nullptr));
        self->pending_ = std::exchange(self->pending_record_, nullptr);  // a record waiting behind it
      }
    });
  }

  Stream stream_;
  std::uint8_t index_;
  std::array<std::uint8_t, 1> probe_{};
  std::shared_ptr<const OutChunk> current_, pending_, pending_record_;
  bool writing_ = false, closed_ = false;
  std::uint64_t dropped_ = 0, bytes_ = 0, sent_ = 0;
};

/// The half-open region connections (for closing them at shutdown), by their TCP socket.
using Handshaking = std::set<tcp::socket::lowest_layer_type*>;

/// A connection accepted on region k's port: the transport's handshake, then the stream hello
/// (session id, region index, token) within server.handshake_timeout_s; attaches it as the
/// session's region stream k, or refuses it (an Error, counted) and closes.
template <class Stream>
asio::awaitable<void> attach_region_stream(std::shared_ptr<ServerContext> ctx, Handshaking& handshaking, Stream s,
                                           std::uint8_t k) {
  auto& sock = lowest_socket(s);
  const std::string peer = peer_of(sock);
  if (ctx->stopping) co_return;
  handshaking.insert(&sock);
  struct Untrack {
    Handshaking& set;
    tcp::socket::lowest_layer_type* s;
    ~Untrack() { set.erase(s); }
  } untrack{handshaking, &sock};
  // TLS first (its own time limit): a refused peer never reaches the stream hello.
  const TransportPeer tp = co_await transport_handshake(s, ctx->transport);
  if (!tp.ok()) {
    ++ctx->defences.tls_refusals;
    spdlog::warn("tls: refused {} on region stream {}'s port: {}", peer, k, tp.error);
    co_return close_stream(s);
  }
  asio::steady_timer timer(s.get_executor());
  bool done = false;
  timer.expires_after(std::chrono::milliseconds(static_cast<int>(ctx->cfg.handshake_timeout_s * 1000)));
  timer.async_wait([&sock, &done](boost::system::error_code ec) {
    if (!ec && !done) {
      boost::system::error_code ignored;
      sock.close(ignored);
    }
  });
  std::vector<std::uint8_t> buf;
  protocol::ReadResult r = co_await protocol::async_read_message(s, 1024, buf);
  done = true;
  timer.cancel();
  auto refuse = [&](const std::string& why) {
    ++ctx->defences.refused_stream_hellos;
    spdlog::warn("region stream {} from {}: {}", k, peer, why);
    boost::system::error_code ec;
    asio::write(s, asio::buffer(protocol::encode(protocol::Error{protocol::ErrorCode::bad_stream, why})), ec);
    sock.close(ec);
  };
  if (!r.ok()) {
    if (!r.closed) refuse("bad stream hello: " + r.error());
    co_return;
  }
  const auto* h = std::get_if<protocol::StreamHello>(&std::get<protocol::Message>(r.value));
  if (!h) co_return refuse("expected stream_hello");
  // The probe stream (rate control's capacity probe) attaches on any region port.
  const bool probe = h->region_index == protocol::kProbeStreamIndex;
  if (probe && !ctx->probe_listener())
    co_return refuse("this server takes no probe stream (stream.rate_control auto and stream.capacity_probe true)");
  if (h->region_index != k && !probe)
    co_return refuse("stream hello for region " + std::to_string(h->region_index) + " on region " + std::to_string(k) +
                     "'s port");
  // Unknown session and wrong token get the same answer: a guesser learns nothing from it.
  const auto op = ctx->operators.find(h->session_id);
  if (!op || !protocol::equal(h->token, protocol::stream_token(ctx->key, op->auth_nonce, op->stream_secret,
                                                                h->session_id, h->region_index)))
    co_return refuse("unknown session or bad stream token");
  // Under TLS a region stream comes from the certificate its control session came with.
  if (tp.identity != op->certificate)
    co_return refuse("region stream's certificate '" + tp.identity + "' is not its session's ('" + op->certificate + "')");
  auto& slot = probe ? op->probe_stream : op->streams[k];
  // One stream per region and session, for the session's life: a second hello never replaces it.
  if (slot)
    co_return refuse(probe ? std::string("the probe stream of this session is already attached")
                           : "region stream " + std::to_string(k) + " of this session is already attached");
  // The probe stream keeps the reno of region 0's listener: a socket that never ran BBR is not
  // paced, so a train leaves at once and the bottleneck spreads it (BBR would pace it at its own
  // old estimate, which is what the train must see past); its losses cost only the probe. A region
  // stream accepted there gets the streams' congestion control before its first byte.
  if (!probe && k == 0 && ctx->probe_listener())
    ::setsockopt(sock.native_handle(), IPPROTO_TCP, TCP_CONGESTION, ctx->stream_congestion.data(),
                 static_cast<socklen_t>(ctx->stream_congestion.size()));
  auto stream = std::make_shared<RegionStream<Stream>>(std::move(s), probe ? protocol::kProbeStreamIndex : k);
  stream->start_watch();
  slot = stream;
  spdlog::debug("operator {}: {} connected", op->name, probe ? std::string("probe stream") : "region stream " + std::to_string(k));
}

}  // namespace fovea::server::net
