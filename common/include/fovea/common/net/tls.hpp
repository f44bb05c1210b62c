#pragma once
// TLS 1.3 with mutual authentication for the daemons' sockets: Boost.Asio SSL streams over
// OpenSSL. A TlsContext is made once at start from a TlsConfig (tls_config.hpp); each accepted or
// connected TCP socket is wrapped in a TlsSocket and goes through tls_accept / tls_connect, which
// verify the peer (chain to the CA, validity, the server's name on the client, the allow-list on
// the server) and say why a peer was refused. Only network code includes this header: it pulls in
// Asio's SSL and OpenSSL's headers (library fovea_tls).
//
// Latency: a TlsSocket keeps the TCP socket's behaviour for the region streams. Socket options go
// on lowest_layer() (TCP_NODELAY, SO_SNDBUF, TCP_NOTSENT_LOWAT apply unchanged: TLS adds no
// buffering of its own beyond one record of at most 17 KiB being encrypted or written, so an
// async_write with one write in flight completes when the kernel has taken the bytes, as on a plain
// socket, and a latest-wins slot above it keeps working).
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/awaitable.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl/context.hpp>
#include <boost/asio/ssl/stream.hpp>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "fovea/common/net/tls_config.hpp"

namespace fovea::net {

using TlsSocket = boost::asio::ssl::stream<boost::asio::ip::tcp::socket>;

/// A loaded TLS configuration: TLS 1.3 only, this side's certificate and key, the CA as the only
/// trust anchor; the server requires a client certificate, the client verifies the server's. Made
/// once at start; shared by all connections afterwards (read-only: safe from any thread).
class TlsContext {
 public:
  /// Throws InputError naming the key (`prefix`.cert_file, …) and the file for a file that is
  /// missing, not PEM, a key that does not match the certificate, or a certificate already expired;
  /// validate_tls_config's checks come first.
  static std::shared_ptr<const TlsContext> make(const TlsConfig& c, TlsSide side, const std::string& prefix = "tls");
  ~TlsContext();

  TlsSide side() const { return side_; }
  /// Asio's stream constructor takes a non-const context; a TlsContext is not changed after make().
  boost::asio::ssl::context& native() const { return *ctx_; }
  const std::vector<std::string>& allowed_operators() const { return allowed_; }
  /// One line for the start-up log: protocol, own certificate's CN and expiry, CA, allow-list.
  const std::string& describe() const { return description_; }

 private:
  TlsContext() = default;
  TlsSide side_ = TlsSide::server;
  std::unique_ptr<boost::asio::ssl::context> ctx_;
  std::vector<std::string> allowed_;
  std::string description_;
};

/// The outcome of one TLS handshake.
struct TlsHandshake {
  /// Empty on success; otherwise why the peer was refused or the handshake failed, beginning with
  /// one of: "no certificate", "untrusted", "expired", "not yet valid", "wrong name", "not allowed",
  /// "not TLS", "TLS version", "timed out", "refused by the peer", "closed".
  std::string error;
  std::string peer_name;  ///< verified peer certificate's subject CN (printable), on success
  std::string cipher;     ///< negotiated cipher suite, on success (e.g. TLS_AES_256_GCM_SHA384)
  bool ok() const { return error.empty(); }
};

/// Server side of the handshake on an accepted socket, given `timeout` (then the socket's
/// operations are cancelled and the error is "timed out …"). The stream's executor must be one
/// thread or a strand; `s` must outlive the awaitable. On failure the caller closes the socket.
boost::asio::awaitable<TlsHandshake> tls_accept(TlsSocket& s, const TlsContext& ctx, std::chrono::milliseconds timeout);

/// Client side on a connected socket. `host`: the DNS name or IP address the server's certificate
/// must carry (TlsConfig::server_name, else the host dialled); a name is also sent as SNI.
boost::asio::awaitable<TlsHandshake> tls_connect(TlsSocket& s, const TlsContext& ctx, const std::string& host,
                                                 std::chrono::milliseconds timeout);

/// Words for an error on an established TLS stream (a read or write after the handshake), for
/// logs: a TLS 1.3 client learns that the server refused its certificate only here, as an alert
/// ("refused by the peer: tlsv13 alert certificate required"); a peer's close without close_notify
/// is "closed".
std::string describe_tls_error(const boost::system::error_code& ec);

/// True for the errors that mean the peer went away (EOF, reset, truncated TLS stream), which a
/// reader reports as a closed connection rather than a protocol error.
bool is_tls_close(const boost::system::error_code& ec);

}  // namespace fovea::net
