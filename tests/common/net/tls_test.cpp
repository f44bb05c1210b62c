// TLS 1.3 with mutual authentication (common/net/tls): real OpenSSL, real certificates from
// scripts/make_certs.sh, real loopback sockets, and a client we did not write (openssl s_client).
// Ports 22100-22139.
#include "fovea/common/net/tls.hpp"

#include <gtest/gtest.h>
#include <netinet/tcp.h>
#include <sys/ioctl.h>
#include <linux/sockios.h>

#include <boost/asio/co_spawn.hpp>
#include <boost/asio/connect.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/redirect_error.hpp>
#include <boost/asio/use_awaitable.hpp>
#include <boost/asio/write.hpp>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <mutex>
#include <thread>

#include "fovea/common/error.hpp"
#include "fovea/common/protocol/socket_counters.hpp"
#include "tcp_relay.hpp"
#include "tls_fixture.hpp"

namespace fovea::net {
namespace {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;
using test::TestCerts;

constexpr const char* kGreeting = "fovea-tls-ok\n";

/// A tiny TLS acceptor on 127.0.0.1:`port` made with the module: each connection goes through
/// tls_accept; the outcome is recorded; an authenticated peer gets kGreeting, then its bytes echoed.
class TinyTlsServer {
 public:
  TinyTlsServer(std::uint16_t port, std::shared_ptr<const TlsContext> ctx, std::chrono::milliseconds timeout = 2000ms)
      : ctx_(std::move(ctx)), timeout_(timeout), acceptor_(ioc_, tcp::endpoint(asio::ip::make_address("127.0.0.1"), port)) {
    asio::co_spawn(ioc_, accept_loop(), asio::detached);
    thread_ = std::thread([this] { ioc_.run(); });
  }
  ~TinyTlsServer() {
    ioc_.stop();
    thread_.join();
  }
  /// The first `n` handshake outcomes (waits up to 10 s for them).
  std::vector<TlsHandshake> results(std::size_t n) {
    std::unique_lock lk(mutex_);
    cv_.wait_for(lk, 10s, [&] { return results_.size() >= n; });
    return results_;
  }

 private:
  asio::awaitable<void> accept_loop() {
    for (;;) {
      tcp::socket s = co_await acceptor_.async_accept(asio::use_awaitable);
      asio::co_spawn(ioc_, serve(std::move(s)), asio::detached);
    }
  }
  asio::awaitable<void> serve(tcp::socket raw) {
    TlsSocket s(std::move(raw), ctx_->native());
    const TlsHandshake h = co_await tls_accept(s, *ctx_, timeout_);
    {
      std::lock_guard lk(mutex_);
      results_.push_back(h);
    }
    cv_.notify_all();
    if (!h.ok()) co_return;
    boost::system::error_code ec;
    co_await asio::async_write(s, asio::buffer(std::string(kGreeting)), asio::redirect_error(asio::use_awaitable, ec));
    std::array<char, 4096> buf{};
    while (!ec) {
      const std::size_t n = co_await s.async_read_some(asio::buffer(buf), asio::redirect_error(asio::use_awaitable, ec));
      if (!ec) co_await asio::async_write(s, asio::buffer(buf.data(), n), asio::redirect_error(asio::use_awaitable, ec));
    }
  }

  std::shared_ptr<const TlsContext> ctx_;
  std::chrono::milliseconds timeout_;
  asio::io_context ioc_;
  tcp::acceptor acceptor_;
  std::thread thread_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<TlsHandshake> results_;
};

/// Our client: connects, handshakes as `host`, then reads the greeting. `read` is the greeting or
/// describe_tls_error of the read.
struct ClientOutcome {
  TlsHandshake handshake;
  std::string read;
};
ClientOutcome connect_as(const TlsConfig& cfg, std::uint16_t port, const std::string& host) {
  asio::io_context ioc;
  const auto ctx = TlsContext::make(cfg, TlsSide::client);
  ClientOutcome out;
  asio::co_spawn(
      ioc,
      [&]() -> asio::awaitable<void> {
        TlsSocket s(ioc, ctx->native());
        co_await s.lowest_layer().async_connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port), asio::use_awaitable);
        out.handshake = co_await tls_connect(s, *ctx, host, 2000ms);
        if (!out.handshake.ok()) co_return;
        std::string buf(std::strlen(kGreeting), '\0');
        boost::system::error_code ec;
        co_await asio::async_read(s, asio::buffer(buf), asio::redirect_error(asio::use_awaitable, ec));
        out.read = ec ? describe_tls_error(ec) : buf;
      },
      asio::detached);
  ioc.run_for(10s);
  return out;
}

