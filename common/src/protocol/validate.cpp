#include "fovea/common/protocol/validate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "fovea/common/frames.hpp"

namespace fovea::protocol {

std::optional<std::array<double, 3>> unit_direction(const std::array<double, 3>& d) {
  double m = 0;
  for (double v : d) {
    if (!std::isfinite(v)) return std::nullopt;
    m = std::max(m, std::abs(v));
  }
  if (!(m > 0)) return std::nullopt;
  // Scaled by the largest component, every component is in [-1, 1] and the squared norm in [1, 3]:
  // no overflow for 1e200, no underflow to zero for 1e-200.
  std::array<double, 3> s{d[0] / m, d[1] / m, d[2] / m};
  const double n = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
  for (double& v : s) v /= n;
  const double check = std::sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
  if (!std::isfinite(check) || std::abs(check - 1.0) > 1e-9) return std::nullopt;
  return s;
}

std::optional<std::string> check_gaze_values(const GazeSample& g) {
  for (double v : g.head_position_cm)
    if (!std::isfinite(v)) return "head position is not finite";
  double q2 = 0;
  for (double v : g.head_orientation_xyzw) {
    if (!std::isfinite(v)) return "head orientation is not finite";
    q2 += v * v;
  }
  if (!std::isfinite(q2)) return "head orientation is not a finite quaternion";
  if (!(q2 > 0)) return "head orientation is the zero quaternion";
  for (double v : g.gaze_direction)
    if (!std::isfinite(v)) return "gaze direction is not finite";
  if (std::all_of(g.gaze_direction.begin(), g.gaze_direction.end(), [](double v) { return v == 0; }))
    return "gaze direction is the zero vector";
  if (!unit_direction(g.gaze_direction)) return "gaze direction cannot be normalised";
  return std::nullopt;
}

std::optional<std::string> check_gaze(const GazeSample& g, const std::optional<MapBox>& box, double max_eye_distance_m) {
  if (auto why = check_gaze_values(g)) return why;
  const Eigen::Vector3d eye = frames::point_O_from_U({g.head_position_cm[0], g.head_position_cm[1], g.head_position_cm[2]});
  double d2 = 0;  // squared distance from the eye to the map's box (to its origin without one)
  for (int a = 0; a < 3; ++a) {
    const double lo = box ? box->min_m[a] : 0.0, hi = box ? box->max_m[a] : 0.0;
    const double out = eye[a] < lo ? lo - eye[a] : (eye[a] > hi ? eye[a] - hi : 0.0);
    d2 += out * out;
  }
  if (!(std::sqrt(d2) <= max_eye_distance_m)) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "head position is %.3g m from the map, more than server.max_eye_distance_m = %g",
                  std::sqrt(d2), max_eye_distance_m);
    return std::string(buf);
  }
  return std::nullopt;
}

std::string printable(const std::string& text, std::size_t max_chars) {
  std::string out;
  std::size_t shown = 0;
  for (unsigned char c : text) {
    if (shown == max_chars) {
      out += "...";
      break;
    }
    ++shown;
    if (c == '\\') {
      out += "\\\\";
    } else if (c < 0x20 || c >= 0x7f) {
      char buf[5];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
    }
  }
  return out;
}

}  // namespace fovea::protocol
