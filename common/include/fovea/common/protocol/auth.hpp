#pragma once
// Pre-shared-key authentication: HMAC-SHA256 challenge-response on the control session and a
// per-stream token binding each region socket to its session. OpenSSL stays inside auth.cpp.
#include <optional>
#include <string>

#include "fovea/common/protocol/messages.hpp"

namespace fovea::protocol {

/// The shared secret. An empty key means authentication is off.
struct Key {
  std::string bytes;
  bool enabled() const { return !bytes.empty(); }
};

/// Reads a key file (the whole file, trailing newline stripped; at least 16 bytes). Throws
/// InputError naming the file when it is missing, unreadable, too short or readable by others.
Key load_key_file(const std::string& path);

Nonce random_nonce();
/// 256 random bits from OpenSSL's CSPRNG (throws std::runtime_error if it fails).
Mac random_secret();
/// A random 64-bit session id (never 0).
std::uint64_t random_session_id();
/// HMAC-SHA256(key, "fovea-auth-v1" | nonce | client_name).
Mac auth_mac(const Key& key, const Nonce& nonce, const std::string& client_name);
/// The token a region stream presents in its StreamHello:
/// HMAC-SHA256(K, "fovea-stream-v2" | nonce | secret | session_id | region_index), where K is the
/// pre-shared key with authentication on (so the secret seen on the control session is not enough,
/// and the token is bound to this session's challenge nonce) and the session's stream secret
/// without (nonce then all zeros). The secret is random per session and sent only in the Welcome.
Mac stream_token(const Key& key, const Nonce& session_nonce, const Mac& stream_secret, std::uint64_t session_id,
                 std::uint8_t region_index);
/// Constant-time comparison.
bool equal(const Mac& a, const Mac& b);

}  // namespace fovea::protocol