/// openssl s_client against 127.0.0.1:`port`, TLS 1.3, trusting the site CA; `cert_args` picks the
/// client certificate. Its stdin stays open 1 s, so it reads what the server sends (or its alert).
test::CommandResult s_client(std::uint16_t port, const std::string& cert_args, const std::string& extra = "-tls1_3") {
  const auto& c = TestCerts::get();
  return test::run_command("sleep 1 | openssl s_client -connect 127.0.0.1:" + std::to_string(port) + " " + extra +
                           " -CAfile " + (c.site / "ca.pem").string() + " -verify_return_error " + cert_args);
}
std::string cert_args(const std::filesystem::path& dir, const std::string& name) {
  return "-cert " + (dir / (name + ".pem")).string() + " -key " + (dir / (name + ".key")).string();
}

bool starts_with(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

TEST(TlsConfig, IsCheckedBeforeAnySocket) {
  const auto& c = TestCerts::get();
  // Off: nothing to check, but a lone server-side key is a mistake.
  EXPECT_NO_THROW(validate_tls_config({}, TlsSide::server));
  EXPECT_THROW(validate_tls_config(TlsConfig{"", "", "", {"operator"}, ""}, TlsSide::server), InputError);

  auto message = [](const TlsConfig& cfg, TlsSide side) {
    try {
      TlsContext::make(cfg, side);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  TlsConfig partial = c.server();
  partial.key_file.clear();
  EXPECT_TRUE(starts_with(message(partial, TlsSide::server), "tls.key_file: required")) << message(partial, TlsSide::server);

  TlsConfig missing = c.server();
  missing.ca_file = "/nonexistent/ca.pem";
  EXPECT_EQ(message(missing, TlsSide::server), "/nonexistent/ca.pem: TLS CA file (tls.ca_file) not found");

  TlsConfig empty_list = c.server({});
  EXPECT_TRUE(starts_with(message(empty_list, TlsSide::server), "tls.allowed_operators: empty"));

  TlsConfig wrong_side = c.client(c.site);
  wrong_side.allowed_operators = {"x"};
  EXPECT_EQ(message(wrong_side, TlsSide::client), "tls.allowed_operators: is a server key");

  // A key readable by others is refused, naming the file (as the auth key file is).
  const auto loose = std::filesystem::temp_directory_path() / ("fovea_tls_loose_" + std::to_string(::getpid()) + ".key");
  std::filesystem::copy_file(c.site / "server.key", loose, std::filesystem::copy_options::overwrite_existing);
  std::filesystem::permissions(loose, std::filesystem::perms::owner_read | std::filesystem::perms::owner_write |
                                          std::filesystem::perms::group_read | std::filesystem::perms::others_read);
  TlsConfig loose_key = c.server();
  loose_key.key_file = loose.string();
  EXPECT_EQ(message(loose_key, TlsSide::server),
            loose.string() + ": TLS key file (tls.key_file) is accessible by group or others (chmod 600 it)");
  std::filesystem::remove(loose);

  // Files that are there but wrong: not PEM, a key of another certificate, an expired certificate.
  TlsConfig not_pem = c.server();
  not_pem.cert_file = c.site / "ca.key";  // a key, not a certificate
  EXPECT_TRUE(starts_with(message(not_pem, TlsSide::server), "tls.cert_file: " + not_pem.cert_file + ": not a PEM certificate"));
  TlsConfig other_key = c.server();
  other_key.key_file = (c.site / "operator.key").string();
  EXPECT_EQ(message(other_key, TlsSide::server),
            "tls.key_file: " + other_key.key_file + ": does not match the certificate " + other_key.cert_file);
  TlsConfig expired = c.client(c.site, "expired");
  EXPECT_TRUE(starts_with(message(expired, TlsSide::client), "tls.cert_file: " + expired.cert_file + ": certificate expired on"));

  // And the good ones load, and say what they are.
  const auto server = TlsContext::make(c.server({"operator", "alice"}), TlsSide::server);
  EXPECT_NE(server->describe().find("CN '127.0.0.1', SAN 127.0.0.1"), std::string::npos) << server->describe();
  EXPECT_NE(server->describe().find("operators allowed: 'operator', 'alice'"), std::string::npos) << server->describe();
}

TEST(TlsConfig, AllowListMatchesCnOrDnsSan) {
  EXPECT_TRUE(is_allowed({"operator"}, "operator", {}));
  EXPECT_TRUE(is_allowed({"op.lab"}, "Jane", {"x", "op.lab"}));
  EXPECT_TRUE(is_allowed({"*"}, "anyone", {}));
  EXPECT_FALSE(is_allowed({"operator"}, "Operator", {"operator2"}));
  EXPECT_FALSE(is_allowed({}, "operator", {"operator"}));
}

TEST(Tls, OpensslClientWithTheOperatorCertificateCompletesTheHandshake) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22100, TlsContext::make(c.server(), TlsSide::server));
  const auto r = s_client(22100, cert_args(c.site, "operator"));
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("Verify return code: 0 (ok)"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("TLSv1.3"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(kGreeting), std::string::npos) << r.output;  // data flows after it
  const auto results = server.results(1);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_TRUE(results[0].ok()) << results[0].error;
  EXPECT_EQ(results[0].peer_name, "operator");
  EXPECT_EQ(results[0].cipher, "TLS_AES_128_GCM_SHA256");  // the server's preference
}

TEST(Tls, RefusalsSayWhy) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22101, TlsContext::make(c.server(), TlsSide::server));
  struct Case {
    std::string args, reason;
  } cases[] = {
      {"", "no certificate"},
      {cert_args(c.other, "operator"), "untrusted"},  // same names, another CA
      {cert_args(c.site, "expired"), "expired"},
      {cert_args(c.site, "mallory"), "not allowed: certificate CN 'mallory', SAN 'mallory' is not in tls.allowed_operators"},
      {cert_args(c.site, "server"), "untrusted"},  // the server's own certificate is not for clients
      {cert_args(c.site, "operator") + " -no_tls1_3", "TLS version"},
  };
  for (std::size_t i = 0; i < std::size(cases); ++i) {
    const auto r = s_client(22101, cases[i].args, i + 1 == std::size(cases) ? "" : "-tls1_3");
    EXPECT_NE(r.rc, 0) << "case " << i << ": s_client succeeded\n" << r.output;
    EXPECT_EQ(r.output.find(kGreeting), std::string::npos) << "case " << i << ": data reached a refused peer\n" << r.output;
    if (i + 1 < std::size(cases)) {  // s_client sees the server's alert when it reads
      EXPECT_NE(r.output.find("alert"), std::string::npos) << "case " << i << "\n" << r.output;
    }
    const auto results = server.results(i + 1);
    ASSERT_EQ(results.size(), i + 1);
    EXPECT_TRUE(starts_with(results[i].error, cases[i].reason)) << "case " << i << ": " << results[i].error;
  }
}

