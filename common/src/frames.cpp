#include "fovea/common/frames.hpp"

namespace fovea::frames {

Eigen::Matrix3d basis_U_from_O() {
  Eigen::Matrix3d m;
  m << 0, 0, -1,  // x_U = −z_O (forward)
      1, 0, 0,    // y_U =  x_O (right)
      0, 1, 0;    // z_U =  y_O (up)
  return m;
}

Eigen::Vector3d point_U_from_O(const Eigen::Vector3d& p) { return kCentimetresPerMetre * (basis_U_from_O() * p); }
Eigen::Vector3d point_O_from_U(const Eigen::Vector3d& p) { return basis_U_from_O().transpose() * p / kCentimetresPerMetre; }
Eigen::Vector3d dir_U_from_O(const Eigen::Vector3d& d) { return basis_U_from_O() * d; }
Eigen::Vector3d dir_O_from_U(const Eigen::Vector3d& d) { return basis_U_from_O().transpose() * d; }

Eigen::Isometry3d pose_U_from_O(const Eigen::Isometry3d& T) {
  const Eigen::Matrix3d M = basis_U_from_O();
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = M * T.linear() * M.transpose();
  out.translation() = kCentimetresPerMetre * (M * T.translation());
  return out;
}

Eigen::Isometry3d pose_O_from_U(const Eigen::Isometry3d& T) {
  const Eigen::Matrix3d M = basis_U_from_O();
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = M.transpose() * T.linear() * M;
  out.translation() = M.transpose() * T.translation() / kCentimetresPerMetre;
  return out;
}

Eigen::Vector3d gaze_U_from_head(const Eigen::Isometry3d& T_U_E, const Eigen::Vector3d& d_E) {
  return T_U_E.linear() * d_E;
}

Eigen::Vector3d point_C_from_O(const Eigen::Isometry3d& T_O_C, const Eigen::Vector3d& p) { return T_O_C.inverse() * p; }
Eigen::Vector3d dir_C_from_O(const Eigen::Isometry3d& T_O_C, const Eigen::Vector3d& d) {
  return T_O_C.linear().transpose() * d;
}

}  // namespace fovea::frames
