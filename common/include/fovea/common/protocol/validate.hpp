#pragma once
// Domain checks of decoded values, beyond what the wire format guarantees: a value that decodes is
// not yet one the pipeline (partition, Embree, the robot) can take. Pure functions, thread-safe.
#include <array>
#include <optional>
#include <string>

#include "fovea/common/protocol/messages.hpp"

namespace fovea::protocol {

/// `d` scaled to unit length, computed in double without overflow or underflow (scaled by its
/// largest component first). nullopt when a component is not finite, `d` is the zero vector, or the
/// result is not a unit vector within 1e-9 (never for finite non-zero input).
std::optional<std::array<double, 3>> unit_direction(const std::array<double, 3>& d);

/// Checks that need no map: every value finite, the gaze direction normalisable, the head
/// orientation a non-zero quaternion. Returns why not, or nullopt when fine.
std::optional<std::string> check_gaze_values(const GazeSample& g);

/// Axis-aligned box of the map (map frame O, metres).
struct MapBox {
  std::array<double, 3> min_m{}, max_m{};
};

/// check_gaze_values, and the head position (U frame, cm) within `max_eye_distance_m` of `box`
/// (or of the map origin without a box). Returns why not, or nullopt when fine.
std::optional<std::string> check_gaze(const GazeSample& g, const std::optional<MapBox>& box, double max_eye_distance_m);

/// `text` for a log line: control bytes and non-ASCII bytes as \xNN, backslash doubled, cut at
/// `max_chars` (marked with "..."): a peer-chosen string cannot forge or garble log lines.
std::string printable(const std::string& text, std::size_t max_chars = 64);

}  // namespace fovea::protocol
