// The `source:` section of server.yaml, command-line overrides, the factory and its wrappers.
#include "fovea/server/capture/source_config.hpp"

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <chrono>
#include <thread>

#include "capture_test_util.hpp"
#include "fovea/server/capture/datasets.hpp"
#include "fovea_test_data.hpp"

namespace fovea::server::capture {
namespace {

using test::error_of;

SourceConfig parse(const std::string& yaml) { return parse_source_config(YAML::Load(yaml)["source"], "server.yaml"); }

TEST(SourceConfig, ExampleFileHoldsTheDefaults) {
  const SourceConfig c = load_source_config(fovea::test::source_dir() + "/config/server.yaml");
  const SourceConfig d;
  EXPECT_EQ(c.type, d.type);
  EXPECT_EQ(c.path, d.path);
  EXPECT_EQ(c.rate_hz, d.rate_hz);
  EXPECT_EQ(c.realtime, d.realtime);
  EXPECT_EQ(c.loop, d.loop);
  EXPECT_EQ(c.depth_scale, d.depth_scale);
  EXPECT_EQ(c.dataset_up_axis, d.dataset_up_axis);
  EXPECT_EQ(c.width, d.width);
  EXPECT_EQ(c.height, d.height);
  EXPECT_EQ(c.skip_bad_frames, d.skip_bad_frames);
  EXPECT_EQ(c.tum_max_time_difference_s, d.tum_max_time_difference_s);
  EXPECT_EQ(c.decode_threads, d.decode_threads);
  EXPECT_TRUE(c.intrinsics.empty());
  EXPECT_EQ(c.synthetic.scene, d.synthetic.scene);
  EXPECT_EQ(c.synthetic.seed, d.synthetic.seed);
  EXPECT_EQ(c.synthetic.noise, d.synthetic.noise);
  EXPECT_EQ(c.synthetic.frames, d.synthetic.frames);
  EXPECT_EQ(c.synthetic.threads, d.synthetic.threads);
  EXPECT_EQ(c.synthetic.trajectory_period_s, d.synthetic.trajectory_period_s);
}

TEST(SourceConfig, ParsesEveryKey) {
  const SourceConfig c = parse(R"(
source:
  type: tum
  path: /data/fr1_desk
  rate_hz: 15
  realtime: false
  loop: true
  depth_scale: 5000
  dataset_up_axis: z
  width: 320
  height: 240
  skip_bad_frames: true
  tum_max_time_difference_s: 0.01
  decode_threads: 1
  intrinsics: {fx: 517.3, cy: 249.7, k1: 0.26}
  synthetic: {scene: office, seed: 7, noise: false, frames: 90, threads: 1, trajectory_period_s: 12}
)");
  EXPECT_EQ(c.type, "tum");
  EXPECT_EQ(c.path, "/data/fr1_desk");
  EXPECT_EQ(c.rate_hz, 15);
  EXPECT_FALSE(c.realtime);
  EXPECT_TRUE(c.loop);
  EXPECT_EQ(c.depth_scale, 5000);
  EXPECT_EQ(c.dataset_up_axis, "z");
  EXPECT_EQ(c.width, 320);
  EXPECT_TRUE(c.skip_bad_frames);
  EXPECT_EQ(c.tum_max_time_difference_s, 0.01);
  EXPECT_EQ(c.decode_threads, 1);
  EXPECT_EQ(*c.intrinsics.fx, 517.3);
  EXPECT_EQ(*c.intrinsics.cy, 249.7);
  EXPECT_EQ(*c.intrinsics.k1, 0.26);
  EXPECT_FALSE(c.intrinsics.fy);
  EXPECT_EQ(c.synthetic.scene, "office");
  EXPECT_EQ(c.synthetic.seed, 7u);
  EXPECT_FALSE(c.synthetic.noise);
  EXPECT_EQ(c.synthetic.frames, 90u);
  EXPECT_EQ(c.synthetic.threads, 1);
  EXPECT_EQ(c.synthetic.trajectory_period_s, 12);
  EXPECT_NE(describe(c).find("source.type = tum"), std::string::npos);
  EXPECT_NE(describe(c).find("fx=517.3"), std::string::npos);
  // No section at all: the defaults.
  EXPECT_EQ(parse("other: 1\n").type, "synthetic");
}

TEST(SourceConfig, BadKeysTypesAndRangesNameFileAndKey) {
  struct Case {
    const char* yaml;
    const char* message;
  } cases[] = {
      {"source: {colour: red}", "server.yaml: unknown key 'source.colour'"},
      {"source: {synthetic: {scene: office, sky: blue}}", "server.yaml: unknown key 'source.synthetic.sky'"},
      {"source: {intrinsics: {f: 500}}", "server.yaml: unknown key 'source.intrinsics.f'"},
      {"source: {rate_hz: fast}", "server.yaml: key 'source.rate_hz' has the wrong type"},
      {"source: {loop: [1, 2]}", "server.yaml: key 'source.loop' has the wrong type"},
      {"source: {synthetic: {frames: -3}}", "key 'source.synthetic.frames' has the wrong type"},
      {"source: {rate_hz: -1}", "server.yaml: key 'source.rate_hz' must be in (0, 1000]"},
      {"source: {type: kinect}", "key 'source.type' is 'kinect', not one of"},
      {"source: {synthetic: {scene: garden}}", "key 'source.synthetic.scene' is 'garden'"},
      {"source: {synthetic: {threads: 0}}", "key 'source.synthetic.threads' must be in 1..64"},
      {"source: {width: 0}", "key 'source.width' must be in 1..16384"},
      {"source: {decode_threads: 0}", "key 'source.decode_threads' must be in 1..16"},
      {"source: {depth_scale: -1000}", "key 'source.depth_scale' must be >= 0"},
      {"source: {dataset_up_axis: x}", "key 'source.dataset_up_axis' is 'x'"},
      {"source: {intrinsics: {fx: 0}}", "key 'source.intrinsics.fx' must be > 0"},
      {"source: [1, 2]", "server.yaml: key 'source' must be a mapping"},
  };
  for (const Case& c : cases) {
    const std::string e = error_of([&] { parse(c.yaml); });
    EXPECT_NE(e.find(c.message), std::string::npos) << c.yaml << " gave: '" << e << "'";
  }
}

TEST(SourceConfig, FileErrorsNameTheFile) {
  test::TempDir dir;
  EXPECT_NE(error_of([&] { load_source_config(dir / "none.yaml"); }).find("none.yaml: config file not found"),
            std::string::npos);
  test::write_file(dir / "bad.yaml", "source: {type: [\n");
  EXPECT_NE(error_of([&] { load_source_config(dir / "bad.yaml"); }).find("bad.yaml: invalid YAML"), std::string::npos);
  test::write_file(dir / "k.yaml", "source:\n  typ: frames\n");
  EXPECT_NE(error_of([&] { load_source_config(dir / "k.yaml"); }).find("k.yaml: unknown key 'source.typ'"),
            std::string::npos);
}

TEST(SourceConfig, CommandLineOverrides) {
  SourceConfig c;
  apply_overrides(c, {std::string("frames"), std::string("/data/redkitchen"), std::nullopt});
  EXPECT_EQ(c.type, "frames");
  EXPECT_EQ(c.path, "/data/redkitchen");
  apply_overrides(c, {std::nullopt, std::nullopt, std::string("balloon")});
  EXPECT_EQ(c.synthetic.scene, "balloon");
  EXPECT_EQ(c.type, "frames");
  EXPECT_NE(error_of([&] {
              apply_overrides(c, {std::string("webcam"), {}, {}});
            }).find("--source: unknown source type 'webcam'"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              apply_overrides(c, {{}, {}, std::string("moon")});
            }).find("--scene: unknown synthetic scene"),
            std::string::npos);
}

TEST(MakeSource, BuildsEachTypeOrSaysWhyNot) {
  SourceConfig c;
  c.realtime = false;
  c.width = 64;
  c.height = 48;
  c.synthetic.frames = 2;
  c.synthetic.threads = 1;
  auto s = make_source(c);
  EXPECT_EQ(s->info().type, "synthetic");
  EXPECT_EQ(s->info().intrinsics.width, 64);
  EXPECT_DOUBLE_EQ(s->info().intrinsics.cx, 31.5);
  c.type = "frames";
  EXPECT_NE(error_of([&] { make_source(c); }).find("source.path: required for source type 'frames'"),
            std::string::npos);
  c.path = "/nonexistent/ds";
  for (const char* t : {"frames", "tum"}) {
    c.type = t;
    EXPECT_NE(error_of([&] { make_source(c); }).find("/nonexistent/ds: no such directory"), std::string::npos) << t;
  }
  c.type = "klg";
  EXPECT_NE(error_of([&] { make_source(c); }).find("/nonexistent/ds: no such file"), std::string::npos);
}

TEST(MakeSource, LoopRepeatsWithIncreasingTimestamps) {
  SourceConfig c;
  c.realtime = false;
  c.loop = true;
  c.width = 40;
  c.height = 30;
  c.synthetic.frames = 3;
  c.synthetic.threads = 1;
  auto s = make_source(c);
  EXPECT_FALSE(s->info().frame_count) << "a looping source has no end";
  std::vector<Frame> got;
  for (int i = 0; i < 7; ++i) {
    auto f = s->next();
    ASSERT_TRUE(f);
    got.push_back(std::move(*f));
  }
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].index, i);
    if (i > 0) {
      EXPECT_GT(got[i].timestamp_ns, got[i - 1].timestamp_ns);
    }
    EXPECT_EQ(got[i].depth_m, got[i % 3].depth_m) << "pass 2 repeats pass 1";
  }
  // One period after the last frame of the first pass.
  EXPECT_EQ(got[3].timestamp_ns - got[2].timestamp_ns, 33333333);
}

