#pragma once
// Every frame change of the system in one place (Eq. 2, 3, 5, 6), named by frames.
//
//  U  Unreal world: left-handed, x forward, y right, z up, centimetres.
//  O  OpenGL world (the map frame of the remote site): right-handed, x right, y up, z backwards
//     (the viewer looks along −z), metres.
//  C  remote camera frame; T_O_C (ᴼP, camera-to-world pose) comes from tracking.
//  E  HMD (head) frame; T_U_E (ᵁH, head pose) comes from the headset.
//
// The change of basis B maps O to U: x_U = −z_O, y_U = x_O, z_U = y_O, scaled by 100 (m → cm).
// Its linear part has determinant −1 (it flips handedness), so B·P·B⁻¹ of a proper rigid motion is
// again a proper rotation plus translation. Q = B⁻¹ maps U to O.
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace fovea::frames {

inline constexpr double kCentimetresPerMetre = 100.0;

/// Linear part of B without the scale: orthonormal, det = −1.
Eigen::Matrix3d basis_U_from_O();

Eigen::Vector3d point_U_from_O(const Eigen::Vector3d& p_O_m);   ///< metres → centimetres
Eigen::Vector3d point_O_from_U(const Eigen::Vector3d& p_U_cm);  ///< centimetres → metres
Eigen::Vector3d dir_U_from_O(const Eigen::Vector3d& d_O);       ///< direction, no scale
Eigen::Vector3d dir_O_from_U(const Eigen::Vector3d& d_U);       ///< direction, no scale

/// Eq. 3: ᵁP = B·ᴼP·B⁻¹ (rigid pose, translation converted to centimetres).
Eigen::Isometry3d pose_U_from_O(const Eigen::Isometry3d& T_O);
/// Eq. 5: ᴼH = Q·ᵁH·Q⁻¹ (translation converted to metres).
Eigen::Isometry3d pose_O_from_U(const Eigen::Isometry3d& T_U);

/// Eq. 2: gaze direction in U from the head pose T_U_E and the eye tracker's direction in E.
Eigen::Vector3d gaze_U_from_head(const Eigen::Isometry3d& T_U_E, const Eigen::Vector3d& d_E);

/// Eq. 6: a world (O) point or direction expressed in the camera frame C, given T_O_C = ᴼP.
Eigen::Vector3d point_C_from_O(const Eigen::Isometry3d& T_O_C, const Eigen::Vector3d& p_O);
Eigen::Vector3d dir_C_from_O(const Eigen::Isometry3d& T_O_C, const Eigen::Vector3d& d_O);

}  // namespace fovea::frames
