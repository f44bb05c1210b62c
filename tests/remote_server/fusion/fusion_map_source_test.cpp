// The live map: a synthetic source fused on its own thread, published as snapshots, streamed over
// real sockets on loopback.
#include "fovea/server/fusion/fusion_map_source.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <filesystem>
#include <limits>
#include <set>
#include <fstream>
#include <thread>

#include "fovea/client/net/client.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/lod_map.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/capture/source_config.hpp"
#include "fovea/server/gaze/raycaster.hpp"
#include "fovea/server/net/server.hpp"
#include "fovea_test_data.hpp"

namespace fovea {
namespace {

using namespace std::chrono_literals;
namespace cap = server::capture;
namespace fus = server::fusion;

cap::SourceConfig synthetic(std::uint64_t frames, bool realtime) {
  cap::SourceConfig c;
  c.type = "synthetic";
  c.synthetic.scene = "living_room";
  c.synthetic.frames = frames;
  c.realtime = realtime;
  return c;
}

void wait_finished(const fus::FusionMapSource& m) {
  for (int i = 0; i < 1200 && !m.finished(); ++i) std::this_thread::sleep_for(50ms);
  ASSERT_TRUE(m.finished());
}

TEST(FusionMapSource, PublishesConsistentSnapshotsWithARaycaster) {
  fus::FusionMapSource live(cap::make_source(synthetic(12, false)), fus::FusionConfig{});
  std::vector<std::shared_ptr<const server::MapSnapshot>> seen;
  while (!live.finished()) {
    if (auto s = live.latest(); s && (seen.empty() || seen.back() != s)) seen.push_back(s);
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_TRUE(live.error().empty()) << live.error();
  EXPECT_EQ(live.frames_fused(), 12u);
  const auto last = live.latest();
  ASSERT_TRUE(last);
  EXPECT_EQ(last->version, 12u);
  ASSERT_FALSE(last->points.empty());
  ASSERT_TRUE(last->raycaster);
  // Each snapshot carries how long its frame took to read and to fuse (Table V's first stages).
  for (const auto& s : seen) {
    EXPECT_GT(s->read_ms, 0.f);
    EXPECT_GT(s->fusion_ms, 0.f);
    EXPECT_LT(s->read_ms + s->fusion_ms, 60'000.f);
  }
  // Versions strictly increase (every snapshot is a new frame: there is no ray-caster republish).
  for (std::size_t i = 1; i < seen.size(); ++i) EXPECT_GT(seen[i]->version, seen[i - 1]->version);
  // Every snapshot's ray caster is of its own frame: the same stable surfels as its points.
  for (const auto& s : seen) {
    ASSERT_TRUE(s->raycaster);
    EXPECT_EQ(s->raycaster->size(), s->points.size()) << "version " << s->version;
  }
  // Snapshots are immutable: an early one still holds what it held.
  for (const auto& s : seen)
    for (const Point& p : s->points) {
      ASSERT_GE(p.x, s->bounds_min.x());
      ASSERT_LE(p.x, s->bounds_max.x());
      ASSERT_GE(p.y, s->bounds_min.y());
      ASSERT_LE(p.y, s->bounds_max.y());
    }
  // Gaze rays from the last camera towards points of the snapshot hit the fused surfels (that
  // point's disc or something in front of it), on a disc around one of the snapshot's points (the
  // disc's centre is within a quarter radius of its surfel, radii are at most max_radius_m), and a
  // ray away from the room misses.
  EXPECT_EQ(last->raycaster->size(), last->points.size());
  const Eigen::Vector3d eye = last->camera.translation();
  std::size_t hits = 0;
  const std::size_t step = last->points.size() / 50 + 1;
  for (std::size_t i = 0; i < last->points.size(); i += step) {
    const Point& p = last->points[i];
    const Eigen::Vector3d target(p.x, p.y, p.z);
    const auto hit = last->raycaster->cast(eye, target - eye);
    if (!hit) continue;
    ++hits;
    EXPECT_LE(hit->distance_m, (target - eye).norm() + 0.01);
    double nearest = std::numeric_limits<double>::infinity();
    for (const Point& q : last->points)
      nearest = std::min(nearest, (Eigen::Vector3d(q.x, q.y, q.z) - hit->point).norm());
    EXPECT_LE(nearest, 1.25 * fus::FusionConfig{}.max_radius_m + 1e-3);
    EXPECT_GE(hit->key, 1u);  // surfel keys start at 1
  }
  EXPECT_GE(hits * 10, (last->points.size() / step) * 9);
  EXPECT_FALSE(last->raycaster->cast(Eigen::Vector3d(0, 100, 0), Eigen::Vector3d(0, 1, 0)));
}

TEST(FusionMapSource, PacedSourceCountsEveryFrameDueAndFusesTheNewest) {
  // 200 frames/s: fusion (and the 640x480 render) cannot keep up, so most frames come due while
  // fusion is busy. The paced source drops them (never rendered) and the statistics count them as
  // read and skipped: frames read follow the source's clock, not the renderer's speed.
  cap::SourceConfig c = synthetic(0, true);
  c.rate_hz = 200;
  fus::FusionMapSource live(cap::make_source(c), fus::FusionConfig{}, {.skip_when_behind = true});
  std::shared_ptr<const server::MapSnapshot> first, s;
  // At least a second between the two snapshots: the read-ahead at either end (a read takes the
  // frame due by the time it will be ready) is a few tens of frames whatever the window, which
  // over 8 fused frames of a slow machine (0.2 s, 40 due) exceeded the bound by itself.
  for (int i = 0; i < 2000 && !(first && s && s->version >= first->version + 8 &&
                                s->capture_time_ns - first->capture_time_ns >= 1'000'000'000);
       ++i) {
    std::this_thread::sleep_for(10ms);
    s = live.latest();
    if (s && !first && s->version >= 2) first = s;
  }
  live.stop();
  ASSERT_TRUE(first && s);
  ASSERT_GE(s->version, first->version + 8);
  ASSERT_TRUE(live.error().empty()) << live.error();
  for (const auto& snap : {first, s}) {
    const auto& l = snap->live;
    EXPECT_EQ(l.frames_lost, 0u);
    EXPECT_EQ(l.frames_read, l.frames_fused + l.frames_skipped) << "every frame due is fused or counted as skipped";
    EXPECT_EQ(l.frames_fused, snap->version);
  }
  EXPECT_GT(s->live.frames_skipped, s->live.frames_fused) << "at 200 frames/s most are dropped";
  // Between the two snapshots the source's frames grew with its clock (200 a second), whatever
  // fusion and the renderer managed.
  const double dt_s = static_cast<double>(s->capture_time_ns - first->capture_time_ns) * 1e-9;
  const double due = 200 * dt_s, counted = static_cast<double>(s->live.frames_read - first->live.frames_read);
  EXPECT_GT(counted, 0.6 * due - 10) << dt_s << " s";
  EXPECT_LT(counted, 1.4 * due + 10) << dt_s << " s";
}

TEST(FusionMapSource, StablePointsAreTheStableCloudAndItsBoundsInAReusedBuffer) {
  auto source = cap::make_source(synthetic(20, false));
  fus::SurfelMap map;
  cap::Frame f;
  Cloud buffer(100'000, Point{9.f, 9.f, 9.f, 1, 2, 3, 4});  // stale contents, more than the map holds stable
  const Point* data = buffer.data();
  Eigen::Vector3f lo, hi;
  map.to_cloud(true, buffer, lo, hi);
  EXPECT_TRUE(buffer.empty());
  EXPECT_EQ(lo, Eigen::Vector3f::Zero());
  EXPECT_EQ(hi, Eigen::Vector3f::Zero());
  while (source->read(f)) map.fuse(f, *f.T_world_camera);
  ASSERT_GT(map.stable_count(), 1000u);
  ASSERT_LT(map.stable_count(), map.size());  // unstable surfels are left out
  map.to_cloud(true, buffer, lo, hi);
  EXPECT_TRUE(buffer == map.to_cloud(true)) << "not the stable cloud";
  EXPECT_EQ(buffer.data(), data);  // no new allocation
  Eigen::Vector3f l = Eigen::Vector3f::Constant(1e9f), h = -l;
  for (const Point& p : buffer) l = l.cwiseMin(Eigen::Vector3f(p.x, p.y, p.z)), h = h.cwiseMax(Eigen::Vector3f(p.x, p.y, p.z));
  EXPECT_EQ(lo, l);
  EXPECT_EQ(hi, h);
}

TEST(FusionMapSource, ReusedSnapshotsStayImmutableWhileHeldAndEndAsTheFusedMap) {
  // A reader keeps every 3rd snapshot it sees and lets the others go, so the fusion thread rebuilds
  // released ones in place; what a reader holds never changes under it, and the last snapshot is the
  // stable cloud of the same frames fused offline.
  const fus::FusionConfig config;
  fus::FusionMapSource live(cap::make_source(synthetic(20, false)), config);
  struct Held {
    std::shared_ptr<const server::MapSnapshot> snap;
    Cloud copy;
    std::uint64_t version;
  };
  std::vector<Held> held;
  std::set<const Point*> released;
  std::size_t reused = 0, seen = 0;
  std::uint64_t last_version = 0;
  while (!live.finished()) {
    auto s = live.latest();
    if (s && s->version != last_version) {
      last_version = s->version;
      if (released.count(s->points.data())) ++reused;
      if (++seen % 3 == 0) held.push_back({s, s->points, s->version});
      else if (!s->points.empty()) released.insert(s->points.data());
    }
    s.reset();
    std::this_thread::sleep_for(1ms);
  }
  ASSERT_TRUE(live.error().empty()) << live.error();
  ASSERT_GE(held.size(), 2u);
  EXPECT_GT(reused, 0u) << "no released snapshot was rebuilt in place";
  for (const Held& h : held) {
    EXPECT_EQ(h.snap->version, h.version);
    EXPECT_TRUE(h.snap->points == h.copy) << "snapshot " << h.version << " changed while held";
    ASSERT_TRUE(h.snap->raycaster);
    EXPECT_EQ(h.snap->raycaster->size(), h.snap->points.size());
  }
  const auto last = live.latest();
  ASSERT_TRUE(last);
  EXPECT_EQ(last->version, 20u);
  auto source = cap::make_source(synthetic(20, false));
  fus::SurfelMap map(config);
  fus::fuse_source(*source, map, config);
  const Cloud want = map.to_cloud(true);
  ASSERT_FALSE(want.empty());
  EXPECT_TRUE(last->points == want) << last->points.size() << " points, want " << want.size();
  EXPECT_EQ(last->live.stable_surfels, want.size());
  EXPECT_EQ(last->raycaster->size(), want.size());
}

TEST(FusionMapSource, UnknownTrackModeEndsWithAClearError) {
  cap::SourceConfig c;
  c.type = "frames";
  FOVEA_REQUIRE_DATA_FILE(dir, "redkitchen");
  fus::FusionConfig f;
  f.track = "bogus";
  c.path = dir;
  c.realtime = false;
  fus::FusionMapSource live(cap::make_source(c), f);
  wait_finished(live);
  EXPECT_NE(live.error().find("fusion.track"), std::string::npos) << live.error();
  EXPECT_FALSE(live.latest());
}

TEST(FusionMapSource, OfflineRunWritesAMapAndATumTrajectory) {
  auto source = cap::make_source(synthetic(5, false));
  fus::FusionConfig f;
  fus::SurfelMap map(f);
  const auto poses = fus::fuse_source(*source, map, f);
  ASSERT_EQ(poses.size(), 5u);
  const auto path = std::filesystem::temp_directory_path() / ("fovea_traj_" + std::to_string(::getpid()) + ".txt");
  fus::write_tum_trajectory(path.string(), poses);
  std::ifstream in(path);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line))
    if (!line.empty() && line[0] != '#') lines.push_back(line);
  ASSERT_EQ(lines.size(), 5u);
  std::istringstream ss(lines[1]);
  double t, v[7];
  ss >> t;
  for (double& x : v) ss >> x;
  ASSERT_FALSE(ss.fail());
  EXPECT_NEAR(t, 1.0 / 30.0, 1e-6);
  EXPECT_NEAR(v[0], poses[1].T_world_camera.translation().x(), 1e-6);
  EXPECT_NEAR(std::sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]), 1.0, 1e-5);
  std::filesystem::remove(path);
}

/// A gaze that never moves, looking along `dir_O` (map frame).
class FixedGaze final : public client::GazeSource {
 public:
  explicit FixedGaze(Eigen::Vector3d dir_O) { g_.direction = frames::dir_U_from_O(dir_O.normalized()); }
  std::optional<client::Gaze> at(double) override { return g_; }
  double rate_hz() const override { return 120; }
  std::string describe() const override { return "fixed"; }

