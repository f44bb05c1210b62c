// Writes a large test map: a cloud repeated on an N × N grid in the x–z plane (tile_cloud), as a
// binary PCD. scripts/bench_stream.sh --tiles N runs it.
//   fovea_tile_map IN.pcd|IN.ply N OUT.pcd
#include <charconv>
#include <cstdio>
#include <exception>
#include <string>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/cloud_tiles.hpp"
#include "fovea/common/error.hpp"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: fovea_tile_map IN.pcd|IN.ply N OUT.pcd   (N x N copies, N in 1..64)\n");
    return 2;
  }
  int n = 0;
  const std::string ns = argv[2];
  const auto [end, ec] = std::from_chars(ns.data(), ns.data() + ns.size(), n);
  if (ec != std::errc{} || end != ns.data() + ns.size() || n < 1 || n > 64) {
    std::fprintf(stderr, "fovea_tile_map: N must be an integer in 1..64, got '%s'\n", argv[2]);
    return 2;
  }
  try {
    const fovea::Cloud cloud = fovea::load_cloud(argv[1]);
    const fovea::Cloud tiled = fovea::tile_cloud(cloud, n, n);
    fovea::save_pcd(argv[3], tiled);
    std::printf("fovea_tile_map: %s: %zu points (%d x %d copies of %zu)\n", argv[3], tiled.size(), n, n, cloud.size());
  } catch (const fovea::InputError& e) {
    std::fprintf(stderr, "fovea_tile_map: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fovea_tile_map: %s\n", e.what());
    return 1;
  }
  return 0;
}
