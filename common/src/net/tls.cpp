#include "fovea/common/net/tls.hpp"

#include <openssl/err.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>

#include <boost/asio/redirect_error.hpp>
#include <boost/asio/ssl/error.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/this_coro.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <ctime>

#include "fovea/common/error.hpp"
#include "fovea/common/protocol/validate.hpp"

namespace fovea::net {

namespace asio = boost::asio;
namespace ssl = boost::asio::ssl;

namespace {

/// OpenSSL's error queue as one line (and emptied), for the start-up errors.
std::string openssl_errors() {
  std::string out;
  while (const unsigned long e = ERR_get_error()) {
    char buf[256];
    ERR_error_string_n(e, buf, sizeof buf);
    if (!out.empty()) out += "; ";
    out += buf;
  }
  return out.empty() ? "unknown OpenSSL error" : out;
}

std::string asn1_string(const ASN1_STRING* s) {
  if (!s) return "";
  unsigned char* utf8 = nullptr;
  const int n = ASN1_STRING_to_UTF8(&utf8, s);
  if (n < 0) return "";
  std::string out(reinterpret_cast<const char*>(utf8), static_cast<std::size_t>(n));
  OPENSSL_free(utf8);
  return out;
}

/// Subject CN and the DNS / IP SAN entries of `cert`, raw (callers make them printable).
struct CertNames {
  std::string cn;
  std::vector<std::string> dns, ip;
};
CertNames names_of(X509* cert) {
  CertNames n;
  if (!cert) return n;
  X509_NAME* subject = X509_get_subject_name(cert);
  const int i = X509_NAME_get_index_by_NID(subject, NID_commonName, -1);
  if (i >= 0) n.cn = asn1_string(X509_NAME_ENTRY_get_data(X509_NAME_get_entry(subject, i)));
  auto* sans = static_cast<GENERAL_NAMES*>(X509_get_ext_d2i(cert, NID_subject_alt_name, nullptr, nullptr));
  for (int k = 0; sans && k < sk_GENERAL_NAME_num(sans); ++k) {
    const GENERAL_NAME* g = sk_GENERAL_NAME_value(sans, k);
    if (g->type == GEN_DNS) {
      n.dns.push_back(asn1_string(g->d.dNSName));
    } else if (g->type == GEN_IPADD) {
      const ASN1_OCTET_STRING* a = g->d.iPAddress;
      char buf[64] = "";
      if (a->length == 4)
        std::snprintf(buf, sizeof buf, "%d.%d.%d.%d", a->data[0], a->data[1], a->data[2], a->data[3]);
      else
        std::snprintf(buf, sizeof buf, "(IPv6 address)");
      n.ip.push_back(buf);
    }
  }
  GENERAL_NAMES_free(sans);
  return n;
}

/// "CN 'x', SAN 'a', 'b'" for logs, every peer-chosen string escaped.
std::string describe_names(const CertNames& n) {
  std::string s = "CN '" + protocol::printable(n.cn) + "'";
  std::string san;
  for (const auto& d : n.dns) san += (san.empty() ? "" : ", ") + std::string("'") + protocol::printable(d) + "'";
  for (const auto& d : n.ip) san += (san.empty() ? "" : ", ") + d;
  if (!san.empty()) s += ", SAN " + san;
  return s;
}

std::string asn1_time(const ASN1_TIME* t) {
  struct tm tm {};
  if (!t || ASN1_TIME_to_tm(t, &tm) != 1) return "?";
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M:%S UTC", &tm);
  return buf;
}

/// What one handshake's verify callback learnt: the first refusal reason, the verified peer's CN.
struct Verdict {
  std::string reason;
  std::string peer_cn;
  std::string expected_host;  // client side
};

std::string refusal(int err, X509* cert, const Verdict& v) {
  const CertNames n = names_of(cert);
  const std::string who = "certificate " + describe_names(n);
  switch (err) {
    case X509_V_ERR_CERT_HAS_EXPIRED:
      return "expired: " + who + " expired on " + asn1_time(X509_get0_notAfter(cert));
    case X509_V_ERR_CERT_NOT_YET_VALID:
      return "not yet valid: " + who + " is valid from " + asn1_time(X509_get0_notBefore(cert));
    case X509_V_ERR_HOSTNAME_MISMATCH:
    case X509_V_ERR_IP_ADDRESS_MISMATCH:
      return "wrong name: " + who + " is not for '" + protocol::printable(v.expected_host) + "'";
    case X509_V_ERR_INVALID_PURPOSE:
      return "untrusted: " + who + " is not for this use (" + X509_verify_cert_error_string(err) + ")";
    default:
      return "untrusted: " + who + ": " + X509_verify_cert_error_string(err);
  }
}

bool verify_peer(bool preverified, ssl::verify_context& vc, Verdict& v, const TlsContext& ctx) {
  X509_STORE_CTX* sc = vc.native_handle();
  X509* cert = X509_STORE_CTX_get_current_cert(sc);
  if (!preverified) {
    if (v.reason.empty()) v.reason = refusal(X509_STORE_CTX_get_error(sc), cert, v);
    return false;
  }
  if (X509_STORE_CTX_get_error_depth(sc) != 0) return true;
  const CertNames n = names_of(cert);
  if (ctx.side() == TlsSide::server) {
    if (!is_allowed(ctx.allowed_operators(), n.cn, n.dns)) {
      v.reason = "not allowed: certificate " + describe_names(n) + " is not in tls.allowed_operators";
      X509_STORE_CTX_set_error(sc, X509_V_ERR_APPLICATION_VERIFICATION);
      return false;
    }
  }
  v.peer_cn = protocol::printable(n.cn);
  return true;
}

/// Why a handshake failed when the verify callback did not say.
std::string handshake_error(const boost::system::error_code& ec, bool timed_out, std::chrono::milliseconds timeout) {
  if (timed_out) return "timed out: no TLS handshake within " + std::to_string(timeout.count()) + " ms";
  if (ec.category() == asio::error::get_ssl_category()) {
    const unsigned long e = static_cast<unsigned long>(ec.value());
    switch (ERR_GET_REASON(e)) {
      case SSL_R_PEER_DID_NOT_RETURN_A_CERTIFICATE:
        return "no certificate: the peer presented none";
      case SSL_R_WRONG_VERSION_NUMBER:
      case SSL_R_HTTP_REQUEST:
      case SSL_R_HTTPS_PROXY_REQUEST:
      case SSL_R_PACKET_LENGTH_TOO_LONG:
      case SSL_R_RECORD_LENGTH_MISMATCH:
        return std::string("not TLS: the peer does not speak TLS (a plaintext peer?): ") + ERR_reason_error_string(e);
      case SSL_R_UNSUPPORTED_PROTOCOL:
      case SSL_R_NO_PROTOCOLS_AVAILABLE:
      case SSL_R_TLSV1_ALERT_PROTOCOL_VERSION:
        return std::string("TLS version: the peer does not offer TLS 1.3: ") + ERR_reason_error_string(e);
      default:
        break;
    }
  }
  return describe_tls_error(ec);
}

asio::awaitable<TlsHandshake> handshake(TlsSocket& s, const TlsContext& ctx, ssl::stream_base::handshake_type type,
                                        std::shared_ptr<Verdict> v, std::chrono::milliseconds timeout) {
  s.set_verify_callback([v, &ctx](bool pre, ssl::verify_context& vc) { return verify_peer(pre, vc, *v, ctx); });
  struct Watch {
    bool done = false, fired = false;
  };
  auto watch = std::make_shared<Watch>();
  asio::steady_timer timer(co_await asio::this_coro::executor);
  timer.expires_after(timeout);
  // The timer's handler may run after this coroutine returned (cancelled, or already queued): it
  // touches the socket only while the handshake is still pending.
  timer.async_wait([watch, &s](boost::system::error_code ec) {
    if (ec || watch->done) return;
    watch->fired = true;
    boost::system::error_code ignored;
    s.lowest_layer().cancel(ignored);
  });
  boost::system::error_code ec;
  co_await s.async_handshake(type, asio::redirect_error(asio::use_awaitable, ec));
  watch->done = true;
  timer.cancel();
  TlsHandshake out;
  if (ec || watch->fired) {
    out.error = !v->reason.empty() ? v->reason : handshake_error(ec, watch->fired, timeout);
    co_return out;
  }
  out.peer_name = v->peer_cn;
  if (const char* c = SSL_get_cipher_name(s.native_handle())) out.cipher = c;
  co_return out;
}

}  // namespace

TlsContext::~TlsContext() = default;

std::shared_ptr<const TlsContext> TlsContext::make(const TlsConfig& c, TlsSide side, const std::string& prefix) {
  validate_tls_config(c, side, prefix);
  if (!c.enabled()) throw_input_error(prefix, "TLS is off (no tls.ca_file, tls.cert_file, tls.key_file)");
  std::shared_ptr<TlsContext> t(new TlsContext);
  t->side_ = side;
  t->allowed_ = c.allowed_operators;
  ERR_clear_error();
  t->ctx_ = std::make_unique<ssl::context>(side == TlsSide::server ? ssl::context::tls_server : ssl::context::tls_client);
  SSL_CTX* n = t->ctx_->native_handle();
  if (SSL_CTX_set_min_proto_version(n, TLS1_3_VERSION) != 1 || SSL_CTX_set_max_proto_version(n, TLS1_3_VERSION) != 1)
    throw std::runtime_error("OpenSSL refuses TLS 1.3 only: " + openssl_errors());
  // AES-128-GCM first: with AES-NI the cheapest of the three (bench_tls: 0.63 vs 0.75 ns/B to send
  // with AES-256-GCM, 1.08 with ChaCha20-Poly1305), all of them 128-bit secure or better.
  SSL_CTX_set_options(n, SSL_OP_NO_COMPRESSION | SSL_OP_CIPHER_SERVER_PREFERENCE);
  if (SSL_CTX_set_ciphersuites(n, "TLS_AES_128_GCM_SHA256:TLS_AES_256_GCM_SHA384:TLS_CHACHA20_POLY1305_SHA256") != 1)
    throw std::runtime_error("OpenSSL refuses the TLS 1.3 cipher suites: " + openssl_errors());
  if (SSL_CTX_load_verify_locations(n, c.ca_file.c_str(), nullptr) != 1)
    throw_input_error(prefix + ".ca_file", c.ca_file + ": not a PEM CA certificate: " + openssl_errors());
  if (SSL_CTX_use_certificate_chain_file(n, c.cert_file.c_str()) != 1)
    throw_input_error(prefix + ".cert_file", c.cert_file + ": not a PEM certificate: " + openssl_errors());
  if (SSL_CTX_use_PrivateKey_file(n, c.key_file.c_str(), SSL_FILETYPE_PEM) != 1) {
    const bool mismatch = ERR_GET_REASON(ERR_peek_last_error()) == X509_R_KEY_VALUES_MISMATCH;
    const std::string why = openssl_errors();
    if (mismatch) throw_input_error(prefix + ".key_file", c.key_file + ": does not match the certificate " + c.cert_file);
    throw_input_error(prefix + ".key_file", c.key_file + ": not a PEM private key: " + why);
  }
  if (SSL_CTX_check_private_key(n) != 1)
    throw_input_error(prefix + ".key_file", c.key_file + ": does not match the certificate " + c.cert_file);
  X509* own = SSL_CTX_get0_certificate(n);
  if (X509_cmp_current_time(X509_get0_notAfter(own)) < 0)
    throw_input_error(prefix + ".cert_file", c.cert_file + ": certificate expired on " + asn1_time(X509_get0_notAfter(own)));
  if (side == TlsSide::server) {
    // Mutual TLS: no client certificate, no connection. No session tickets (nobody resumes: every
    // connection authenticates in full), so nothing but our own messages follows the handshake.
    SSL_CTX_set_verify(n, SSL_VERIFY_PEER | SSL_VERIFY_FAIL_IF_NO_PEER_CERT, nullptr);
    if (STACK_OF(X509_NAME)* cas = SSL_load_client_CA_file(c.ca_file.c_str())) SSL_CTX_set_client_CA_list(n, cas);
    SSL_CTX_set_num_tickets(n, 0);
    SSL_CTX_set_session_cache_mode(n, SSL_SESS_CACHE_OFF);
  } else {
    SSL_CTX_set_verify(n, SSL_VERIFY_PEER, nullptr);
    SSL_CTX_set_session_cache_mode(n, SSL_SESS_CACHE_OFF);
  }
  std::string d = "TLS 1.3, mutual; certificate " + describe_names(names_of(own)) + " valid until " +
                  asn1_time(X509_get0_notAfter(own)) + "; CA " + c.ca_file;
  if (side == TlsSide::server) {
    std::string list;
    for (const auto& a : c.allowed_operators) list += (list.empty() ? "" : ", ") + (a == "*" ? std::string("* (any)") : "'" + a + "'");
    d += "; operators allowed: " + list;
  } else {
    d += "; server name checked: " + (c.server_name.empty() ? std::string("the host connected to") : "'" + c.server_name + "'");
  }
  t->description_ = d;
  return t;
}

asio::awaitable<TlsHandshake> tls_accept(TlsSocket& s, const TlsContext& ctx, std::chrono::milliseconds timeout) {
  return handshake(s, ctx, ssl::stream_base::server, std::make_shared<Verdict>(), timeout);
}

asio::awaitable<TlsHandshake> tls_connect(TlsSocket& s, const TlsContext& ctx, const std::string& host,
                                          std::chrono::milliseconds timeout) {
  auto v = std::make_shared<Verdict>();
  v->expected_host = host;
  SSL* ssl = s.native_handle();
  boost::system::error_code ec;
  asio::ip::make_address(host, ec);
  if (!ec) {
    X509_VERIFY_PARAM_set1_ip_asc(SSL_get0_param(ssl), host.c_str());
  } else {
    SSL_set_hostflags(ssl, X509_CHECK_FLAG_NO_PARTIAL_WILDCARDS);
    SSL_set1_host(ssl, host.c_str());
    SSL_set_tlsext_host_name(ssl, host.c_str());
  }
  return handshake(s, ctx, ssl::stream_base::client, std::move(v), timeout);
}

bool is_tls_close(const boost::system::error_code& ec) {
  return ec == asio::error::eof || ec == asio::error::connection_reset || ec == asio::error::broken_pipe ||
         ec == ssl::error::stream_truncated;
}

std::string describe_tls_error(const boost::system::error_code& ec) {
  if (is_tls_close(ec)) return "closed: the peer closed the connection";
  if (ec == asio::error::operation_aborted) return "closed: operation cancelled";
  if (ec.category() == asio::error::get_ssl_category()) {
    const unsigned long e = static_cast<unsigned long>(ec.value());
    const char* why = ERR_reason_error_string(e);
    const std::string reason = why ? why : ec.message();
    // Alerts the peer sent: its verdict on our certificate or our TLS (SSL_R_*ALERT* reasons).
    if (reason.find("alert") != std::string::npos) return "refused by the peer: " + reason;
    if (ERR_GET_REASON(e) == SSL_R_DECRYPTION_FAILED_OR_BAD_RECORD_MAC)
      return "tampered: a TLS record failed its integrity check (" + reason + ")";
    return "TLS error: " + reason;
  }
  return ec.message();
}

}  // namespace fovea::net
