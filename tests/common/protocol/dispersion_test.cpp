#include "fovea/common/protocol/dispersion.hpp"

#include <gtest/gtest.h>

#include <cstdint>

namespace fovea::protocol {
namespace {

// A frame of `chunks` chunks of `bytes` each arriving back to back at `rate_Bps`, its manifest
// first, starting at t_ns.
void burst(DispersionMeter& m, std::uint64_t frame, std::int64_t t_ns, int chunks, std::uint64_t bytes, double rate_Bps) {
  m.on_manifest(frame, t_ns);
  for (int c = 1; c <= chunks; ++c)
    m.on_message(frame, bytes, t_ns + static_cast<std::int64_t>(static_cast<double>(c * bytes) / rate_Bps * 1e9));
}

TEST(Dispersion, BackToBackFramesGiveTheBottlenecksRateWhateverTheFrameRate) {
  for (double rate : {1.25e6, 12.5e6, 125e6}) {
    DispersionMeter m;
    // Frames at 30 Hz far smaller than the link carries: the sender is app-limited.
    for (std::uint64_t f = 1; f <= 7; ++f) burst(m, f, static_cast<std::int64_t>(f) * 33'000'000, 10, 7000, rate);
    EXPECT_NEAR(m.take_Bps(), rate, rate * 1e-6) << rate;
    EXPECT_EQ(m.take_Bps(), 0.0) << "the samples are taken once";
  }
}

TEST(Dispersion, OneStalledReadNeitherLiftsNorSinksTheMedian) {
  DispersionMeter m;
  for (std::uint64_t f = 1; f <= 5; ++f) burst(m, f, static_cast<std::int64_t>(f) * 33'000'000, 5, 7000, 1.25e6);
  // The read loop stalled: a frame's chunks all seem to arrive in one instant after the manifest.
  m.on_manifest(6, 200'000'000);
  for (int c = 0; c < 5; ++c) m.on_message(6, 7000, 200'400'000);
  burst(m, 7, 233'000'000, 5, 7000, 1.25e6);
  burst(m, 8, 266'000'000, 5, 7000, 1.25e6);  // the newest: still open at the report
  EXPECT_NEAR(m.take_Bps(), 1.25e6, 1.0);
}

TEST(Dispersion, SmallOrInstantFramesAndOldFramesGiveNoSample) {
  DispersionConfig cfg;
  DispersionMeter m(cfg);
  burst(m, 1, 0, 2, 2000, 1.25e6);                     // fewer bytes than min_bytes
  m.on_manifest(2, 40'000'000);
  m.on_message(2, 50000, 40'100'000);                  // within min_span_ns of the manifest
  m.on_manifest(3, 80'000'000);
  EXPECT_EQ(m.take_Bps(), 0.0);
  // A frame the meter closed does not open again; the first message without a manifest starts the clock.
  m.on_message(1, 100000, 90'000'000);
  m.on_message(4, 100000, 100'000'000);
  m.on_message(4, 10000, 108'000'000);
  m.on_message(5, 1, 120'000'000);
  EXPECT_NEAR(m.take_Bps(), 10000 / 8e-3, 1e-3);
}

TEST(Dispersion, AFloodOfFramesKeepsABoundedState) {
  DispersionConfig cfg;
  cfg.max_open_frames = 4;
  DispersionMeter m(cfg);
  for (std::uint64_t f = 1; f <= 100000; ++f) m.on_message(f, 10, static_cast<std::int64_t>(f));
  m.on_message(3, 1 << 20, 200'000);  // long closed
  EXPECT_EQ(m.take_Bps(), 0.0);
  m.reset();
  burst(m, 1, 0, 5, 7000, 2e6);
  burst(m, 2, 33'000'000, 5, 7000, 2e6);
  EXPECT_NEAR(m.take_Bps(), 2e6, 1.0);
}

}  // namespace
}  // namespace fovea::protocol