TEST(Tls, OurClientVerifiesTheServerAndLearnsOfItsRefusal) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22102, TlsContext::make(c.server(), TlsSide::server));

  const auto good = connect_as(c.client(c.site), 22102, "127.0.0.1");
  EXPECT_TRUE(good.handshake.ok()) << good.handshake.error;
  EXPECT_EQ(good.handshake.peer_name, "127.0.0.1");
  EXPECT_EQ(good.read, kGreeting);

  // The server's certificate is for 127.0.0.1, not for this name.
  const auto wrong_name = connect_as(c.client(c.site), 22102, "robot.example");
  EXPECT_TRUE(starts_with(wrong_name.handshake.error, "wrong name: certificate CN '127.0.0.1', SAN 127.0.0.1 is not for 'robot.example'"))
      << wrong_name.handshake.error;
  const auto wrong_ip = connect_as(c.client(c.site), 22102, "127.0.0.2");
  EXPECT_TRUE(starts_with(wrong_ip.handshake.error, "wrong name")) << wrong_ip.handshake.error;

  // An operator that trusts another CA does not trust this server.
  TlsConfig other_ca = c.client(c.other);
  other_ca.ca_file = (c.other / "ca.pem").string();
  const auto untrusted = connect_as(other_ca, 22102, "127.0.0.1");
  EXPECT_TRUE(starts_with(untrusted.handshake.error, "untrusted")) << untrusted.handshake.error;

  // TLS 1.3: the client finishes its handshake before the server has checked its certificate; the
  // refusal comes as an alert on the first read, and no data before it.
  const auto refused = connect_as(c.client(c.site, "mallory"), 22102, "127.0.0.1");
  EXPECT_TRUE(refused.handshake.ok()) << refused.handshake.error;
  EXPECT_TRUE(starts_with(refused.read, "refused by the peer")) << refused.read;

  const auto results = server.results(3);  // good, mallory (the others never got to the server's checks)
  std::size_t allowed = 0, refused_by_server = 0;
  for (const auto& r : results) (r.ok() ? allowed : refused_by_server) += 1;
  EXPECT_GE(allowed, 1u);
  EXPECT_GE(refused_by_server, 1u);
}

