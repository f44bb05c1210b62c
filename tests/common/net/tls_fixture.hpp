#pragma once
// What the TLS tests share: certificates made by scripts/make_certs.sh and the openssl command
// (a site CA with server, operator, a second operator "mallory", an expired operator certificate;
// another CA with its own operator), made once per test process in a temporary directory, and a
// way to run a command and keep its output.
#include <gtest/gtest.h>

#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <string>

#include "fovea/common/net/tls_config.hpp"
#include "fovea_test_data.hpp"

namespace fovea::test {

struct CommandResult {
  int rc = -1;
  std::string output;  // stdout and stderr
};

/// Runs `cmd` with /bin/sh, stdout and stderr captured together.
inline CommandResult run_command(const std::string& cmd) {
  CommandResult r;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  std::size_t n = 0;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) r.output.append(buf.data(), n);
  const int status = ::pclose(p);
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

/// The test certificates (see the top of this file), under a per-process temporary directory.
struct TestCerts {
  std::filesystem::path site, other;  // site/{ca,server,operator,mallory,expired}.*, other/{ca,operator}.*

  static const TestCerts& get() {
    static const TestCerts certs = make();
    return certs;
  }

  /// The server's configuration: site CA, server certificate, `allowed` operators.
  net::TlsConfig server(std::vector<std::string> allowed = {"operator"}) const {
    net::TlsConfig c{(site / "ca.pem").string(), (site / "server.pem").string(), (site / "server.key").string(),
                     std::move(allowed), ""};
    return c;
  }
  /// An operator's configuration: `dir`'s CA, `name`.pem / `name`.key.
  net::TlsConfig client(const std::filesystem::path& dir, const std::string& name = "operator") const {
    return net::TlsConfig{(site / "ca.pem").string(), (dir / (name + ".pem")).string(),
                          (dir / (name + ".key")).string(), {}, ""};
  }

 private:
  static TestCerts make() {
    TestCerts c;
    const auto root = std::filesystem::temp_directory_path() / ("fovea_tls_" + std::to_string(::getpid()));
    std::filesystem::remove_all(root);
    c.site = root / "site";
    c.other = root / "other";
    const std::string script = source_dir() + "/scripts/make_certs.sh";
    auto must = [](const std::string& cmd) {
      const auto r = run_command(cmd);
      if (r.rc != 0) throw std::runtime_error("test certificates: '" + cmd + "' failed: " + r.output);
    };
    must(script + " " + c.site.string() + " 127.0.0.1");
    must(script + " --operator mallory " + c.site.string());
    must(script + " " + c.other.string() + " 127.0.0.1");
    // An operator certificate of the site CA that expired yesterday.
    const std::string s = c.site.string();
    must("cd " + s + " && openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out expired.key" +
         " && chmod 600 expired.key && openssl req -new -key expired.key -subj /CN=operator -out expired.csr" +
         " && printf 'extendedKeyUsage=clientAuth\\nsubjectAltName=DNS:operator\\n' > expired.ext" +
         " && openssl x509 -req -in expired.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days -1" +
         " -extfile expired.ext -out expired.pem");
    return c;
  }
};

}  // namespace fovea::test
