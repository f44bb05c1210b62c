// What TLS costs a region stream: 1 MB chunks (a 24-byte prefix + payload, as a region chunk is
// written) over loopback with the region sockets' options (TCP_NODELAY, SO_SNDBUF 1 MiB,
// TCP_NOTSENT_LOWAT 128 KiB), one write in flight, plain TCP vs TLS 1.3 with each cipher suite.
// Sender and receiver run on their own threads; their CPU time is measured per thread
// (CLOCK_THREAD_CPUTIME_ID). Modes are interleaved round by round (a shared machine's noise hits
// all of them alike); the medians are printed. Then the time of one mutual handshake (an operator's
// connection makes 1 + one per region of them).
//   bench_tls [--rounds R] [--chunks N] [--chunk-bytes B]   (certificates made with make_certs.sh in a temp dir)
#include <netinet/tcp.h>
#include <openssl/ssl.h>
#include <unistd.h>

#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/co_spawn.hpp>
#include <boost/asio/detached.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "fovea/common/net/tls.hpp"
#include "fovea_test_data.hpp"

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using namespace fovea::net;
using namespace std::chrono_literals;

namespace {

double thread_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}
double wall_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void region_options(tcp::socket& s) {
  s.set_option(tcp::no_delay(true));
  s.set_option(asio::socket_base::send_buffer_size(1 << 20));
  const int lowat = 128 << 10;
  ::setsockopt(s.native_handle(), IPPROTO_TCP, TCP_NOTSENT_LOWAT, &lowat, sizeof lowat);
}

struct Result {
  double wall_ms_per_chunk, send_cpu_ns_per_byte, recv_cpu_ns_per_byte;
};

/// Sends `chunks` chunks over `out` and receives them on `in` on two threads.
template <typename Out, typename In>
Result pump(Out& out, In& in, std::size_t chunks, std::size_t chunk_bytes) {
  std::vector<std::uint8_t> prefix(24, 0x5a), payload(chunk_bytes);
  for (std::size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<std::uint8_t>(i * 2654435761u >> 24);
  double send_cpu = 0, recv_cpu = 0;
  const double t0 = wall_s();
  std::thread receiver([&] {
    const double c0 = thread_cpu_s();
    std::vector<std::uint8_t> buf(prefix.size() + payload.size());
    for (std::size_t k = 0; k < chunks; ++k) asio::read(in, asio::buffer(buf));
    recv_cpu = thread_cpu_s() - c0;
  });
  const double c0 = thread_cpu_s();
  for (std::size_t k = 0; k < chunks; ++k) {
    const std::array<asio::const_buffer, 2> bufs{asio::buffer(prefix), asio::buffer(payload)};
    asio::write(out, bufs);
  }
  send_cpu = thread_cpu_s() - c0;
  receiver.join();
  const double wall = wall_s() - t0;
  const double bytes = double(chunks) * double(chunk_bytes + prefix.size());
  return {wall * 1e3 / double(chunks), send_cpu * 1e9 / bytes, recv_cpu * 1e9 / bytes};
}

Result run_mode(const std::string& suite, const std::filesystem::path& certs, std::size_t chunks, std::size_t chunk_bytes) {
  asio::io_context ioc;
  tcp::acceptor acceptor(ioc, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0));
  tcp::socket a(ioc), b(ioc);
  b.connect(acceptor.local_endpoint());
  acceptor.accept(a);
  region_options(a);
  if (suite == "plain") return pump(a, b, chunks, chunk_bytes);

  TlsConfig sc{(certs / "ca.pem").string(), (certs / "server.pem").string(), (certs / "server.key").string(), {"operator"}, ""};
  TlsConfig cc{(certs / "ca.pem").string(), (certs / "operator.pem").string(), (certs / "operator.key").string(), {}, ""};
  const auto sctx = TlsContext::make(sc, TlsSide::server);
  const auto cctx = TlsContext::make(cc, TlsSide::client);
  SSL_CTX_set_ciphersuites(sctx->native().native_handle(), suite.c_str());
  TlsSocket s(std::move(a), sctx->native()), c(std::move(b), cctx->native());
  TlsHandshake hs, hc;
  asio::co_spawn(ioc, [&]() -> asio::awaitable<void> { hs = co_await tls_accept(s, *sctx, 5000ms); }, asio::detached);
  asio::co_spawn(ioc, [&]() -> asio::awaitable<void> { hc = co_await tls_connect(c, *cctx, "127.0.0.1", 5000ms); },
                 asio::detached);
  ioc.run();
  if (!hs.ok() || !hc.ok() || hs.cipher != suite) {
    std::fprintf(stderr, "bench_tls: handshake for %s failed: %s / %s (%s)\n", suite.c_str(), hs.error.c_str(),
                 hc.error.c_str(), hs.cipher.c_str());
    std::exit(1);
  }
  return pump(s, c, chunks, chunk_bytes);
}

