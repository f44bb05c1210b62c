#include "fovea/client/teleop/udp_controller.hpp"

#include <array>
#include <bit>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/udp.hpp>
#include <chrono>
#include <cmath>
#include <cstring>
#include <mutex>

#include "../silence_watch.hpp"
#include "fovea/common/bytes.hpp"
#include "fovea/common/error.hpp"

namespace fovea::client::teleop {
namespace {

constexpr std::array<std::uint8_t, 4> kMagic{'F', 'V', 'C', 'T'};
constexpr std::uint16_t kKnownButtons = 0x3;
constexpr std::int64_t kSenderRestartNs = 1'000'000'000;

std::int64_t steady_now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

}  // namespace

std::vector<std::uint8_t> encode_controller_datagram(const ControllerDatagram& d) {
  std::vector<std::uint8_t> out;
  out.reserve(kControllerDatagramBytes);
  bytes::ByteWriter w(out);
  w.bytes(kMagic);
  w.u16(kControllerDatagramVersion);
  w.u16(static_cast<std::uint16_t>((d.sample.engage ? 1u : 0u) | (d.sample.gripper ? 2u : 0u)));
  w.u64(d.sequence);
  w.f64(d.sample.time_s);
  for (int i = 0; i < 3; ++i) w.f64(d.sample.position_U_cm[i]);
  const Eigen::Quaterniond& q = d.sample.orientation_U;
  for (double v : {q.x(), q.y(), q.z(), q.w()}) w.f64(v);
  return out;
}

ControllerDatagram decode_controller_datagram(const std::uint8_t* p, std::size_t size, const std::string& where) {
  if (size != kControllerDatagramBytes) {
    throw_input_error(where, "controller datagram of " + std::to_string(size) + " bytes, expected " +
                                 std::to_string(kControllerDatagramBytes));
  }
  bytes::ByteReader r({p, size});
  if (r.fixed<4>() != kMagic) throw_input_error(where, "bad magic (expected 'FVCT')");
  const std::uint16_t version = r.u16();
  if (version != kControllerDatagramVersion) {
    throw_input_error(where, "unsupported controller datagram version " + std::to_string(version));
  }
  const std::uint16_t buttons = r.u16();
  if (buttons & ~kKnownButtons) throw_input_error(where, "reserved button bits set");
  ControllerDatagram d;
  d.sequence = r.u64();
  d.sample.time_s = r.f64();
  for (int i = 0; i < 3; ++i) d.sample.position_U_cm[i] = r.f64();
  double xyzw[4];
  for (double& v : xyzw) v = r.f64();
  const Eigen::Quaterniond q(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
  if (!std::isfinite(d.sample.time_s) || !d.sample.position_U_cm.allFinite()) {
    throw_input_error(where, "non-finite time or position");
  }
  if (!q.coeffs().allFinite() || q.norm() < 1e-6) throw_input_error(where, "zero or non-finite quaternion");
  d.sample.orientation_U = q.normalized();
  d.sample.engage = buttons & 1u;
  d.sample.gripper = buttons & 2u;
  return d;
}

struct UdpControllerReceiver::Impl : std::enable_shared_from_this<Impl> {
  explicit Impl(boost::asio::io_context& io) : socket(io) {}
  boost::asio::ip::udp::socket socket;
  boost::asio::ip::udp::endpoint sender;
  std::array<std::uint8_t, 1500> buffer{};
  Clock clock;
  std::string where;
  mutable std::mutex mutex;
  bool closing = false;
  std::optional<ControllerSample> latest;
  std::optional<std::uint64_t> last_sequence;
  UdpReceiverStats stats;
  std::string last_error;
  std::uint16_t port = 0;
  std::optional<SilenceWatch> silence;  // set once the port is known; under mutex

  void start_receive_locked() {
    socket.async_receive_from(
        boost::asio::buffer(buffer), sender,
        [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) { self->on_receive(ec, n); });
  }

  void on_receive(const boost::system::error_code& ec, std::size_t n) {
    std::lock_guard lock(mutex);
    if (closing || ec == boost::asio::error::operation_aborted) return;
    if (!ec) accept_locked(n);
    start_receive_locked();
  }

  void accept_locked(std::size_t n) {
    const std::int64_t now = clock();
    ControllerDatagram d;
    try {
      d = decode_controller_datagram(buffer.data(), n, where);
    } catch (const InputError& e) {
      ++stats.malformed;
      last_error = e.what();
      return;
    }
    const bool restarted = latest && now - latest->received_ns > kSenderRestartNs;
    if (last_sequence && d.sequence <= *last_sequence && !restarted) {
      ++stats.out_of_order;
      return;
    }
    last_sequence = d.sequence;
    d.sample.received_ns = now;
    latest = d.sample;
    ++stats.accepted;
    if (silence) silence->sample();
  }
};

UdpControllerReceiver::UdpControllerReceiver(boost::asio::io_context& io, const std::string& address,
                                             std::uint16_t port, Clock clock)
    : impl_(std::make_shared<Impl>(io)) {
  impl_->clock = clock ? std::move(clock) : Clock(steady_now_ns);
  impl_->where = "udp controller " + address + ":" + std::to_string(port);
  boost::system::error_code ec;
  const auto ip = boost::asio::ip::make_address(address, ec);
  if (ec) throw_input_error(impl_->where, "invalid address: " + ec.message());
  const boost::asio::ip::udp::endpoint ep(ip, port);
  impl_->socket.open(ep.protocol(), ec);
  if (!ec) impl_->socket.bind(ep, ec);
  if (ec) throw_input_error(impl_->where, "cannot bind: " + ec.message());
  impl_->port = impl_->socket.local_endpoint().port();
  std::lock_guard lock(impl_->mutex);
  impl_->silence.emplace(impl_->where + " (is the motion controller sending FVCT datagrams there?)");
  impl_->start_receive_locked();
}

UdpControllerReceiver::~UdpControllerReceiver() { close(); }

void UdpControllerReceiver::close() {
  std::lock_guard lock(impl_->mutex);
  if (impl_->closing) return;
  impl_->closing = true;
  boost::system::error_code ec;
  impl_->socket.close(ec);
}

std::optional<ControllerSample> UdpControllerReceiver::poll(std::int64_t /*now_ns*/) {
  std::lock_guard lock(impl_->mutex);
  impl_->silence->poll();
  return impl_->latest;
}

std::uint16_t UdpControllerReceiver::port() const { return impl_->port; }

UdpReceiverStats UdpControllerReceiver::stats() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->stats;
}

std::string UdpControllerReceiver::last_error() const {
  std::lock_guard lock(impl_->mutex);
  return impl_->last_error;
}

}  // namespace fovea::client::teleop
