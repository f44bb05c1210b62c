#include "fovea/client/teleop/udp_controller.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/udp.hpp>
#include <chrono>
#include <thread>

#include "fovea/common/error.hpp"

namespace fovea::client::teleop {
namespace {

ControllerDatagram sample_datagram(std::uint64_t seq) {
  ControllerDatagram d;
  d.sequence = seq;
  d.sample.time_s = 12.5 + static_cast<double>(seq);
  d.sample.position_U_cm = {31.5, -12.25, 104.0 + static_cast<double>(seq)};
  d.sample.orientation_U = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  d.sample.engage = true;
  d.sample.gripper = seq % 2 == 0;
  return d;
}

TEST(ControllerDatagram, RoundTripAndDocumentedLayout) {
  const ControllerDatagram d = sample_datagram(0x0102030405060708ull);
  const std::vector<std::uint8_t> b = encode_controller_datagram(d);
  ASSERT_EQ(b.size(), kControllerDatagramBytes);
  EXPECT_EQ(std::string(b.begin(), b.begin() + 4), "FVCT");
  EXPECT_EQ(b[4], 1);  // version, little-endian u16
  EXPECT_EQ(b[5], 0);
  EXPECT_EQ(b[6], 0x3);   // engage and gripper held (the sequence is even)
  EXPECT_EQ(b[8], 0x08);  // sequence, little-endian
  EXPECT_EQ(b[15], 0x01);
  const ControllerDatagram r = decode_controller_datagram(b.data(), b.size(), "test");
  EXPECT_EQ(r.sequence, d.sequence);
  EXPECT_DOUBLE_EQ(r.sample.time_s, d.sample.time_s);
  EXPECT_EQ(r.sample.position_U_cm, d.sample.position_U_cm);
  EXPECT_TRUE(r.sample.orientation_U.coeffs().isApprox(d.sample.orientation_U.coeffs(), 1e-15));
  EXPECT_EQ(r.sample.engage, d.sample.engage);
  EXPECT_EQ(r.sample.gripper, d.sample.gripper);
}

TEST(ControllerDatagram, MalformedInputFailsCleanly) {
  const std::vector<std::uint8_t> good = encode_controller_datagram(sample_datagram(3));
  auto fails_with = [](std::vector<std::uint8_t> b, const std::string& what) {
    try {
      decode_controller_datagram(b.data(), b.size(), "udp 127.0.0.1:9");
      ADD_FAILURE() << "accepted a datagram that should fail with " << what;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("udp 127.0.0.1:9: "), std::string::npos);
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  for (std::size_t n = 0; n < good.size(); ++n) {  // every truncation
    fails_with(std::vector<std::uint8_t>(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(n)),
               "bytes, expected 80");
  }
  auto longer = good;
  longer.push_back(0);
  fails_with(longer, "81 bytes");
  auto b = good;
  b[0] = 'X';
  fails_with(b, "magic");
  b = good;
  b[4] = 2;
  fails_with(b, "version 2");
  b = good;
  b[6] = 0x4;
  fails_with(b, "reserved");
  b = good;
  for (int i = 48; i < 80; ++i) b[static_cast<std::size_t>(i)] = 0;
  fails_with(b, "quaternion");
  b = good;
  b[31] = 0x7f;  // x position's exponent all ones → NaN/inf
  b[30] = 0xf8;
  fails_with(b, "non-finite");
}

// Waits (not a timing assertion) until pred() holds or a generous deadline passes.
template <typename Pred>
bool eventually(Pred pred) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (!pred()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

TEST(UdpControllerReceiver, ReceivesOnLoopbackDropsOutOfOrderAndMalformed) {
  boost::asio::io_context io;
  std::atomic<std::int64_t> fake_now{1'000'000'000};
  UdpControllerReceiver rx(io, "127.0.0.1", 0, [&] { return fake_now.load(); });
  ASSERT_NE(rx.port(), 0);
  EXPECT_FALSE(rx.poll(0).has_value());
  std::thread io_thread([&] { io.run(); });

  boost::asio::io_context tx_io;
  boost::asio::ip::udp::socket tx(tx_io, boost::asio::ip::udp::endpoint(boost::asio::ip::udp::v4(), 0));
  const boost::asio::ip::udp::endpoint to(boost::asio::ip::make_address("127.0.0.1"), rx.port());
  auto send = [&](const std::vector<std::uint8_t>& b) { tx.send_to(boost::asio::buffer(b), to); };

  send(encode_controller_datagram(sample_datagram(1)));
  send(encode_controller_datagram(sample_datagram(2)));
  ASSERT_TRUE(eventually([&] { return rx.stats().accepted == 2; })) << rx.stats().accepted;
  send(encode_controller_datagram(sample_datagram(1)));  // late duplicate of an older one
  send({'n', 'o', 'p', 'e'});
  ASSERT_TRUE(eventually([&] { return rx.stats().out_of_order == 1 && rx.stats().malformed == 1; }));
  EXPECT_NE(rx.last_error().find("4 bytes"), std::string::npos) << rx.last_error();

  auto latest = rx.poll(0);
  ASSERT_TRUE(latest.has_value());
  EXPECT_EQ(latest->position_U_cm, sample_datagram(2).sample.position_U_cm);
  EXPECT_TRUE(latest->gripper);
  EXPECT_EQ(latest->received_ns, 1'000'000'000);

  // The sender restarts (sequence from 1 again) after more than a second of silence: accepted.
  fake_now = 3'000'000'000;
  send(encode_controller_datagram(sample_datagram(1)));
  ASSERT_TRUE(eventually([&] { return rx.stats().accepted == 3; }));
  EXPECT_EQ(rx.poll(0)->position_U_cm, sample_datagram(1).sample.position_U_cm);
  EXPECT_EQ(rx.poll(0)->received_ns, 3'000'000'000);

  rx.close();
  io.stop();
  io_thread.join();
}

TEST(UdpControllerReceiver, BadEndpointIsAnInputError) {
  boost::asio::io_context io;
  EXPECT_THROW(UdpControllerReceiver(io, "not-an-address", 0), InputError);
  UdpControllerReceiver first(io, "127.0.0.1", 0);
  try {
    UdpControllerReceiver second(io, "127.0.0.1", first.port());  // port taken
    FAIL() << "bound a port twice";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot bind"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fovea::client::teleop