TEST(Tls, PlaintextPeersAreRefusedBothWays) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22103, TlsContext::make(c.server(), TlsSide::server));
  {
    // A plaintext client's first bytes are not a TLS record.
    asio::io_context ioc;
    tcp::socket s(ioc);
    s.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), 22103));
    const std::string hello = "FOVE\x01 plaintext hello from an operator";
    asio::write(s, asio::buffer(hello));
    std::array<char, 256> buf{};
    boost::system::error_code ec;
    const std::size_t n = s.read_some(asio::buffer(buf), ec);  // an alert or EOF, never the greeting
    EXPECT_EQ(std::string(buf.data(), n).find("fovea"), std::string::npos);
  }
  const auto results = server.results(1);
  ASSERT_EQ(results.size(), 1u);
  EXPECT_TRUE(starts_with(results[0].error, "not TLS")) << results[0].error;

  // A TLS client against a plaintext server that answers with its own bytes.
  asio::io_context ioc;
  tcp::acceptor plain(ioc, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 22104));
  std::thread t([&] {
    tcp::socket s(ioc);
    plain.accept(s);
    std::array<char, 512> buf{};
    boost::system::error_code ec;
    s.read_some(asio::buffer(buf), ec);
    asio::write(s, asio::buffer(std::string("FOVE\x01 error: bad first message\n")), ec);
    s.read_some(asio::buffer(buf), ec);
  });
  const auto out = connect_as(c.client(c.site), 22104, "127.0.0.1");
  t.join();
  EXPECT_TRUE(starts_with(out.handshake.error, "not TLS")) << out.handshake.error;
}

TEST(Tls, ASilentPeerTimesOut) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22105, TlsContext::make(c.server(), TlsSide::server), 300ms);
  asio::io_context ioc;
  tcp::socket s(ioc);
  s.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), 22105));
  const auto t0 = std::chrono::steady_clock::now();
  const auto results = server.results(1);
  const auto waited = std::chrono::steady_clock::now() - t0;
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].error, "timed out: no TLS handshake within 300 ms");
  EXPECT_LT(waited, 5s);
}