 private:
  client::Gaze g_;
};

server::ServerConfig loopback_server(std::uint16_t port) {
  server::ServerConfig sc;
  sc.listen_address = "127.0.0.1";
  sc.port = port;
  sc.profiles_dir = test::source_dir() + "/config/profiles";
  sc.handshake_timeout_s = 2;
  return sc;
}

/// A client of one-second runs that reconnects quickly.
client::ClientConfig loopback_client(std::uint16_t port, const char* profile) {
  client::ClientConfig cc;
  cc.server = "127.0.0.1:" + std::to_string(port);
  cc.duration_s = 1.0;
  cc.reconnect_initial_s = 0.2;
  cc.reconnect_max_s = 0.5;
  cc.decode_threads = 1;
  cc.profile = profile;
  return cc;
}

TEST(FusionMapSource, ClientReceivesTheGrowingFusedRoomOverLoopback) {
  spdlog::set_level(spdlog::level::warn);
  auto live = std::make_shared<fus::FusionMapSource>(cap::make_source(synthetic(40, true)), fus::FusionConfig{});
  auto srv = std::make_unique<server::Server>(loopback_server(29610), live);
  std::thread thread([&] { srv->run(false); });
  const client::ClientConfig cc = loopback_client(29610, "F0");
  std::vector<std::size_t> points;
  bool done_seen = false;
  std::size_t after_done = 0;
  std::vector<nlohmann::json> live_maps;  // the server's live-map statistics, as each run's summary has them
  // Keep a client connected until the source has ended and a second more.
  for (int round = 0; round < 60 && after_done < 2; ++round) {
    client::Client c(cc, std::make_unique<FixedGaze>(Eigen::Vector3d(0, -0.3, -1)));
    c.set_frame_callback([&](const client::FrameOut& f) { points.push_back(f.points); });
    c.set_stats_callback([&](const std::string& line) {
      const auto j = nlohmann::json::parse(line, nullptr, false);
      if (j.is_object() && j.value("summary", false) && j.contains("live_map") && j["live_map"].is_object())
        live_maps.push_back(j["live_map"]);
    });
    const auto sum = c.run(false);
    EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
    if (done_seen) ++after_done;
    done_seen = done_seen || live->finished();
  }
  srv->stop();
  thread.join();
  ASSERT_TRUE(live->finished());
  ASSERT_TRUE(live->error().empty()) << live->error();
  ASSERT_GE(points.size(), 20u);
  // Grows while the camera explores, then stays put once the source has ended.
  const std::size_t first = points.front(), last = points.back();
  EXPECT_GT(last, first);
  EXPECT_GT(last, 1000u);
  const std::size_t tail = std::min<std::size_t>(10, points.size() / 4);
  for (std::size_t i = points.size() - tail; i < points.size(); ++i) EXPECT_EQ(points[i], last) << "frame " << i;
  // The client's summary carries the server's live-map counters and per-stage fusion means.
  ASSERT_FALSE(live_maps.empty()) << "no run summary had the server's live_map statistics";
  const nlohmann::json& lm = live_maps.back();
  const auto fused = lm.at("frames_fused").get<std::uint64_t>(), read = lm.at("frames_read").get<std::uint64_t>();
  EXPECT_GT(fused, 0u);
  EXPECT_LE(fused + lm.at("frames_skipped").get<std::uint64_t>() + lm.at("frames_lost").get<std::uint64_t>(), read);
  EXPECT_LE(read, 40u);
  for (const char* k : {"read", "track", "measure", "index", "associate", "update", "clean", "snapshot", "fusion"})
    EXPECT_TRUE(lm.at("stages_ms").contains(k)) << k;
  EXPECT_GT(lm["stages_ms"]["fusion"].get<double>(), 0.0);
  EXPECT_GT(lm["stages_ms"]["snapshot"].get<double>(), 0.0);
  EXPECT_GT(lm.at("stable_surfels").get<std::uint64_t>(), 0u);
}

TEST(FusionMapSource, LodSnapshotsCarryThePyramidOfTheirOwnStableSetAndKeepIt) {
  // pipeline.sampling: lod on the live map: every snapshot carries the live multi-resolution map of
  // the same stable surfels as its points and its ray caster (the same feed), and what a held
  // snapshot's map holds does not change while later frames are fused.
  fus::FusionMapSource live(cap::make_source(synthetic(16, false)), fus::FusionConfig{}, {.lod = true});
  struct Held {
    std::shared_ptr<const server::MapSnapshot> snap;
    std::size_t size;
    Eigen::Vector3d centroid;
  };
  std::vector<Held> held;
  std::uint64_t last_version = 0;
  while (!live.finished()) {
    if (auto s = live.latest(); s && s->version != last_version) {
      last_version = s->version;
      ASSERT_TRUE(s->lod) << "version " << s->version;
      EXPECT_EQ(s->lod->size(), s->points.size()) << "version " << s->version;
      EXPECT_EQ(s->raycaster->size(), s->points.size()) << "version " << s->version;
      if (s->version % 3 == 0) held.push_back({s, s->lod->size(), s->lod->centroid()});
    }
    std::this_thread::sleep_for(1ms);
  }
  ASSERT_TRUE(live.error().empty()) << live.error();
  ASSERT_GE(held.size(), 2u);
  for (const Held& h : held) {
    EXPECT_EQ(h.snap->lod->size(), h.size) << "version " << h.snap->version;
    EXPECT_EQ(h.snap->lod->centroid(), h.centroid) << "version " << h.snap->version;
  }
  const auto last = live.latest();
  EXPECT_GT(last->live.lod_ms, 0.0);
  EXPECT_LT(last->live.lod_ms, last->live.snapshot_ms + 1e-9);
  // The last frame from the pyramid against the exact path over the snapshot's points.
  const Profile f2 = load_profile(test::source_dir() + "/config/profiles/F2.yaml");
  const GazeRay ray{last->camera.translation(), Eigen::Vector3d(0, -0.3, -1).normalized()};
  Foveator exact;
  LodSelector lod;
  const std::size_t e = exact.run(last->points, ray, f2).points_out(), l = lod.run(*last->lod, ray, f2).points_out();
  ASSERT_GT(e, 1000u);
  EXPECT_NEAR(static_cast<double>(l) / static_cast<double>(e), 1.0, 0.10) << "exact " << e << " lod " << l;
  // Without lod the snapshots carry none.
  fus::FusionMapSource plain(cap::make_source(synthetic(2, false)), fus::FusionConfig{});
  wait_finished(plain);
  ASSERT_TRUE(plain.latest());
  EXPECT_FALSE(plain.latest()->lod);
  EXPECT_EQ(plain.latest()->live.lod_ms, 0.0);
}

TEST(FusionMapSource, CellVersionsArePublishedOnlyWhenAskedForAndFollowEachSnapshot) {
  // stream.rate_control: auto: each snapshot carries the version its coarse cells last changed in
  // (per-region reuse); without it the snapshots carry none (it reads every point of the map).
  fus::FusionMapSource live(cap::make_source(synthetic(8, false)), fus::FusionConfig{}, {.cell_versions = true});
  std::uint64_t last_version = 0, seen = 0;
  while (!live.finished()) {
    if (auto s = live.latest(); s && s->version != last_version) {
      last_version = s->version, ++seen;
      ASSERT_TRUE(s->cells) << "version " << s->version;
      EXPECT_EQ(s->cells->version(), s->version);
    }
    std::this_thread::sleep_for(1ms);
  }
  ASSERT_TRUE(live.error().empty()) << live.error();
  EXPECT_GE(seen, 1u);
  ASSERT_TRUE(live.latest() && live.latest()->cells);
  fus::FusionMapSource plain(cap::make_source(synthetic(2, false)), fus::FusionConfig{});
  wait_finished(plain);
  ASSERT_TRUE(plain.latest());
  EXPECT_FALSE(plain.latest()->cells);
}

TEST(FusionMapSource, ClientReceivesTheLiveMapSampledFromItsPyramidOverLoopback) {
  // Every frame is fused (no skipping), so the map the client sees does not depend on the machine's
  // load: with frames skipped under load only a few fused and the map stayed under 1,000 points.
  spdlog::set_level(spdlog::level::warn);
  auto live = std::make_shared<fus::FusionMapSource>(cap::make_source(synthetic(30, true)), fus::FusionConfig{},
                                                     fus::LiveMapOptions{.skip_when_behind = false, .lod = true});
  server::ServerConfig sc = loopback_server(18710);
  sc.sampling = "lod";
  auto srv = std::make_unique<server::Server>(sc, live);
  std::thread thread([&] { srv->run(false); });
  const client::ClientConfig cc = loopback_client(18710, "F2");
  std::vector<std::size_t> points;
  double lod_ms = -1;
  for (int round = 0; round < 60 && !live->finished(); ++round) {
    client::Client c(cc, std::make_unique<FixedGaze>(Eigen::Vector3d(0, -0.3, -1)));
    c.set_frame_callback([&](const client::FrameOut& f) { points.push_back(f.points); });
    c.set_stats_callback([&](const std::string& line) {
      const auto j = nlohmann::json::parse(line, nullptr, false);
      if (j.is_object() && j.contains("live_map") && j["live_map"].is_object())
        lod_ms = j["live_map"]["stages_ms"].value("lod", -1.0);
    });
    const auto sum = c.run(false);
    EXPECT_TRUE(sum.fatal_error.empty()) << sum.fatal_error;
  }
  srv->stop();
  thread.join();
  ASSERT_TRUE(live->error().empty()) << live->error();
  ASSERT_GE(points.size(), 10u);
  EXPECT_GT(*std::max_element(points.begin(), points.end()), 1000u);
  EXPECT_GT(lod_ms, 0.0) << "the server's live-map statistics carry the pyramid's update time";
}

}  // namespace
}  // namespace fovea
