#include "fovea/common/protocol/auth.hpp"

#include <openssl/crypto.h>
#include <openssl/hmac.h>
#include <openssl/rand.h>
#include <sys/stat.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "fovea/common/bytes.hpp"
#include "fovea/common/error.hpp"

namespace fovea::protocol {

Key load_key_file(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw_input_error(path, "auth key file not found");
  if (st.st_mode & (S_IRWXG | S_IRWXO))
    throw_input_error(path, "auth key file is accessible by group or others (chmod 600 it)");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_input_error(path, "cannot read auth key file");
  std::stringstream ss;
  ss << in.rdbuf();
  std::string key = ss.str();
  while (!key.empty() && (key.back() == '\n' || key.back() == '\r')) key.pop_back();
  if (key.size() < 16) throw_input_error(path, "auth key must be at least 16 bytes");
  return Key{key};
}

Nonce random_nonce() {
  Nonce n{};
  if (RAND_bytes(n.data(), static_cast<int>(n.size())) != 1) throw std::runtime_error("RAND_bytes failed");
  return n;
}

Mac random_secret() {
  Mac s{};
  if (RAND_bytes(s.data(), static_cast<int>(s.size())) != 1) throw std::runtime_error("RAND_bytes failed");
  return s;
}

std::uint64_t random_session_id() {
  for (;;) {
    std::uint8_t b[8];
    if (RAND_bytes(b, sizeof b) != 1) throw std::runtime_error("RAND_bytes failed");
    const std::uint64_t id = bytes::ByteReader(b).u64();
    if (id) return id;
  }
}

namespace {
Mac hmac(const Key& key, const std::string& label, const std::uint8_t* data, std::size_t n, const std::string& tail) {
  std::string msg = label;
  msg.append(reinterpret_cast<const char*>(data), n);
  msg += tail;
  Mac out{};
  unsigned int len = 0;
  if (!HMAC(EVP_sha256(), key.bytes.data(), static_cast<int>(key.bytes.size()),
            reinterpret_cast<const unsigned char*>(msg.data()), msg.size(), out.data(), &len) ||
      len != out.size())
    throw std::runtime_error("HMAC-SHA256 failed");
  return out;
}
}  // namespace

Mac auth_mac(const Key& key, const Nonce& nonce, const std::string& client_name) {
  return hmac(key, "fovea-auth-v1", nonce.data(), nonce.size(), client_name);
}

Mac stream_token(const Key& key, const Nonce& session_nonce, const Mac& stream_secret, std::uint64_t session_id,
                 std::uint8_t region_index) {
  // nonce | secret | session id (u64, little-endian) | region index
  std::vector<std::uint8_t> buf;
  buf.reserve(32 + 32 + 9);
  bytes::ByteWriter w(buf);
  w.bytes(session_nonce);
  w.bytes(stream_secret);
  w.u64(session_id);
  w.u8(region_index);
  const Key k = key.enabled() ? key : Key{std::string(stream_secret.begin(), stream_secret.end())};
  return hmac(k, "fovea-stream-v2", buf.data(), buf.size(), "");
}

bool equal(const Mac& a, const Mac& b) { return CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0; }

}  // namespace fovea::protocol
