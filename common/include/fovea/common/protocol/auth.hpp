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
/// HMAC-SHA256(key, "fovea-auth-v1" | nonce | client_name).
Mac auth_mac(const Key& key, const Nonce& nonce, const std::string& client_name);
/// HMAC-SHA256(key, "fovea-stream-v1" | session_id | region_index); zeros without a key.
Mac stream_token(const Key& key, std::uint64_t session_id, std::uint8_t region_index);
/// Constant-time comparison.
bool equal(const Mac& a, const Mac& b);

}  // namespace fovea::protocol
