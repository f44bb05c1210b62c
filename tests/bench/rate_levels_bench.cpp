// Bytes per frame of each rate-control quality level (remote_server/include/fovea/server/rate/
// quality.hpp) on the office1 Kinect cloud (254,456 points), for F2 and F3: every region foveated
// with the level's profile and encoded with the level's codec, as the server's pipeline does.
// Grounds the level table's sampled_bytes_share (docs/RATE.md).
//
//   build/bin/bench_rate_levels [--data DIR]
// Gaze: eye at the camera, five directions into the scene (the view's centre and four off-centre).
// "per frame" counts the outer regions (inner eccentricity >= 18°) once every outer_period frames.
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/codec/codec.hpp"
#include "fovea/common/foveate.hpp"
#include "fovea/common/profile_io.hpp"
#include "fovea/server/rate/quality.hpp"
#include "fovea_test_data.hpp"

int main(int argc, char** argv) {
  std::string data = fovea::test::data_dir();
  for (int i = 1; i < argc; ++i)
    if (!std::strcmp(argv[i], "--data") && i + 1 < argc) data = argv[++i];
  const std::string path = data + "/pcl/office1.pcd";
  if (!std::filesystem::exists(path)) {
    std::cerr << "bench_rate_levels: missing " << path << "\n";
    return 2;
  }
  const fovea::Cloud map = fovea::load_cloud(path);
  const std::vector<Eigen::Vector3d> dirs{{0, 0, 1}, {0.1, 0.05, 1}, {-0.15, 0.1, 1}, {0.2, -0.1, 1}, {0, -0.2, 1}};
  std::printf("office1: %zu points, %zu gaze directions\n", map.size(), dirs.size());
  std::printf("| profile | level | voxel x | sampled colour bits | outer period | fovea B | sampled B (all regions) | B/frame | vs level 0 | sampled share | points/frame |\n");
  std::printf("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
  for (const char* name : {"F2", "F3"}) {
    const fovea::Profile base = fovea::load_profile(fovea::test::source_dir() + "/config/profiles/" + name + ".yaml");
    double level0_frame = 0, level0_sampled = 0;
    for (int level = 0; level <= fovea::rate::max_quality_level(); ++level) {
      const fovea::Profile p = fovea::rate::level_profile(base, level);
      const auto codec = fovea::codec::make_codec(p.codec, name);
      const fovea::rate::QualityLevel& q = fovea::rate::quality_levels()[level];
      double fovea_b = 0, sampled_b = 0, frame_b = 0, points = 0;
      fovea::Foveator foveator;
      for (const Eigen::Vector3d& d : dirs) {
        const fovea::FoveatedFrame& f = foveator.run(map, fovea::GazeRay{Eigen::Vector3d::Zero(), d}, p);
        for (std::size_t r = 0; r < f.regions.size(); ++r) {
          const fovea::FoveatedRegion& reg = f.regions[r];
          if (reg.points.empty()) continue;
          const double b = static_cast<double>(fovea::codec::encode(*codec, reg.points, {reg.voxel_size_m}).size());
          const bool outer = reg.spec->sampled && reg.spec->inner_deg >= fovea::rate::kOuterFromDeg;
          const double period = outer ? q.outer_period : 1;
          (reg.spec->sampled ? sampled_b : fovea_b) += b;
          frame_b += b / period;
          points += static_cast<double>(reg.points.size()) / period;
        }
      }
      const double n = static_cast<double>(dirs.size());
      fovea_b /= n, sampled_b /= n, frame_b /= n, points /= n;
      if (level == 0) level0_frame = frame_b, level0_sampled = sampled_b;
      std::printf("| %s | %d | %.1f | %d | %d | %.0f | %.0f | %.0f | %.2f | %.2f | %.0f |\n", name, level, q.voxel_scale,
                  q.sampled_color_bits ? q.sampled_color_bits : 6, q.outer_period, fovea_b, sampled_b, frame_b,
                  frame_b / level0_frame, sampled_b / level0_sampled, points);
    }
  }
  return 0;
}
