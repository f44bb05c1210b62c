#include "fovea/server/config.hpp"

#include <gtest/gtest.h>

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
