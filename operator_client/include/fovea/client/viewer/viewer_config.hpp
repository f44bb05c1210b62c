#pragma once
// `viewer:` section of client.yaml (kept light: config.hpp includes it). Positions and directions
// are in the map frame O (metres); the default camera is the Kinect's own view of a PCL cloud
// (y down, z forward), which is what office1.pcd and the other clouds in shared/data are.
#include <array>
#include <string>

namespace fovea::client::viewer {

struct ViewerConfig {
  bool enabled = false;      ///< open the desktop window (--viewer)
  unsigned width_px = 1280;  ///< window and snapshot size
  unsigned height_px = 720;
  double fov_y_deg = 60;                       ///< vertical field of view
  std::array<double, 3> eye_m{0, 0, 0};        ///< camera position, O
  std::array<double, 3> target_m{0, 0, 1};     ///< point the camera looks at, O
  std::array<double, 3> up{0, -1, 0};          ///< camera up direction, O
  std::array<double, 2> gaze_point{0.5, 0.5};  ///< gaze "viewer" without a mouse: fraction of width, height
  bool color_regions = false;                  ///< colour points by region (key R toggles)
  bool show_robot = true;                      ///< draw the robot from its joint states (key B toggles)
  bool show_gaze = true;                       ///< mark the gaze point in the window (key G toggles)
  double splat_scale = 1.4;                    ///< splat edge = scale × region voxel (closes the gaps)
  double min_splat_px = 2;                     ///< splat size bounds on screen, pixels
  double max_splat_px = 64;
  std::string snapshot;           ///< PNG of the operator's view written at exit; "" = none
  bool snapshot_regions = false;  ///< the snapshot with regions coloured
};

}  // namespace fovea::client::viewer
