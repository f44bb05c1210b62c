#pragma once
// Point types shared by every stage. Positions are in the map (OpenGL world) frame, metres.
#include <cstdint>
#include <vector>

namespace fovea {

/// One coloured point: position in metres (map frame), colour as 8-bit sRGB.
/// 16 bytes so that arrays of it stay aligned and cheap to copy.
struct Point {
  float x = 0.f, y = 0.f, z = 0.f;
  std::uint8_t r = 0, g = 0, b = 0, a = 255;
};
static_assert(sizeof(Point) == 16);

using Cloud = std::vector<Point>;

inline bool operator==(const Point& p, const Point& q) {
  return p.x == q.x && p.y == q.y && p.z == q.z && p.r == q.r && p.g == q.g && p.b == q.b;
}

}  // namespace fovea