TEST(MakeSource, RealtimePacingDropsTheFramesDueWhileTheCallerWasBusy) {
  SourceConfig c;
  c.realtime = true;
  c.rate_hz = 50;  // 20 ms a frame
  c.width = 40;
  c.height = 30;
  c.synthetic.threads = 1;
  auto s = make_source(c);
  EXPECT_TRUE(s->drop_late_frames(true));
  Frame f;
  ASSERT_TRUE(s->read(f));
  EXPECT_EQ(f.index, 0u);
  EXPECT_EQ(s->last_dropped(), 0u);
  std::uint64_t last = f.index, dropped = 0;
  // A caller that keeps up gets every frame at its pace.
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(s->read(f));
    EXPECT_EQ(f.index, last + 1 + s->last_dropped());
    dropped += s->last_dropped();
    last = f.index;
  }
  EXPECT_LE(dropped, 2u) << "a 40x30 frame renders in well under 20 ms";
  // A caller busy for 150 ms (7.5 frames) gets the newest frame due, the ones before it dropped.
  std::this_thread::sleep_for(std::chrono::milliseconds(150));
  ASSERT_TRUE(s->read(f));
  EXPECT_GE(s->last_dropped(), 5u);
  EXPECT_LE(s->last_dropped(), 30u);
  EXPECT_EQ(f.index, last + 1 + s->last_dropped()) << "frames keep their order, the dropped ones are counted";
  EXPECT_EQ(f.timestamp_ns, static_cast<std::int64_t>(f.index) * 20000000);
  // A finite source's last frame is the newest: it is never dropped.
  c.synthetic.frames = last + 3;
  auto fin = make_source(c);
  ASSERT_TRUE(fin->drop_late_frames(true));
  ASSERT_TRUE(fin->read(f));
  std::this_thread::sleep_for(std::chrono::milliseconds(150));
  ASSERT_TRUE(fin->read(f));
  EXPECT_EQ(f.index, last + 2) << "the frames before the last one dropped";
  EXPECT_EQ(fin->last_dropped(), last + 1);
  EXPECT_FALSE(fin->read(f));
  c.synthetic.frames = 0;
  // Without dropping (the default) and unpaced, every frame comes.
  for (bool realtime : {true, false}) {
    c.realtime = realtime;
    auto u = make_source(c);
    if (!realtime) {
      EXPECT_FALSE(u->drop_late_frames(true));
    }
    ASSERT_TRUE(u->read(f));
    std::this_thread::sleep_for(std::chrono::milliseconds(60));
    ASSERT_TRUE(u->read(f));
    EXPECT_EQ(f.index, 1u) << "realtime " << realtime;
    EXPECT_EQ(u->last_dropped(), 0u);
  }
}

TEST(MakeSource, SkipPassesOverSyntheticFramesWithoutRenderingThem) {
  SourceConfig c;
  c.realtime = false;
  c.width = 40;
  c.height = 30;
  c.synthetic.frames = 6;
  c.synthetic.threads = 1;
  auto s = make_source(c);
  auto ref = make_source(c);
  Frame f, r;
  EXPECT_EQ(s->skip(4), 4u);
  ASSERT_TRUE(s->read(f));
  for (int i = 0; i < 5; ++i) ASSERT_TRUE(ref->read(r));
  EXPECT_EQ(f.index, 4u);
  EXPECT_EQ(f.timestamp_ns, r.timestamp_ns);
  EXPECT_EQ(f.depth_m, r.depth_m);
  EXPECT_EQ(f.rgb, r.rgb);
  EXPECT_EQ(s->skip(5), 1u) << "one frame is left";
  EXPECT_FALSE(s->read(f));
}

}  // namespace
}  // namespace fovea::server::capture
