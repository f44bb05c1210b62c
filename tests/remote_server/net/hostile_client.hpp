#pragma once
// A protocol-aware peer for the hardening tests: speaks the wire format by hand (blocking Asio on
// loopback), so a test can send what no real client would: bad values, floods, other sessions'
// stream hellos, silence.
#include <poll.h>

#include <boost/asio.hpp>
#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fovea/common/protocol/auth.hpp"
#include "fovea/common/protocol/messages.hpp"

namespace fovea::test {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;

inline bool wait_readable(tcp::socket& s, int timeout_ms) {
  pollfd p{s.native_handle(), POLLIN, 0};
  return ::poll(&p, 1, timeout_ms) > 0;
}

/// Reads one message; nullopt on timeout, EOF, reset or a bad frame.
inline std::optional<protocol::Message> read_message(tcp::socket& s, int timeout_ms = 2000) {
  using namespace protocol;
  if (!wait_readable(s, timeout_ms)) return std::nullopt;
  boost::system::error_code ec;
  std::uint8_t head[kHeaderSize];
  asio::read(s, asio::buffer(head), ec);
  if (ec) return std::nullopt;
  auto h = parse_header(head);
  if (!std::holds_alternative<Header>(h)) return std::nullopt;
  std::vector<std::uint8_t> payload(std::get<Header>(h).payload_size);
  asio::read(s, asio::buffer(payload), ec);
  if (ec) return std::nullopt;
  auto m = decode_payload(std::get<Header>(h), head, payload);
  if (!std::holds_alternative<Message>(m)) return std::nullopt;
  return std::get<Message>(m);
}

/// Reads until an Error arrives (returned) or the connection ends / times out (nullopt).
inline std::optional<protocol::Error> read_until_error(tcp::socket& s, int timeout_ms = 3000) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (std::chrono::steady_clock::now() < end) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
    auto m = read_message(s, static_cast<int>(left.count()));
    if (!m) return std::nullopt;
    if (auto* e = std::get_if<protocol::Error>(&*m)) return *e;
  }
  return std::nullopt;
}

/// True when the peer closed the connection within `timeout_ms` (messages before the end are read
/// and discarded).
inline bool closed_by_peer(tcp::socket& s, int timeout_ms = 3000) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  std::vector<std::uint8_t> sink(1 << 16);
  while (std::chrono::steady_clock::now() < end) {
    if (!wait_readable(s, 50)) continue;
    boost::system::error_code ec;
    s.read_some(asio::buffer(sink), ec);
    if (ec) return true;
  }
  return false;
}

struct HostileClient {
  asio::io_context& ioc;
  std::uint16_t port;
  std::unique_ptr<tcp::socket> control;
  protocol::Nonce nonce{};
  protocol::Key key;
  protocol::Welcome welcome;
  std::string name = "hostile";

  HostileClient(asio::io_context& io, std::uint16_t p) : ioc(io), port(p) {}

  void connect(int receive_buffer = 0) {
    control = std::make_unique<tcp::socket>(ioc);
    control->open(tcp::v4());
    if (receive_buffer) control->set_option(asio::socket_base::receive_buffer_size(receive_buffer));
    control->connect({asio::ip::address_v4::loopback(), port});
  }
  void send(const protocol::Message& m) { asio::write(*control, asio::buffer(protocol::encode(m))); }
  bool try_send(const protocol::Message& m) {
    boost::system::error_code ec;
    asio::write(*control, asio::buffer(protocol::encode(m)), ec);
    return !ec;
  }

  /// Hello (and the challenge when `key` is set); true when welcomed.
  bool handshake(const std::string& operator_name, const std::string& profile = "F2", int receive_buffer = 0) {
    name = operator_name;
    connect(receive_buffer);
    send(protocol::Hello{protocol::kProtocolVersion, name, 0, profile});
    return finish_handshake();
  }
  bool finish_handshake() {
    auto m = read_message(*control);
    if (m && std::holds_alternative<protocol::AuthChallenge>(*m)) {
      nonce = std::get<protocol::AuthChallenge>(*m).nonce;
      send(protocol::AuthResponse{protocol::auth_mac(key, nonce, name)});
      m = read_message(*control);
    }
    if (!m || !std::holds_alternative<protocol::Welcome>(*m)) return false;
    welcome = std::get<protocol::Welcome>(*m);
    return true;
  }

  protocol::Mac token(std::uint8_t k) const {
    return protocol::stream_token(key, nonce, welcome.stream_secret, welcome.session_id, k);
  }
  /// A region stream socket that has sent `hello`.
  std::unique_ptr<tcp::socket> stream(const protocol::StreamHello& hello) {
    auto s = std::make_unique<tcp::socket>(ioc);
    s->connect({asio::ip::address_v4::loopback(), welcome.region_ports.at(hello.region_index)});
    asio::write(*s, asio::buffer(protocol::encode(hello)));
    return s;
  }

  static protocol::GazeSample gaze(std::uint64_t seq, std::array<double, 3> head_cm, std::array<double, 3> dir) {
    protocol::GazeSample g;
    g.sequence = seq;
    g.head_position_cm = head_cm;
    g.gaze_direction = dir;
    return g;
  }
};

}  // namespace fovea::test
