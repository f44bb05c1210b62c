#include "fovea/common/cloud_io.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>

#include "fovea/common/error.hpp"

namespace fovea {
namespace {

namespace fs = std::filesystem;

std::string error_of(const fs::path& p) {
  try {
    load_cloud(p.string());
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// Issue 13: a 135-byte PLY declaring 3e8 vertices took 15 s and 3.5 GB before its error.
TEST(CloudIo, APlyDeclaringMoreThanItHoldsFailsAtOnce) {
  const fs::path p = fs::temp_directory_path() / ("huge_" + std::to_string(::getpid()) + ".ply");
  std::ofstream(p, std::ios::binary) << "ply\nformat binary_little_endian 1.0\nelement vertex 300000000\n"
                                        "property float x\nproperty float y\nproperty float z\nend_header\n"
                                     << std::string(12, '\0');
  const auto t0 = std::chrono::steady_clock::now();
  const std::string e = error_of(p);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(e.find("truncated"), std::string::npos) << e;
  EXPECT_NE(e.find(p.string()), std::string::npos) << e;
  EXPECT_LT(s, 1.0);
  std::ofstream(p, std::ios::binary) << "ply\nformat ascii 1.0\nelement vertex 99999999999999999999999\n"
                                        "property float x\nend_header\n0\n";
  EXPECT_NE(error_of(p).find("bad count"), std::string::npos) << error_of(p);
  // What it declares, it holds: loads.
  std::ofstream(p, std::ios::binary) << "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                                        "property float z\nend_header\n0 0 1\n1 0 1";
  EXPECT_EQ(load_cloud(p.string()).size(), 2u);
  fs::remove(p);
}

}  // namespace
}  // namespace fovea
