// The shared-memory handoff: layout, round trip through the C reader helpers, the triple buffer,
// and the seqlock under a fast writer and a deliberately slow reader.
#include "fovea/client/handoff/shm_handoff.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cstring>
#include <thread>

#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/robot/panda.hpp"

namespace fovea::client::handoff {
namespace {

std::string unique_name(const char* what) { return std::string("fovea_test_") + what + "_" + std::to_string(getpid()); }

HandoffConfig small_config(const std::string& name, unsigned width = 64, unsigned max_points = 64 * 64) {
  HandoffConfig c;
  c.name = name;
  c.texture_width = width;
  c.max_points = max_points;
  return c;
}

/// A frame whose every point encodes its number f (so a torn copy is recognisable): n(f) points,
/// x_O = f·0.01 m (→ y_U = f cm), colour r = f mod 256.
struct CodedFrame {
  explicit CodedFrame(std::uint64_t f) : id(f) {
    const std::size_t n = count(f);
    points.assign(n, Point{f * 0.01f, 0.f, -1.f, static_cast<std::uint8_t>(f & 255), 7, 9, 255});
    regions = {{points.data(), n / 2, 0.f}, {points.data() + n / 2, n - n / 2, 0.02f}};
  }
  static std::size_t count(std::uint64_t f) { return 1000 + (f * 379) % 2500; }
  HandoffFrame frame() const {
    HandoffFrame h;
    h.frame_id = id;
    h.profile = "F1";
    h.regions = regions;
    return h;
  }
  std::uint64_t id;
  Cloud points;
  std::vector<RegionView> regions;
};

/// True when the copy is exactly frame info.frame_id as CodedFrame wrote it.
bool coded_copy_is_whole(const fovea_handoff_slot& info, const std::vector<float>& pos,
                         const std::vector<std::uint8_t>& col) {
  const std::uint64_t f = info.frame_id;
  if (info.point_count != CodedFrame::count(f)) return false;
  if (info.region_point_count[0] + info.region_point_count[1] != info.point_count) return false;
  for (std::size_t i = 0; i < info.point_count; ++i) {
    if (std::abs(pos[4 * i + 1] - float(f)) > 1e-3f * (1 + f)) return false;
    if (col[4 * i] != (f & 255)) return false;
  }
  return true;
}

TEST(ShmHandoff, WriterCreatesASegmentTheCHeaderAccepts) {
  const std::string name = unique_name("layout");
  ShmHandoffWriter w(small_config(name, 100, 1050));
  EXPECT_EQ(w.capacity(), 1100u) << "11 rows of 100 texels";
  ShmHandoffReader r(name);
  const auto& h = r.header();
  EXPECT_EQ(h.magic, FOVEA_HANDOFF_MAGIC);
  EXPECT_EQ(h.version, FOVEA_HANDOFF_VERSION);
  EXPECT_EQ(h.texture_width, 100u);
  EXPECT_EQ(h.texture_height, 11u);
  EXPECT_EQ(h.positions_bytes, 1100u * 16);
  EXPECT_EQ(h.colors_bytes, 1100u * 4);
  EXPECT_EQ(h.positions_offset % 4096, 0u) << "textures start on a page";
  EXPECT_EQ(h.writer_pid, getpid());
  EXPECT_EQ(fovea_handoff_publication(r.data()), 0u);
  fovea_handoff_slot info{};
  EXPECT_EQ(fovea_handoff_copy_latest(r.data(), &info, nullptr, nullptr, 0, 3, nullptr), 0) << "nothing published yet";
  EXPECT_FALSE(r.writer_closed());
}

TEST(ShmHandoff, FrameRoundTripsWithCameraAndRobot) {
  const std::string name = unique_name("roundtrip");
  ShmHandoffWriter w(small_config(name));
  const Cloud fovea_pts = {{0.1f, 0.2f, 1.5f, 10, 20, 30, 255}, {-0.3f, 0.0f, 2.0f, 40, 50, 60, 255}};
  const Cloud outer = {{1.f, -1.f, 3.f, 70, 80, 90, 255}};
  const std::vector<RegionView> regions = {{fovea_pts.data(), 2, 0.f}, {outer.data(), 1, 0.037f}};
  HandoffFrame f;
  f.frame_id = 42;
  f.capture_time_ns = 1000;
  f.ready_time_ns = 2000;
  f.profile = "F2";
  f.complete = false;
  f.regions = regions;
  Gaze g;
  g.head_position_cm = {10, 20, 30};
  g.head_orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  g.direction = Eigen::Vector3d(1, 1, 0);
  f.camera = g;
  robot::RobotState st;
  const robot::JointVector q = robot::panda_ready_pose();
  for (int i = 0; i < 7; ++i) st.q_rad[i] = q[i];
  st.gripper_width_m = 0.04;
  st.flags = robot::state_flags::kHoldingControl;
  f.robot = st;
  f.T_map_base = teleop::default_base_in_map();
  w.publish(f);

  ShmHandoffReader r(name);
  EXPECT_EQ(fovea_handoff_publication(r.data()), 1u);
  fovea_handoff_slot info{};
  std::vector<float> pos(4 * r.capacity());
  std::vector<std::uint8_t> col(4 * r.capacity());
  unsigned retries = 0;
  ASSERT_EQ(fovea_handoff_copy_latest(r.data(), &info, pos.data(), col.data(), r.capacity(), 3, &retries), 1);
  EXPECT_EQ(retries, 0u);
  EXPECT_EQ(info.frame_id, 42u);
  EXPECT_STREQ(info.profile, "F2");
  EXPECT_EQ(info.complete, 0u);
  EXPECT_EQ(info.point_count, 3u);
  EXPECT_EQ(info.region_count, 2u);
  EXPECT_EQ(info.region_point_count[0], 2u);
  EXPECT_EQ(info.region_point_count[1], 1u);
  EXPECT_EQ(info.region_first_texel[1], 2u);
  EXPECT_EQ(info.used_height, 1u);
  EXPECT_FLOAT_EQ(info.region_splat_size_cm[1], 3.7f);
  EXPECT_FLOAT_EQ(info.region_voxel_size_m[1], 0.037f);
  EXPECT_EQ(info.capture_time_ns, 1000);
  EXPECT_GT(info.written_time_ns, 0);
  // Points: U centimetres, region in colour alpha.
  const Eigen::Vector3d u = frames::point_U_from_O(Eigen::Vector3d(1, -1, 3));
  EXPECT_NEAR(pos[8], u.x(), 1e-4);
  EXPECT_NEAR(pos[9], u.y(), 1e-4);
  EXPECT_NEAR(pos[10], u.z(), 1e-4);
  EXPECT_EQ(col[8], 70);
  EXPECT_EQ(col[11], 1);
  // Camera: as given, the direction made unit.
  ASSERT_EQ(info.camera_valid, 1u);
  EXPECT_EQ(info.camera_position_U_cm[1], 20);
  EXPECT_NEAR(info.camera_orientation_U_xyzw[2], g.head_orientation.z(), 1e-12);
  EXPECT_NEAR(info.gaze_direction_U[0], std::sqrt(0.5), 1e-12);
  // Robot: joints, and the stick figure from the base (at the map origin) to the TCP, in U.
  ASSERT_EQ(info.robot_valid, 1u);
  EXPECT_EQ(info.robot_q_rad[3], q[3]);
  EXPECT_EQ(info.robot_gripper_width_m, 0.04);
  EXPECT_EQ(info.robot_flags, robot::state_flags::kHoldingControl);
  const Eigen::Vector3d tcp_U = frames::point_U_from_O(f.T_map_base * robot::panda_forward_kinematics(q).translation());
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(info.robot_points_U_cm[0][a], 0, 1e-9);
    EXPECT_NEAR(info.robot_points_U_cm[FOVEA_HANDOFF_ROBOT_POINTS - 1][a], tcp_U[a], 1e-9);
  }
  // The ready pose's TCP is ~0.3 m forward of the base and ~0.48 m up: Unreal forward is +x.
  EXPECT_GT(tcp_U.x(), 20);
  EXPECT_GT(tcp_U.z(), 40);
}

TEST(ShmHandoff, TexelsLeftByALargerFrameAreCleared) {
  const std::string name = unique_name("clear");
  ShmHandoffWriter w(small_config(name));
  ShmHandoffReader r(name);
  for (std::uint64_t f = 1; f <= 6; ++f) {  // frames 1..3 fill the three slots, 4..6 reuse them
    const Cloud pts(f <= 3 ? 3000 : 500, Point{0.f, 0.f, -1.f});
    const std::vector<RegionView> regions = {{pts.data(), pts.size(), 0.01f}};
    HandoffFrame h;
    h.frame_id = f;
    h.regions = regions;
    w.publish(h);
  }
  std::uint64_t seq = 0;
  const int slot = fovea_handoff_read_begin(r.data(), &seq);
  ASSERT_GE(slot, 0);
  const auto* info = fovea_handoff_slot_at(r.data(), slot);
  EXPECT_EQ(info->frame_id, 6u);
  EXPECT_EQ(info->point_count, 500u);
  const float* pos = fovea_handoff_positions(r.data(), slot);
  EXPECT_EQ(pos[4 * 499 + 3], 1.f) << "last point: 1 cm splat";
  for (std::size_t i = 500; i < r.capacity(); ++i)
    ASSERT_EQ(pos[4 * i + 3], 0.f) << "texel " << i << " still holds a point";
  EXPECT_TRUE(fovea_handoff_read_end(r.data(), slot, seq));
}

TEST(ShmHandoff, AReaderKeepsItsFrameForTwoMorePublicationsAndDetectsTheThird) {
  const std::string name = unique_name("triple");
  ShmHandoffWriter w(small_config(name));
  ShmHandoffReader r(name);
  std::uint64_t next = 1;
  auto publish = [&] {
    const CodedFrame f(next++);
    w.publish(f.frame());
  };
  publish();
  for (int during = 0; during <= 3; ++during) {
    publish();  // the frame being read
    // A slow reader: begins, copies half, the writer publishes `during` frames, copies the rest.
    std::uint64_t seq = 0;
    const int slot = fovea_handoff_read_begin(r.data(), &seq);
    ASSERT_GE(slot, 0);
    fovea_handoff_slot info{};
    std::memcpy(&info, fovea_handoff_slot_at(r.data(), slot), sizeof info);
    const std::size_t n = info.point_count;
    std::vector<float> pos(4 * n);
    std::vector<std::uint8_t> col(4 * n);
    std::memcpy(pos.data(), fovea_handoff_positions(r.data(), slot), n / 2 * 16);
    std::memcpy(col.data(), fovea_handoff_colors(r.data(), slot), n / 2 * 4);
    for (int k = 0; k < during; ++k) publish();
    std::memcpy(pos.data() + 4 * (n / 2), fovea_handoff_positions(r.data(), slot) + 4 * (n / 2), (n - n / 2) * 16);
    std::memcpy(col.data() + 4 * (n / 2), fovea_handoff_colors(r.data(), slot) + 4 * (n / 2), (n - n / 2) * 4);
    const bool ok = fovea_handoff_read_end(r.data(), slot, seq);
    if (during < 3) {
      EXPECT_TRUE(ok) << during << " publications during the copy must not touch the slot being read";
      EXPECT_TRUE(coded_copy_is_whole(info, pos, col));
    } else {
      EXPECT_FALSE(ok) << "the third publication rewrites the slot: the copy is torn and must be rejected";
      EXPECT_FALSE(coded_copy_is_whole(info, pos, col)) << "the copy really is a mix of two frames";
    }
  }
}

TEST(ShmHandoff, FastWriterSlowReaderNeverYieldsATornFrame) {
  const std::string name = unique_name("seqlock");
  ShmHandoffWriter w(small_config(name));
  ShmHandoffReader r(name);
  std::atomic<bool> stop{false};
  std::atomic<std::uint64_t> published{0};
  std::thread writer([&] {
    for (std::uint64_t f = 1; !stop.load(std::memory_order_relaxed); ++f) {
      const CodedFrame cf(f);
      w.publish(cf.frame());
      published.store(f, std::memory_order_relaxed);
    }
  });
  while (published.load() == 0) std::this_thread::yield();
  std::vector<float> pos(4 * r.capacity());
  std::vector<std::uint8_t> col(4 * r.capacity());
  unsigned accepted = 0, torn = 0, torn_and_mixed = 0;
  for (int attempt = 0; attempt < 400; ++attempt) {
    std::uint64_t seq = 0;
    const int slot = fovea_handoff_read_begin(r.data(), &seq);
    if (slot < 0) continue;  // caught the slot being written
    fovea_handoff_slot info{};
    std::memcpy(&info, fovea_handoff_slot_at(r.data(), slot), sizeof info);
    const std::size_t n = std::min<std::size_t>(info.point_count, r.capacity());
    // Deliberately slow on every other attempt: the copy in four parts with sleeps between.
    const int parts = attempt % 2 ? 4 : 1;
    for (int p = 0; p < parts; ++p) {
      const std::size_t a = n * p / parts, b = n * (p + 1) / parts;
      std::memcpy(pos.data() + 4 * a, fovea_handoff_positions(r.data(), slot) + 4 * a, (b - a) * 16);
      std::memcpy(col.data() + 4 * a, fovea_handoff_colors(r.data(), slot) + 4 * a, (b - a) * 4);
      if (parts > 1) std::this_thread::sleep_for(std::chrono::microseconds(300));
    }
    if (fovea_handoff_read_end(r.data(), slot, seq)) {
      ++accepted;
      ASSERT_TRUE(coded_copy_is_whole(info, pos, col)) << "accepted a torn copy of frame " << info.frame_id;
    } else {
      ++torn;
      if (!coded_copy_is_whole(info, pos, col)) ++torn_and_mixed;
    }
  }
  stop = true;
  writer.join();
  EXPECT_GT(accepted, 0u);
  // The slow copies span many publications: the seqlock must have caught some (counted, not timed).
  EXPECT_GT(torn, 0u) << published.load() << " frames published";
  RecordProperty("accepted", accepted);
  RecordProperty("torn", torn);
  RecordProperty("torn_and_mixed", torn_and_mixed);
  std::printf("seqlock: %llu frames written, %u copies accepted (all whole), %u torn (%u visibly mixed)\n",
              static_cast<unsigned long long>(published.load()), accepted, torn, torn_and_mixed);
}

TEST(ShmHandoff, BadNamesAndALiveWriterAreRefused) {
  EXPECT_THROW(parse_handoff_target("tcp:foo", "handoff.target"), InputError);
  EXPECT_THROW(parse_handoff_target("shm:", "handoff.target"), InputError);
  EXPECT_THROW(parse_handoff_target("shm:a/b", "handoff.target"), InputError);
  EXPECT_EQ(parse_handoff_target("shm:fovea.view-1_x", "handoff.target"), "fovea.view-1_x");
  try {
    parse_handoff_target("shm:../etc", "handoff.target");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("handoff.target"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ShmHandoffReader("fovea_test_does_not_exist_" + std::to_string(getpid())), InputError);
  // A stale segment (writer gone) is replaced; a second writer in the same process also replaces
  // it (same pid), but a segment with a live foreign writer is refused — that case needs another
  // process: the init process (pid 1) stands in for it.
  const std::string name = unique_name("owner");
  {
    ShmHandoffWriter a(small_config(name));
    auto* h = static_cast<fovea_handoff_header*>(const_cast<void*>(a.data()));
    h->writer_pid = 1;
    EXPECT_THROW(ShmHandoffWriter(small_config(name)), InputError);
    h->writer_pid = getpid();
  }
  ShmHandoffWriter b(small_config(name));  // the first one closed: its name is free again
  EXPECT_EQ(b.publications(), 0u);
}

TEST(ShmHandoff, ClosingMarksTheSegmentForReaders) {
  const std::string name = unique_name("close");
  auto w = std::make_unique<ShmHandoffWriter>(small_config(name));
  ShmHandoffReader r(name);
  EXPECT_FALSE(r.writer_closed());
  w.reset();
  EXPECT_TRUE(r.writer_closed()) << "the mapping outlives the name, and says the writer left";
  EXPECT_THROW(ShmHandoffReader{name}, InputError) << "the name is gone";
}

TEST(ShmHandoff, CorruptSegmentsAreRejectedByTheCheck) {
  std::vector<std::uint8_t> buf(8192, 0);
  EXPECT_STREQ(fovea_handoff_check(buf.data(), 16), "segment smaller than its header");
  EXPECT_NE(fovea_handoff_check(buf.data(), buf.size()), nullptr);
  const std::string name = unique_name("check");
  ShmHandoffWriter w(small_config(name));
  std::vector<std::uint8_t> copy(static_cast<const std::uint8_t*>(w.data()),
                                 static_cast<const std::uint8_t*>(w.data()) + w.size());
  EXPECT_EQ(fovea_handoff_check(copy.data(), copy.size()), nullptr);
  EXPECT_NE(fovea_handoff_check(copy.data(), copy.size() - 1), nullptr) << "truncated mapping";
  auto* h = reinterpret_cast<fovea_handoff_header*>(copy.data());
  h->version = 99;
  EXPECT_STREQ(fovea_handoff_check(copy.data(), copy.size()), "unsupported handoff version");
  h->version = FOVEA_HANDOFF_VERSION;
  h->colors_bytes = 5;
  EXPECT_NE(fovea_handoff_check(copy.data(), copy.size()), nullptr);
}

}  // namespace
}  // namespace fovea::client::handoff
