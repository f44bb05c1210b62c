#pragma once
// What both daemons configure for TLS 1.3 with mutual authentication (keys `tls.*` in server.yaml
// and client.yaml). Plain data and its checks: no OpenSSL, no Asio here (those are in tls.hpp,
// which only the network code includes).
#include <string>
#include <vector>

namespace fovea::net {

/// One side's TLS files and peer checks. TLS is on when any of the three files is set (then all
/// three must be). Paths are as given (relative to the daemon's working directory).
struct TlsConfig {
  std::string ca_file;    ///< PEM: the site CA that signed the peer's certificate (the only trust anchor)
  std::string cert_file;  ///< PEM: this side's certificate (intermediates may follow it)
  std::string key_file;   ///< PEM: its private key; refused when accessible by group or others
  /// Server only: operator certificates accepted, by subject CN or DNS SAN (exact, case-sensitive);
  /// "*" accepts any certificate the CA signed. Must not be empty with TLS on.
  std::vector<std::string> allowed_operators;
  /// Client only: the DNS name or IP address the server's certificate must carry; empty = the host
  /// part of the server address the client connects to.
  std::string server_name;

  bool enabled() const { return !ca_file.empty() || !cert_file.empty() || !key_file.empty(); }
};

enum class TlsSide { server, client };

/// Checks `c` before any socket is opened (does nothing when TLS is off): all three files set,
/// present and readable, the key file private (as the auth key file), on the server a non-empty
/// allow-list of printable names, on the client a well-formed server_name. Throws InputError
/// naming the key (`prefix` + ".key_file", …) or the file.
void validate_tls_config(const TlsConfig& c, TlsSide side, const std::string& prefix = "tls");

/// Whether the allow-list `allowed` admits a certificate with subject CN `cn` and DNS SANs `dns`.
bool is_allowed(const std::vector<std::string>& allowed, const std::string& cn, const std::vector<std::string>& dns);

}  // namespace fovea::net
