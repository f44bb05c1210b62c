// UDP gaze input. One datagram = one sample, 96 bytes, little-endian:
//   0  4  magic "FVGZ"
//   4  4  version u32 = 1
//   8  8  sender time ns i64 (informational)
//  16 24  head position cm, f64 x3 (Unreal frame U)
//  40 32  head orientation quaternion x y z w, f64 x4
//  72 24  gaze direction, f64 x3 (U, need not be unit, must not be zero)
// The newest valid datagram wins; malformed ones are counted and dropped.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio.hpp>
#include <cmath>
#include <cstring>
#include <mutex>
#include <thread>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/common/bytes.hpp"
#include "../silence_watch.hpp"

namespace fovea::client {

namespace {

namespace asio = boost::asio;
using udp = asio::ip::udp;

constexpr std::size_t kDatagramSize = 96;

class UdpGaze final : public GazeSource {
 public:
  UdpGaze(unsigned short port, bool bind_any)
      : socket_(ioc_, udp::endpoint(bind_any ? asio::ip::address(asio::ip::address_v4::any())
                                              : asio::ip::address(asio::ip::address_v4::loopback()),
                                    port)),
        port_(port),
        silence_("gaze udp:" + std::to_string(port) + " (is the eye tracker sending FVGZ datagrams there?)") {
    receive();
    thread_ = std::thread([this] { ioc_.run(); });
  }
  ~UdpGaze() override {
    ioc_.stop();
    thread_.join();
  }

  std::optional<Gaze> at(double) override {
    std::lock_guard lk(mutex_);
    silence_.poll();
    return latest_;
  }
  double rate_hz() const override { return 120.0; }
  std::string describe() const override {
    return "udp(127.0.0.1:" + std::to_string(port_) + ", " + std::to_string(bad_.load()) + " malformed)";
  }

 private:
  void receive() {
    socket_.async_receive_from(asio::buffer(buf_), sender_, [this](boost::system::error_code ec, std::size_t n) {
      if (ec == asio::error::operation_aborted) return;
      if (!ec) parse(n);
      receive();
    });
  }

  void parse(std::size_t n) {
    bytes::ByteReader r({buf_.data(), n});
    constexpr std::array<std::uint8_t, 4> kMagic{'F', 'V', 'G', 'Z'};
    if (n != kDatagramSize || r.fixed<4>() != kMagic || r.u32() != 1) {
      ++bad_;
      return;
    }
    r.i64();  // sender time, informational
    Gaze g;
    for (int i = 0; i < 3; ++i) g.head_position_cm[i] = r.f64();
    double xyzw[4];
    for (double& v : xyzw) v = r.f64();
    g.head_orientation = Eigen::Quaterniond(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    for (int i = 0; i < 3; ++i) g.direction[i] = r.f64();
    if (!g.head_position_cm.allFinite() || !g.head_orientation.coeffs().allFinite() || !g.direction.allFinite() ||
        g.direction.norm() < 1e-12 || g.head_orientation.norm() < 1e-9) {
      ++bad_;
      return;
    }
    g.direction.normalize();
    g.head_orientation.normalize();
    std::lock_guard lk(mutex_);
    latest_ = g;
    silence_.sample();
  }

  asio::io_context ioc_;
  udp::socket socket_;
  udp::endpoint sender_;
  std::array<std::uint8_t, 512> buf_{};
  unsigned short port_;
  std::mutex mutex_;
  SilenceWatch silence_;  // under mutex_
  std::optional<Gaze> latest_;
  std::atomic<std::uint64_t> bad_{0};
  std::thread thread_;
};

}  // namespace

std::unique_ptr<GazeSource> make_udp_gaze(unsigned short port, bool bind_any) { return std::make_unique<UdpGaze>(port, bind_any); }

}  // namespace fovea::client
