#pragma once
// office1 (the benchmarks' real map, 254,456 points) tiled n × n (tile_cloud), loaded once per n;
// exits with status 2 naming the file when the data is missing.
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/cloud_tiles.hpp"
#include "fovea_test_data.hpp"

namespace fovea::bench {

inline const Cloud& office1_tiled(int n, const char* bench) {
  static std::map<int, Cloud> maps;
  auto it = maps.find(n);
  if (it != maps.end()) return it->second;
  const std::string path = test::data_dir() + "/pcl/office1.pcd";
  if (!std::filesystem::exists(path)) {
    std::cerr << bench << ": missing " << path << "\n";
    std::exit(2);
  }
  return maps[n] = tile_cloud(load_cloud(path), n, n);
}

}  // namespace fovea::bench
