#include "fovea/common/net/tls_config.hpp"

#include <algorithm>

#include "fovea/common/error.hpp"
#include "fovea/common/file_checks.hpp"

namespace fovea::net {

namespace {
bool printable_name(const std::string& s) {
  return !s.empty() && s.size() <= 255 &&
         std::all_of(s.begin(), s.end(), [](char ch) { return ch >= 0x20 && ch < 0x7f; });
}
}  // namespace

void validate_tls_config(const TlsConfig& c, TlsSide side, const std::string& prefix) {
  if (!c.enabled()) {
    if (side == TlsSide::server && !c.allowed_operators.empty())
      throw_input_error(prefix + ".allowed_operators", "set, but TLS is off (set tls.ca_file, tls.cert_file, tls.key_file)");
    if (side == TlsSide::client && !c.server_name.empty())
      throw_input_error(prefix + ".server_name", "set, but TLS is off (set tls.ca_file, tls.cert_file, tls.key_file)");
    return;
  }
  const struct {
    const std::string& value;
    const char* key;
  } files[] = {{c.ca_file, "ca_file"}, {c.cert_file, "cert_file"}, {c.key_file, "key_file"}};
  for (const auto& f : files)
    if (f.value.empty())
      throw_input_error(prefix + "." + f.key, "required with TLS on (tls.ca_file, tls.cert_file and tls.key_file go together)");
  require_readable_file(c.ca_file, "TLS CA file (" + prefix + ".ca_file)");
  require_readable_file(c.cert_file, "TLS certificate file (" + prefix + ".cert_file)");
  require_private_file(c.key_file, "TLS key file (" + prefix + ".key_file)");
  if (side == TlsSide::server) {
    if (c.allowed_operators.empty())
      throw_input_error(prefix + ".allowed_operators",
                        "empty: list the operator certificates' names (CN or DNS SAN), or \"*\" for any certificate "
                        "signed by tls.ca_file");
    for (const auto& n : c.allowed_operators)
      if (!printable_name(n))
        throw_input_error(prefix + ".allowed_operators", "'" + n + "' is not a certificate name (1-255 printable characters)");
    if (!c.server_name.empty()) throw_input_error(prefix + ".server_name", "is a client key (the server's name is in its certificate)");
  } else {
    if (!c.allowed_operators.empty()) throw_input_error(prefix + ".allowed_operators", "is a server key");
    if (!c.server_name.empty() && (!printable_name(c.server_name) || c.server_name.find(' ') != std::string::npos))
      throw_input_error(prefix + ".server_name", "'" + c.server_name + "' is not a host name or IP address");
  }
}

bool is_allowed(const std::vector<std::string>& allowed, const std::string& cn, const std::vector<std::string>& dns) {
  for (const auto& a : allowed)
    if (a == "*" || a == cn || std::find(dns.begin(), dns.end(), a) != dns.end()) return true;
  return false;
}

}  // namespace fovea::net
