#pragma once
// Controller samples over UDP, as an engine plugin (Unreal) sends them: one datagram per tracked
// frame, to a loopback (or LAN) port of operator_client.
//
// Datagram "FVCT" version 1, exactly 80 bytes, little-endian, IEEE-754 doubles:
//
//   offset size  field
//        0    4  magic, the bytes 'F' 'V' 'C' 'T'
//        4    2  version (u16) = 1
//        6    2  buttons (u16): bit 0 = button 1 (engage) held, bit 1 = button 2 (gripper) held;
//                other bits must be 0
//        8    8  sequence (u64), increasing per sender
//       16    8  time_s (f64), the sender's clock (informational)
//       24   24  position x, y, z (f64 each), Unreal world U, centimetres
//       48   32  orientation qx, qy, qz, qw (f64 each), Unreal FQuat order; normalized on receipt
//
// Anything else (size, magic, version, reserved bits, non-finite or zero quaternion, non-finite
// position) is malformed: counted and ignored. A datagram whose sequence is not greater than the
// last accepted one is dropped as out of order — unless the last accepted datagram is more than
// 1 s old (the sender restarted and its sequence began again).
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fovea/client/teleop/controller.hpp"

namespace boost::asio {
class io_context;
}

namespace fovea::client::teleop {

inline constexpr std::size_t kControllerDatagramBytes = 80;
inline constexpr std::uint16_t kControllerDatagramVersion = 1;

struct ControllerDatagram {
  std::uint64_t sequence = 0;
  ControllerSample sample;  ///< received_ns is not transmitted
};

/// The 80-byte datagram for d (what an engine plugin sends).
std::vector<std::uint8_t> encode_controller_datagram(const ControllerDatagram& d);
/// Parses a datagram; throws InputError "<where>: <what>" when it is malformed.
ControllerDatagram decode_controller_datagram(const std::uint8_t* data, std::size_t size, const std::string& where);

struct UdpReceiverStats {
  std::uint64_t accepted = 0;
  std::uint64_t malformed = 0;
  std::uint64_t out_of_order = 0;
};

/// Receives controller datagrams on a UDP socket with Boost.Asio; keeps the newest one (latest
/// wins: older samples are of no use to a clutch that follows the current pose).
/// Thread-safety: the receive handlers run on the io_context's thread(s); poll(), stats(),
/// last_error(), port() and close() may be called from any thread (one internal mutex serializes
/// every use of the socket). The destructor closes. The io_context must outlive the receiver.
class UdpControllerReceiver final : public ControllerSource {
 public:
  using Clock = std::function<std::int64_t()>;  ///< local clock in ns (default: steady clock)

  /// Binds address:port (port 0 = any free port, see port()). Throws InputError naming the
  /// endpoint when the address is invalid or the bind fails.
  UdpControllerReceiver(boost::asio::io_context& io, const std::string& address, std::uint16_t port, Clock clock = {});
  ~UdpControllerReceiver() override;
  UdpControllerReceiver(const UdpControllerReceiver&) = delete;
  UdpControllerReceiver& operator=(const UdpControllerReceiver&) = delete;

  std::optional<ControllerSample> poll(std::int64_t now_ns) override;
  [[nodiscard]] std::uint16_t port() const;
  [[nodiscard]] UdpReceiverStats stats() const;
  /// The reason the last malformed datagram was rejected ("" if none).
  [[nodiscard]] std::string last_error() const;
  void close();

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace fovea::client::teleop