/// An on-path observer (a relay recording every byte) sees none of the plaintext; an on-path
/// attacker who flips one byte of a record ends the connection (the record fails its integrity
/// check) instead of changing what the peer reads.
TEST(Tls, TheWireCarriesNoPlaintextAndATamperedRecordEndsTheConnection) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22110, TlsContext::make(c.server(), TlsSide::server));
  const auto lo = asio::ip::make_address("127.0.0.1");
  test::TcpRelay relay({{tcp::endpoint(lo, 22111), tcp::endpoint(lo, 22110)}});
  const auto ctx = TlsContext::make(c.client(c.site), TlsSide::client);
  const std::string secret = "gaze 0.25 -0.5 1.0 joint command 7";
  std::string greeting, echo, after_flip;
  asio::io_context ioc;
  asio::co_spawn(
      ioc,
      [&]() -> asio::awaitable<void> {
        TlsSocket s(ioc, ctx->native());
        co_await s.lowest_layer().async_connect(tcp::endpoint(lo, 22111), asio::use_awaitable);
        const auto h = co_await tls_connect(s, *ctx, "127.0.0.1", 2000ms);
        if (!h.ok()) co_return;
        boost::system::error_code ec;
        greeting.resize(std::strlen(kGreeting));
        co_await asio::async_read(s, asio::buffer(greeting), asio::redirect_error(asio::use_awaitable, ec));
        co_await asio::async_write(s, asio::buffer(secret), asio::redirect_error(asio::use_awaitable, ec));
        echo.resize(secret.size());
        co_await asio::async_read(s, asio::buffer(echo), asio::redirect_error(asio::use_awaitable, ec));
        // The next record from the server gets one bit flipped inside its ciphertext (past the 5-byte header).
        relay.flip({0, 0, true, 10});
        co_await asio::async_write(s, asio::buffer(secret), asio::redirect_error(asio::use_awaitable, ec));
        std::string again(secret.size(), '\0');
        co_await asio::async_read(s, asio::buffer(again), asio::redirect_error(asio::use_awaitable, ec));
        after_flip = ec ? describe_tls_error(ec) : "read: " + again;
      },
      asio::detached);
  ioc.run_for(10s);
  EXPECT_EQ(greeting, kGreeting);
  EXPECT_EQ(echo, secret);
  EXPECT_TRUE(relay.flipped());
  EXPECT_TRUE(starts_with(after_flip, "tampered")) << after_flip;
  const std::string wire = relay.recording();
  EXPECT_GT(wire.size(), 2 * secret.size());
  EXPECT_EQ(wire.find(secret), std::string::npos);
  EXPECT_EQ(wire.find("fovea-tls-ok"), std::string::npos);
  EXPECT_EQ(wire.find("joint command"), std::string::npos);
}

/// An on-path attacker who replays a recorded record (a command the peer already acted on) ends the
/// connection: TLS numbers its records, so the copy fails its integrity check and is never read.
TEST(Tls, AReplayedRecordIsNeverReadAgain) {
  const auto& c = TestCerts::get();
  TinyTlsServer server(22112, TlsContext::make(c.server(), TlsSide::server));
  const auto lo = asio::ip::make_address("127.0.0.1");
  test::TcpRelay relay({{tcp::endpoint(lo, 22113), tcp::endpoint(lo, 22112)}});
  const auto ctx = TlsContext::make(c.client(c.site), TlsSide::client);
  const std::string command = "move joint 1 by +0.2 rad";
  std::string echo, after_replay;
  std::size_t record_bytes = 0;
  asio::io_context ioc;
  asio::co_spawn(
      ioc,
      [&]() -> asio::awaitable<void> {
        TlsSocket s(ioc, ctx->native());
        co_await s.lowest_layer().async_connect(tcp::endpoint(lo, 22113), asio::use_awaitable);
        if (!(co_await tls_connect(s, *ctx, "127.0.0.1", 2000ms)).ok()) co_return;
        boost::system::error_code ec;
        std::string greeting(std::strlen(kGreeting), '\0');
        co_await asio::async_read(s, asio::buffer(greeting), asio::redirect_error(asio::use_awaitable, ec));
        const std::size_t mark = relay.recorded(0, 0, false).size();
        co_await asio::async_write(s, asio::buffer(command), asio::redirect_error(asio::use_awaitable, ec));
        echo.resize(command.size());
        co_await asio::async_read(s, asio::buffer(echo), asio::redirect_error(asio::use_awaitable, ec));
        const std::string record = relay.recorded(0, 0, false, mark);  // the command's record, as sent
        record_bytes = record.size();
        relay.inject(0, 0, false, record);
        std::string again(command.size(), '\0');
        co_await asio::async_read(s, asio::buffer(again), asio::redirect_error(asio::use_awaitable, ec));
        after_replay = ec ? describe_tls_error(ec) : "read: " + again;
      },
      asio::detached);
  ioc.run_for(10s);
  EXPECT_EQ(echo, command);
  EXPECT_EQ(record_bytes, command.size() + 22) << "one TLS 1.3 record: 5 header + data + 1 type + 16 tag";
  EXPECT_TRUE(starts_with(after_replay, "refused by the peer") || starts_with(after_replay, "closed")) << after_replay;
  EXPECT_EQ(after_replay.find(command), std::string::npos) << "the replayed command was read and echoed";
}

