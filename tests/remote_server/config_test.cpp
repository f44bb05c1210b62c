#include "fovea/server/config.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "fovea/common/error.hpp"
#include "fovea_test_data.hpp"

namespace fovea::server {
namespace {

namespace fs = std::filesystem;

std::string error_of(const std::string& path, const std::vector<std::string>& overrides = {}) {
  try {
    load_server_config(path, overrides);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(ServerConfig, ShippedFileParsesToTheDefaults) {
  const std::string path = test::source_dir() + "/config/server.yaml";
  const ServerConfig c = load_server_config(path, {});
  const ServerConfig d;
  EXPECT_EQ(c.port, d.port);
  EXPECT_EQ(c.max_regions, d.max_regions);
  EXPECT_EQ(c.profile, "F2");
  EXPECT_EQ(c.frame_rate_hz, d.frame_rate_hz);
  EXPECT_EQ(fs::path(c.profiles_dir), fs::path(test::source_dir()) / "config" / "profiles");
  EXPECT_TRUE(fs::is_directory(c.profiles_dir));
  EXPECT_FALSE(describe(c).empty());
}

TEST(ServerConfig, WithoutAKeyOnlyLoopbackUnlessExplicitlyAllowed) {
  const ServerConfig shipped = load_server_config(test::source_dir() + "/config/server.yaml", {});
  EXPECT_EQ(shipped.listen_address, "127.0.0.1");
  EXPECT_EQ(ServerConfig{}.listen_address, "127.0.0.1");
  EXPECT_FALSE(shipped.allow_unauthenticated_remote);
  EXPECT_NE(security_summary(shipped).find("loopback (127.0.0.1) only"), std::string::npos);
  EXPECT_TRUE(is_loopback_address("localhost"));
  // A listen address is an IP address (the socket binds to it): a name is refused, naming the key.
  EXPECT_NE(error_of("", {"server.listen_address=localhost"}).find("server.listen_address"), std::string::npos);
  EXPECT_NE(error_of("", {"server.listen_address=127.0.0.1.5"}).find("not an IPv4 or IPv6 address"), std::string::npos);
  EXPECT_FALSE(is_loopback_address("127.0.0.1.5"));
  for (const char* loopback : {"127.0.0.1", "127.1.2.3", "::1"}) {
    EXPECT_TRUE(is_loopback_address(loopback)) << loopback;
    EXPECT_EQ(error_of("", {std::string("server.listen_address=") + loopback}), "") << loopback;
  }
  for (const char* open : {"0.0.0.0", "192.168.1.10", "128.0.0.1"}) {
    EXPECT_FALSE(is_loopback_address(open)) << open;
    const std::string e = error_of("", {std::string("server.listen_address=") + open});
    EXPECT_NE(e.find("listen_address"), std::string::npos) << e;
    EXPECT_NE(e.find("allow_unauthenticated_remote"), std::string::npos) << e;
  }
  const ServerConfig allowed = load_server_config("", {"server.listen_address=0.0.0.0", "server.allow_unauthenticated_remote=true"});
  EXPECT_NE(security_summary(allowed).find("anyone"), std::string::npos);
  const ServerConfig keyed = load_server_config("", {"server.listen_address=0.0.0.0", "server.auth_key_file=/k"});
  EXPECT_EQ(keyed.listen_address, "0.0.0.0");
  EXPECT_NE(security_summary(keyed).find("pre-shared key /k"), std::string::npos);
  EXPECT_NE(error_of("", {"pipeline.progress_interval_s=-1"}).find("progress_interval_s"), std::string::npos);
}

TEST(ServerConfig, OverridesWinAndAreValidated) {
  const ServerConfig c = load_server_config("", {"server.port=50000", "pipeline.profile=F3", "pipeline.frame_rate_hz=15"});
  EXPECT_EQ(c.port, 50000);
  EXPECT_EQ(c.profile, "F3");
  EXPECT_EQ(c.frame_rate_hz, 15);
  EXPECT_NE(error_of("", {"server.port=70000"}).find("'server.port'"), std::string::npos);
  EXPECT_NE(error_of("", {"pipeline.frame_rate_hz=-1"}).find("frame_rate_hz"), std::string::npos);
  EXPECT_NE(error_of("", {"port"}).find("--set"), std::string::npos);
}

// Issue 20: the sampling mode is a key of the table, exact by default.
TEST(ServerConfig, SamplingIsExactOrLod) {
  EXPECT_EQ(load_server_config("", {}).sampling, "exact");
  EXPECT_EQ(load_server_config("", {"pipeline.sampling=lod"}).sampling, "lod");
  EXPECT_NE(error_of("", {"pipeline.sampling=fast"}).find("'pipeline.sampling' must be one of exact, lod"), std::string::npos)
      << error_of("", {"pipeline.sampling=fast"});
}

// Issue 20, parts: the part cache's budget (0 = off) and its smallest part, from the file and --set;
// a negative or non-numeric value is refused naming the key.
TEST(ServerConfig, PartCacheKeys) {
  EXPECT_EQ(load_server_config("", {}).part_cache_mb, 0u) << "off unless asked";
  EXPECT_EQ(load_server_config("", {}).part_min_points, 1024u);
  EXPECT_EQ(load_server_config("", {"pipeline.part_cache_mb=0"}).part_cache_mb, 0u);
  EXPECT_EQ(load_server_config("", {"pipeline.part_cache_mb=256", "pipeline.part_min_points=512"}).part_cache_mb, 256u);
  EXPECT_EQ(load_server_config("", {"pipeline.part_min_points=512"}).part_min_points, 512u);
  EXPECT_EQ(load_server_config(test::source_dir() + "/config/server.yaml", {}).part_cache_mb, 0u);
  for (const char* bad : {"-1", "lots", "1.5", "65537"}) {
    const std::string e = error_of("", {std::string("pipeline.part_cache_mb=") + bad});
    EXPECT_NE(e.find("'pipeline.part_cache_mb'"), std::string::npos) << bad << ": " << e;
  }
  for (const char* bad : {"0", "-4096", "many"}) {
    const std::string e = error_of("", {std::string("pipeline.part_min_points=") + bad});
    EXPECT_NE(e.find("'pipeline.part_min_points'"), std::string::npos) << bad << ": " << e;
  }
  const fs::path p = fs::temp_directory_path() / ("server_parts_" + std::to_string(::getpid()) + ".yaml");
  std::ofstream(p) << "pipeline:\n  part_cache_mb: -64\n";
  const std::string e = error_of(p.string());
  EXPECT_NE(e.find(p.string()), std::string::npos) << e;
  EXPECT_NE(e.find("'pipeline.part_cache_mb'"), std::string::npos) << e;
  fs::remove(p);
}

// Issue 13: a bad listen address used to surface as "internal error: Invalid argument" at bind.
TEST(ServerConfig, ListenAddressLogLevelAndHardeningKeysAreValidated) {
  EXPECT_NE(error_of("", {"server.listen_address=not-an-ip"}).find("'server.listen_address'"), std::string::npos)
      << error_of("", {"server.listen_address=not-an-ip"});
  EXPECT_EQ(load_server_config("", {"server.listen_address=::1"}).listen_address, "::1");
  EXPECT_NE(error_of("", {"logging.level=bogus"}).find("'logging.level'"), std::string::npos);
  EXPECT_NE(error_of("", {"server.max_eye_distance_m=0"}).find("max_eye_distance_m"), std::string::npos);
  EXPECT_NE(error_of("", {"server.idle_timeout_s=-1"}).find("idle_timeout_s"), std::string::npos);
  EXPECT_EQ(load_server_config("", {}).max_eye_distance_m, 1000.0);
}

// The streams' congestion control is tried at start: a name the kernel refuses is one error naming
// the key; reno is always allowed.
TEST(ServerConfig, TcpCongestionIsOneTheKernelAllows) {
  const std::string e = error_of("", {"server.tcp_congestion=no-such-cc"});
  EXPECT_NE(e.find("'server.tcp_congestion'"), std::string::npos) << e;
  EXPECT_NE(e.find("no-such-cc"), std::string::npos) << e;
  EXPECT_EQ(load_server_config("", {"server.tcp_congestion=reno"}).tcp_congestion, "reno");
  EXPECT_EQ(load_server_config("", {}).tcp_congestion, "");
}

bool has_line(const std::vector<std::string>& lines, const std::string& line) {
  return std::find(lines.begin(), lines.end(), line) != lines.end();
}

// Issue 15: the fusion: keys are rows of the key table: read from the file and --set alike, every one
// in the start-up log of a live map and in --help-config, with the ranges the fusion code relies on.
TEST(ServerConfig, FusionKeysAreInTheTable) {
  const ServerConfig c = load_server_config(
      "", {"fusion.scale=3", "fusion.index_supersample=2", "fusion.threads=1", "fusion.track=icp", "fusion.max_surfels=1000",
           "fusion.merge_normal_deg=20", "fusion.on_loss=reset", "fusion.depth_edge_jump_m=0.07"});
  EXPECT_EQ(c.fusion.scale, 3);
  EXPECT_EQ(c.fusion.index_supersample, 2);
  EXPECT_EQ(c.fusion.threads, 1);
  EXPECT_EQ(c.fusion.track, "icp");
  EXPECT_EQ(c.fusion.max_surfels, 1000u);
  EXPECT_EQ(c.fusion.merge_normal_deg, 20);
  EXPECT_EQ(c.fusion.on_loss, "reset");
  EXPECT_EQ(load_server_config("", {}).fusion.max_surfels, fusion::FusionConfig{}.max_surfels);
  const std::vector<std::string> live = describe(c);
  for (const char* line : {"fusion.scale: 3", "fusion.index_supersample: 2", "fusion.merge_normal_deg: 20",
                           "fusion.depth_edge_jump_m: 0.07", "fusion.on_loss: reset", "fusion.max_depth_m: 3.5"})
    EXPECT_TRUE(has_line(live, line)) << line;
  // A static map: no live map, no fusion: lines.
  for (const std::string& line : describe(load_server_config("", {"map.path=/m.pcd", "fusion.scale=3"})))
    EXPECT_NE(line.rfind("fusion.", 0), 0u) << line;
  const std::string help = config_help();
  for (const char* line : {"  fusion.threads (threads, 1..64): ", "  fusion.scale (1..4): ", "  fusion.track (one of gt, icp): ",
                           "  fusion.max_depth_m (m, > min_depth_m): ", "  fusion.association_normal_deg (deg, (0, 90)): ",
                           "  fusion.max_surfels (surfels, 1..100000000): "})
    EXPECT_NE(help.find(line), std::string::npos) << line;
  EXPECT_EQ(help.find("raycaster_rate_hz"), std::string::npos);
}

TEST(ServerConfig, BadFusionKeysNameTheKey) {
  struct Case {
    const char* set;
    const char* error;
  };
  const Case cases[] = {
      {"fusion.threads=0", "--set: key 'fusion.threads' must be in 1..64"},
      {"fusion.threads=many", "--set: key 'fusion.threads' has the wrong type"},
      {"fusion.max_surfels=0", "--set: key 'fusion.max_surfels' must be in 1..100000000"},
      {"fusion.scale=5", "--set: key 'fusion.scale' must be in 1..4"},
      {"fusion.index_supersample=9", "--set: key 'fusion.index_supersample' must be in 1..8"},
      {"fusion.normal_radius_px=0", "--set: key 'fusion.normal_radius_px' must be in 1..8"},
      {"fusion.track=magic", "--set: key 'fusion.track' must be one of gt, icp"},
      {"fusion.on_loss=panic", "--set: key 'fusion.on_loss' must be one of relocalize, reset"},
      {"fusion.association_distance_m=0", "--set: key 'fusion.association_distance_m' must be > 0"},
      {"fusion.free_space_penalty=-1", "--set: key 'fusion.free_space_penalty' must be > 0"},
      {"fusion.association_normal_deg=90", "--set: key 'fusion.association_normal_deg' must be in (0, 90)"},
      {"fusion.merge_normal_deg=0", "--set: key 'fusion.merge_normal_deg' must be in (0, 90)"},
      {"fusion.min_depth_m=-0.1", "--set: key 'fusion.min_depth_m' must be >= 0"},
      {"fusion.max_depth_m=0.2", "--set: key 'fusion.max_depth_m' must be > fusion.min_depth_m (0.3)"},
      {"fusion.min_depth_m=4", "--set: key 'fusion.max_depth_m' must be > fusion.min_depth_m (4)"},
      {"fusion.bogus=1", "--set: unknown key 'fusion.bogus'"},
  };
  for (const Case& c : cases) EXPECT_EQ(error_of("", {c.set}), c.error) << c.set;
  EXPECT_EQ(error_of("", {"fusion.min_depth_m=4", "fusion.max_depth_m=5"}), "");
}

// fusion.raycaster_rate_hz meant "ray-caster rebuilds per second"; the caster now follows every
// frame, so the key is ignored (existing configuration files still load) but must still be a number.
TEST(ServerConfig, ObsoleteRaycasterRateKeyStillLoads) {
  const fs::path p = fs::temp_directory_path() / ("server_fusion_" + std::to_string(::getpid()) + ".yaml");
  std::ofstream(p) << "fusion:\n  raycaster_rate_hz: 2\n  track: icp\n";
  EXPECT_EQ(load_server_config(p.string(), {}).fusion.track, "icp");
  for (const std::string& line : describe(load_server_config(p.string(), {})))
    EXPECT_EQ(line.find("raycaster_rate_hz"), std::string::npos) << line;
  std::ofstream(p) << "fusion:\n  raycaster_rate_hz: often\n";
  EXPECT_EQ(error_of(p.string()), p.string() + ": key 'fusion.raycaster_rate_hz' has the wrong type");
  fs::remove(p);
}

TEST(ServerConfig, UnknownKeysAndWrongTypesNameTheFileAndKey) {
  const fs::path p = fs::temp_directory_path() / ("server_" + std::to_string(::getpid()) + ".yaml");
  std::ofstream(p) << "server:\n  prot: 1\n";
  EXPECT_EQ(error_of(p.string()), p.string() + ": unknown key 'server.prot'");
  std::ofstream(p) << "pipeline:\n  encode_threads: many\n";
  EXPECT_EQ(error_of(p.string()), p.string() + ": key 'pipeline.encode_threads' has the wrong type");
  std::ofstream(p) << "colour: blue\n";
  EXPECT_EQ(error_of(p.string()), p.string() + ": unknown key 'colour'");
  fs::remove(p);
  EXPECT_NE(error_of("/nonexistent/server.yaml").find("not found"), std::string::npos);
}

}  // namespace
}  // namespace fovea::server
