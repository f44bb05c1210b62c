#pragma once
// Primary visibility of the synthetic scenes by scan conversion, for pinhole intrinsics (no lens
// distortion): the boxes' camera-facing faces are clipped to z ≥ 1 mm and filled row by row into a
// z-buffer of 1/z (affine in the pixel for a plane), the spheres by the exact ray/sphere quadratic
// inside their screen bounds. The z-buffer keeps, per pixel, the nearest primitive's id; the depth and
// normal are then computed analytically for that primitive alone (SceneRaster::hit), so they are
// those of a ray cast through the pixel centre, with float rounding only.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cstdint>
#include <vector>

#include "fovea/server/capture/synthetic.hpp"

namespace fovea::server::capture::synth {

/// A primitive as the renderer shades it: a box face (a plane) or a sphere, with what the
/// texture lookup needs. All in float except the sphere's camera-frame centre.
struct RasterPrim {
  bool sphere = false;
  int material = 0;
  int tex_axis = 0;          ///< box face: local axis of its normal (texture plane = the two others)
  Eigen::Vector3f n_cam = Eigen::Vector3f::Zero();     ///< box face: unit normal in C (facing the camera)
  float plane_d = 0;         ///< box face: n_cam · X = plane_d for X on the face (< 0)
  Eigen::Vector3f n_world = Eigen::Vector3f::Zero();   ///< box face: unit normal in W (facing the camera)
  Eigen::Vector3f q0_local = Eigen::Vector3f::Zero();  ///< box face: camera centre in the box's local frame
  Eigen::Matrix3f M_local = Eigen::Matrix3f::Identity();   ///< box face: C → box-local rotation (a ray r has local direction M·r)
  Eigen::Vector3d c_cam = Eigen::Vector3d::Zero();     ///< sphere: centre in C
  Eigen::Vector3f c_world = Eigen::Vector3f::Zero();   ///< sphere: centre in W
  double radius = 0;         ///< sphere: radius
};

class SceneRaster {
 public:
  /// Pinhole intrinsics only (k1 = k2 = p1 = p2 = 0).
  explicit SceneRaster(const Intrinsics& k) : k_(k) {}

  /// Per frame: the scene at the frame's time and the camera pose. One caller, before raster_rows.
  void setup(const Scene& s, const Eigen::Isometry3d& T_world_camera);

  /// Fills rows [v0, v1) of the z-buffer (1/z, 0 = nothing) and of the primitive id (−1 = nothing).
  /// Rows are independent: threads may fill disjoint bands concurrently.
  void raster_rows(int v0, int v1, float* inv_z, std::int32_t* id) const;

  const std::vector<RasterPrim>& prims() const { return prims_; }

  /// Exact depth (z in C) along the camera-frame ray r = (x, y, 1) of primitive p, 0 if it misses.
  static float depth(const RasterPrim& p, const Eigen::Vector3f& r);

  static bool is_pinhole(const Intrinsics& k) { return k.k1 == 0 && k.k2 == 0 && k.p1 == 0 && k.p2 == 0; }

 private:
  struct Poly {  ///< a clipped face in screen space
    int v_lo, v_hi, u_lo, u_hi, n_edges, prim;
    double ea[8], eb[8], ec[8];  ///< edge functions a·u + b·v + c ≥ 0 inside
    float iza;                   ///< 1/z = iza·u + izb·v + izc
    double izb, izc;
  };
  struct Disc {  ///< a sphere's screen bounds
    int v_lo, v_hi, u_lo, u_hi, prim;
  };
  void add_face(const Eigen::Vector3d (&corners_cam)[4], RasterPrim prim);
  void add_sphere(RasterPrim prim);

  Intrinsics k_;
  std::vector<RasterPrim> prims_;
  std::vector<Poly> polys_;
  std::vector<Disc> discs_;
};

}  // namespace fovea::server::capture::synth
