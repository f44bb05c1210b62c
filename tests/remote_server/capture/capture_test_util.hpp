#pragma once
// Helpers of the capture tests: temporary directories and small synthetic fixtures.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::capture::test {

/// A fresh directory under the system temp dir, removed with everything in it at scope exit.
class TempDir {
 public:
  TempDir() {
    const auto base = std::filesystem::temp_directory_path();
    std::random_device rd;
    for (int i = 0;; ++i) {
      path_ = base / ("fovea_capture_" + std::to_string(::getpid()) + "_" + std::to_string(rd()));
      if (std::filesystem::create_directory(path_)) break;
    }
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string str() const { return path_.string(); }
  std::string operator/(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

/// Synthetic source options for fixtures: small images, one thread, a bounded sequence.
inline synth::SyntheticOptions small_synthetic(const std::string& scene = "living_room", std::uint64_t frames = 5,
                                               bool noise = true, int width = 160, int height = 120) {
  synth::SyntheticOptions o;
  o.scene = scene;
  o.frames = frames;
  o.noise.enabled = noise;
  o.threads = 1;
  o.intrinsics.width = width;
  o.intrinsics.height = height;
  o.intrinsics.fx = o.intrinsics.fy = 525.0 * width / 640.0;
  o.intrinsics.cx = (width - 1) / 2.0;
  o.intrinsics.cy = (height - 1) / 2.0;
  return o;
}

inline void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

inline std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// Runs `f` and returns the InputError message it throws ("" when it throws none).
template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

}  // namespace fovea::server::capture::test
