#pragma once
// The benchmarks' synthetic room (6 × 2.7 × 5 m, map frame, metres): random 8 mm discs on its walls,
// floor and ceiling, facing inwards, drawn with an area-weighted choice of face. Shared by
// bench_fusion and bench_raycaster so that both measure the same room.
#include <Eigen/Core>
#include <iterator>
#include <random>

#include "fovea/server/gaze/raycaster.hpp"

namespace fovea::bench {

inline server::Disc room_disc(std::mt19937& rng) {
  static const float area[6] = {2.7f * 5, 2.7f * 5, 6 * 5, 6 * 5, 6 * 2.7f, 6 * 2.7f};
  std::uniform_real_distribution<float> x(-3, 3), y(0, 2.7f), z(-2.5f, 2.5f);
  std::discrete_distribution<int> face(std::begin(area), std::end(area));
  Eigen::Vector3f p(x(rng), y(rng), z(rng)), nrm;
  switch (face(rng)) {
    case 0: p.x() = -3, nrm = {1, 0, 0}; break;
    case 1: p.x() = 3, nrm = {-1, 0, 0}; break;
    case 2: p.y() = 0, nrm = {0, 1, 0}; break;
    case 3: p.y() = 2.7f, nrm = {0, -1, 0}; break;
    case 4: p.z() = -2.5f, nrm = {0, 0, 1}; break;
    default: p.z() = 2.5f, nrm = {0, 0, -1}; break;
  }
  return {p, nrm, 0.008f};
}

}  // namespace fovea::bench