/// Wall time of one mutual TLS 1.3 handshake over loopback (both sides on one thread, so it is also
/// their CPU time together), the median of `n`.
double handshake_ms(const std::filesystem::path& certs, int n) {
  TlsConfig sc{(certs / "ca.pem").string(), (certs / "server.pem").string(), (certs / "server.key").string(), {"operator"}, ""};
  TlsConfig cc{(certs / "ca.pem").string(), (certs / "operator.pem").string(), (certs / "operator.key").string(), {}, ""};
  const auto sctx = TlsContext::make(sc, TlsSide::server);
  const auto cctx = TlsContext::make(cc, TlsSide::client);
  std::vector<double> times;
  for (int i = 0; i < n; ++i) {
    asio::io_context ioc;
    tcp::acceptor acceptor(ioc, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0));
    tcp::socket a(ioc), b(ioc);
    b.connect(acceptor.local_endpoint());
    acceptor.accept(a);
    TlsSocket s(std::move(a), sctx->native()), c(std::move(b), cctx->native());
    TlsHandshake hs, hc;
    const double t0 = wall_s();
    asio::co_spawn(ioc, [&]() -> asio::awaitable<void> { hs = co_await tls_accept(s, *sctx, 5000ms); }, asio::detached);
    asio::co_spawn(ioc, [&]() -> asio::awaitable<void> { hc = co_await tls_connect(c, *cctx, "127.0.0.1", 5000ms); },
                   asio::detached);
    ioc.run();
    times.push_back((wall_s() - t0) * 1e3);
    if (!hs.ok() || !hc.ok()) std::exit(1);
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t rounds = 7, chunks = 50, chunk_bytes = 1u << 20;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    const std::size_t v = std::stoul(argv[i + 1]);
    if (k == "--rounds") rounds = v;
    else if (k == "--chunks") chunks = v;
    else if (k == "--chunk-bytes") chunk_bytes = v;
    else {
      std::fprintf(stderr, "bench_tls: unknown option %s\n", k.c_str());
      return 2;
    }
  }
  const auto dir = std::filesystem::temp_directory_path() / ("fovea_bench_tls_" + std::to_string(::getpid()));
  const std::string make = fovea::test::source_dir() + "/scripts/make_certs.sh " + dir.string() + " 127.0.0.1 > /dev/null";
  if (std::system(make.c_str()) != 0) return 1;

  const std::vector<std::string> modes{"plain", "TLS_AES_128_GCM_SHA256", "TLS_AES_256_GCM_SHA384",
                                       "TLS_CHACHA20_POLY1305_SHA256"};
  std::map<std::string, std::vector<Result>> results;
  for (std::size_t r = 0; r < rounds; ++r)
    for (const auto& m : modes) results[m].push_back(run_mode(m, dir, chunks, chunk_bytes));
  const double hs_ms = handshake_ms(dir, 50);
  std::filesystem::remove_all(dir);

  std::printf("%zu B chunks, %zu per run, %zu rounds interleaved, medians\n", chunk_bytes, chunks, rounds);
  std::printf("%-30s %14s %14s %14s\n", "mode", "wall ms/chunk", "send CPU ns/B", "recv CPU ns/B");
  for (const auto& m : modes) {
    std::vector<double> w, s, rc;
    for (const auto& x : results[m]) {
      w.push_back(x.wall_ms_per_chunk);
      s.push_back(x.send_cpu_ns_per_byte);
      rc.push_back(x.recv_cpu_ns_per_byte);
    }
    std::printf("%-30s %14.3f %14.3f %14.3f\n", m.c_str(), median(w), median(s), median(rc));
  }
  std::printf("mutual TLS 1.3 handshake (P-256 certificates, both sides on one thread): %.2f ms (median of 50)\n", hs_ms);
  return 0;
}
