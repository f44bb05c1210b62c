#pragma once
// Test helper: the points of several clouds as one sorted multiset (position and colour), so that
// "every map point held once" is a comparison of two vectors.
#include <algorithm>
#include <tuple>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea::test {

using PointKey = std::tuple<float, float, float, int>;

inline std::vector<PointKey> sorted_points(const std::vector<const Cloud*>& clouds) {
  std::vector<PointKey> v;
  for (const Cloud* c : clouds)
    for (const Point& p : *c) v.emplace_back(p.x, p.y, p.z, p.r << 16 | p.g << 8 | p.b);
  std::sort(v.begin(), v.end());
  return v;
}

}  // namespace fovea::test
