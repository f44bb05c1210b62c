#pragma once
// Point-cloud files (PCD, PLY) through PCL, kept out of every other translation unit.
#include <string>

#include "fovea/common/point.hpp"

namespace fovea {

/// Loads XYZ + RGB from a .pcd or .ply file (by extension), dropping points with a NaN or
/// infinite coordinate. Clouds without colour load as white. Throws InputError "<path>: <problem>"
/// for a missing, unreadable or corrupt file or an unknown extension.
Cloud load_cloud(const std::string& path);

/// Writes binary PCD (XYZRGB). Throws std::runtime_error on failure.
void save_pcd(const std::string& path, const Cloud& cloud);
/// Writes binary PLY (XYZRGB). Throws std::runtime_error on failure.
void save_ply(const std::string& path, const Cloud& cloud);

}  // namespace fovea
