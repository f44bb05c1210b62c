#pragma once
// Export of received frames for other tools (CloudCompare, pcl_viewer, Python): every region of a
// frame in one file, map frame O, metres. Thread-safe (no shared state).
#include <string>

#include "fovea/client/sync_buffer.hpp"

namespace fovea::client::handoff {

/// Binary little-endian PLY 1.0 with `x y z` (float, O, m), `red green blue` (uchar, sRGB) and
/// `region` (uchar, 0 = fovea), regions in order. Throws std::runtime_error naming the path when
/// it cannot be written.
void write_frame_ply(const std::string& path, const AssembledFrame& frame);

}  // namespace fovea::client::handoff