/// TCP_NODELAY, SO_SNDBUF and TCP_NOTSENT_LOWAT set on lowest_layer() hold under TLS, and a large
/// write to a peer that does not read stays pending with the bytes in the kernel bounded by the
/// socket buffers plus one TLS record: TLS adds no write queue of its own, so the one-write-in-
/// flight rule and a latest-wins slot above it behave as on a plain socket.
TEST(Tls, SocketOptionsAndBackpressureHoldUnderTls) {
  const auto& c = TestCerts::get();
  const auto server_ctx = TlsContext::make(c.server(), TlsSide::server);
  const auto client_ctx = TlsContext::make(c.client(c.site), TlsSide::client);
  asio::io_context ioc;
  tcp::acceptor acceptor(ioc, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 22106));
  TlsSocket srv(ioc, server_ctx->native()), cli(ioc, client_ctx->native());
  cli.lowest_layer().open(tcp::v4());
  cli.lowest_layer().set_option(asio::socket_base::receive_buffer_size(64 * 1024));  // a small window
  cli.lowest_layer().connect(acceptor.local_endpoint());
  acceptor.accept(srv.lowest_layer());

  auto& sock = srv.lowest_layer();
  sock.set_option(tcp::no_delay(true));
  sock.set_option(asio::socket_base::send_buffer_size(64 * 1024));
  const int lowat = 16 * 1024;
  ASSERT_EQ(::setsockopt(sock.native_handle(), IPPROTO_TCP, TCP_NOTSENT_LOWAT, &lowat, sizeof lowat), 0);

  TlsHandshake hs, hc;
  asio::co_spawn(ioc, [&]() -> asio::awaitable<void> { hs = co_await tls_accept(srv, *server_ctx, 2000ms); }, asio::detached);
  asio::co_spawn(ioc, [&]() -> asio::awaitable<void> { hc = co_await tls_connect(cli, *client_ctx, "127.0.0.1", 2000ms); },
                 asio::detached);
  ioc.run_for(5s);
  ioc.restart();
  ASSERT_TRUE(hs.ok() && hc.ok()) << hs.error << " / " << hc.error;

  tcp::no_delay nd;
  sock.get_option(nd);
  EXPECT_TRUE(nd.value());
  int got = 0;
  socklen_t len = sizeof got;
  ASSERT_EQ(::getsockopt(sock.native_handle(), IPPROTO_TCP, TCP_NOTSENT_LOWAT, &got, &len), 0);
  EXPECT_EQ(got, lowat);

  // 8 MB to a client that does not read.
  std::vector<std::uint8_t> payload(8u << 20);
  for (std::size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<std::uint8_t>(i * 2654435761u >> 24);
  bool done = false;
  std::size_t written = 0;
  asio::async_write(srv, asio::buffer(payload), [&](boost::system::error_code ec, std::size_t n) {
    EXPECT_FALSE(ec) << ec.message();
    done = true;
    written = n;
  });
  ioc.run_for(500ms);
  EXPECT_FALSE(done) << "the write completed although the peer reads nothing";
  int unsent = 0, queued = 0;
  ASSERT_EQ(::ioctl(sock.native_handle(), SIOCOUTQNSD, &unsent), 0);
  ASSERT_EQ(::ioctl(sock.native_handle(), SIOCOUTQ, &queued), 0);
  const auto info = protocol::tcp_counters(sock.native_handle());
  // Handed to the kernel so far: acknowledged (in the client's receive buffer) + still queued.
  const std::uint64_t in_kernel = info.bytes_acked + static_cast<std::uint64_t>(queued);
  RecordProperty("kernel_bytes_while_blocked", std::to_string(in_kernel));
  EXPECT_LT(in_kernel, 2u << 20) << "bytes went somewhere unbounded";
  EXPECT_LE(unsent, lowat + 17 * 1024 + 4096) << "more than NOTSENT_LOWAT + one TLS record waits unsent";

  // The client reads: the write completes and every byte arrives intact.
  std::vector<std::uint8_t> received(payload.size());
  bool read_done = false;
  asio::async_read(cli, asio::buffer(received), [&](boost::system::error_code ec, std::size_t) {
    EXPECT_FALSE(ec) << ec.message();
    read_done = true;
  });
  ioc.run_for(10s);
  EXPECT_TRUE(done && read_done);
  EXPECT_EQ(written, payload.size());
  EXPECT_TRUE(received == payload);
}

}  // namespace
}  // namespace fovea::net
