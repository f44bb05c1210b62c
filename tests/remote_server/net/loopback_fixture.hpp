#pragma once
// What the loopback tests share: the real server on a thread of the test process, a gaze that
// never moves, and the office1 map.
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <thread>

#include <spdlog/spdlog.h>

#include "fovea/client/net/client.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/server/net/server.hpp"
#include "fovea_test_data.hpp"

namespace fovea::test {

/// A gaze that never moves: the head at the map origin, looking at `target_O` (map frame, m).
class FixedGaze final : public client::GazeSource {
 public:
  explicit FixedGaze(Eigen::Vector3d target_O) { g_.direction = frames::dir_U_from_O(target_O.normalized()); }
  std::optional<client::Gaze> at(double) override { return g_; }
  double rate_hz() const override { return 120; }
  std::string describe() const override { return "fixed"; }

 private:
  client::Gaze g_;
};

struct RunningServer {
  RunningServer(server::ServerConfig cfg, std::shared_ptr<server::MapSource> map, bool handle_signals = false)
      : srv(std::make_unique<server::Server>(std::move(cfg), std::move(map))),
        thread([this, handle_signals] { srv->run(handle_signals); }) {}
  ~RunningServer() {
    srv->stop();
    thread.join();
  }
  std::unique_ptr<server::Server> srv;
  std::thread thread;
};

/// A server on 127.0.0.1:`port` with the repository's profiles and a 2 s handshake timeout.
inline server::ServerConfig loopback_server_config(std::uint16_t port) {
  server::ServerConfig c;
  c.listen_address = "127.0.0.1";
  c.port = port;
  c.profiles_dir = source_dir() + "/config/profiles";
  c.handshake_timeout_s = 2;
  return c;
}

/// A client of 127.0.0.1:`port` for `duration_s`, one decoder thread, the default reconnect backoff.
inline client::ClientConfig loopback_client_config(std::uint16_t port, double duration_s) {
  client::ClientConfig c;
  c.server = "127.0.0.1:" + std::to_string(port);
  c.duration_s = duration_s;
  c.decode_threads = 1;
  return c;
}

/// A key file (mode 600) in the temp directory, named after `name` and the process.
inline std::filesystem::path write_key(const std::string& name, const std::string& key) {
  const std::filesystem::path p = std::filesystem::temp_directory_path() / (name + std::to_string(::getpid()) + ".key");
  std::ofstream(p) << key << "\n";
  std::filesystem::permissions(p, std::filesystem::perms::owner_read | std::filesystem::perms::owner_write);
  return p;
}

/// The office1 map (loaded once per process), with its multi-resolution map when `lod`
/// (pipeline.sampling lod), or nullptr when the data is missing.
inline std::shared_ptr<server::MapSource> office_map(bool lod = false) {
  const std::string path = data_dir() + "/pcl/office1.pcd";
  if (!std::filesystem::exists(path)) return nullptr;
  static std::shared_ptr<server::MapSource> maps[2];
  if (!maps[lod]) maps[lod] = std::make_shared<server::StaticMapSource>(path, 0.005f, lod);
  return maps[lod];
}

/// A loopback test over the office1 map (map_): skipped without the data, failed when
/// FOVEA_REQUIRE_DATA is set.
class OfficeMapTest : public ::testing::Test {
 protected:
  void SetUp() override {
    spdlog::set_level(spdlog::level::warn);
    map_ = office_map();
    if (!map_) {
      if (data_required()) FAIL() << "required test data missing: office1.pcd";
      GTEST_SKIP() << "test data missing: office1.pcd";
    }
  }
  std::shared_ptr<server::MapSource> map_;
};

}  // namespace fovea::test
