#include "fovea/server/capture/frame.hpp"

#include <Eigen/SVD>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace fovea::server::capture {

namespace {

/// Applies the distortion of `k` to undistorted normalized coordinates.
Eigen::Vector2d distort(const Intrinsics& k, double x, double y) {
  const double r2 = x * x + y * y;
  const double radial = 1.0 + k.k1 * r2 + k.k2 * r2 * r2;
  return {x * radial + 2.0 * k.p1 * x * y + k.p2 * (r2 + 2.0 * x * x),
          y * radial + k.p1 * (r2 + 2.0 * y * y) + 2.0 * k.p2 * x * y};
}

}  // namespace

Eigen::Vector3d Intrinsics::ray(double u, double v) const {
  const double xd = (u - cx) / fx, yd = (v - cy) / fy;
  if (!has_distortion()) return {xd, yd, 1.0};
  // Fixed-point undistortion (as OpenCV's cvUndistortPoints): converges for the mild distortion
  // of RGB-D cameras.
  double x = xd, y = yd;
  for (int it = 0; it < 20; ++it) {
    const double r2 = x * x + y * y;
    const double radial = 1.0 + k1 * r2 + k2 * r2 * r2;
    const double dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    const double dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    x = (xd - dx) / radial;
    y = (yd - dy) / radial;
  }
  return {x, y, 1.0};
}

Eigen::Vector2d Intrinsics::project(const Eigen::Vector3d& p) const {
  const Eigen::Vector2d d = distort(*this, p.x() / p.z(), p.y() / p.z());
  return {fx * d.x() + cx, fy * d.y() + cy};
}

void IntrinsicsOverride::apply(Intrinsics& k) const {
  if (fx) k.fx = *fx;
  if (fy) k.fy = *fy;
  if (cx) k.cx = *cx;
  if (cy) k.cy = *cy;
  if (k1) k.k1 = *k1;
  if (k2) k.k2 = *k2;
  if (p1) k.p1 = *p1;
  if (p2) k.p2 = *p2;
}

void validate_intrinsics(const Intrinsics& k, const std::string& where) {
  if (k.width <= 0 || k.height <= 0 || k.width > 16384 || k.height > 16384)
    throw_input_error(where, "image size " + std::to_string(k.width) + "x" + std::to_string(k.height) +
                                 " is out of range (1..16384)");
  for (double v : {k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.p1, k.p2})
    if (!std::isfinite(v)) throw_input_error(where, "intrinsics must be finite numbers");
  if (!(k.fx > 0) || !(k.fy > 0)) throw_input_error(where, "focal lengths fx, fy must be > 0");
}

void Frame::resize_buffers() {
  rgb.resize(pixels() * 3);
  depth_m.resize(pixels());
}

void throw_frame_error(const std::string& file, std::uint64_t frame, const std::string& what) {
  throw FrameError(file + ": frame " + std::to_string(frame) + ": " + what);
}

std::uint64_t FrameSource::skip(std::uint64_t n) {
  Frame scratch;
  std::uint64_t passed = 0;
  for (; passed < n; ++passed) {
    try {
      if (!read(scratch)) break;
    } catch (const FrameError&) {
      // an unreadable frame is passed over like the others (the source has moved past it)
    }
  }
  return passed;
}

std::optional<Frame> FrameSource::next() {
  Frame f;
  if (!read(f)) return std::nullopt;
  return f;
}

Cloud depth_to_cloud(const Frame& frame, const Eigen::Isometry3d& T_world_camera, int stride) {
  if (stride < 1) throw std::invalid_argument("depth_to_cloud: stride must be >= 1");
  const Intrinsics& k = frame.intrinsics;
  if (frame.depth_m.size() != frame.pixels() || (!frame.rgb.empty() && frame.rgb.size() != 3 * frame.pixels()))
    throw std::invalid_argument("depth_to_cloud: buffers do not match the intrinsics' image size");
  const Eigen::Matrix3d R = T_world_camera.linear();
  const Eigen::Vector3d t = T_world_camera.translation();
  const bool colour = !frame.rgb.empty();
  Cloud cloud;
  cloud.reserve(frame.pixels() / (static_cast<std::size_t>(stride) * stride));
  for (int v = 0; v < k.height; v += stride) {
    for (int u = 0; u < k.width; u += stride) {
      const std::size_t i = static_cast<std::size_t>(v) * k.width + u;
      const float z = frame.depth_m[i];
      if (!(z > 0.f) || !std::isfinite(z)) continue;
      const Eigen::Vector3d p = R * (k.ray(u, v) * z) + t;
      Point q;
      q.x = static_cast<float>(p.x());
      q.y = static_cast<float>(p.y());
      q.z = static_cast<float>(p.z());
      if (colour) {
        q.r = frame.rgb[3 * i];
        q.g = frame.rgb[3 * i + 1];
        q.b = frame.rgb[3 * i + 2];
      } else {
        q.r = q.g = q.b = 255;
      }
      cloud.push_back(q);
    }
  }
  return cloud;
}

Eigen::Isometry3d rigid_from_matrix(const Eigen::Matrix4d& m, const std::string& where, std::uint64_t frame,
                                    double tolerance) {
  if (!m.allFinite()) throw_frame_error(where, frame, "pose has non-finite entries");
  const Eigen::RowVector4d last = m.row(3);
  if ((last - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-6) {
    std::ostringstream s;
    s << "pose is not a rigid transform: last row is [" << last << "], not [0 0 0 1]";
    throw_frame_error(where, frame, s.str());
  }
  const Eigen::Matrix3d R = m.topLeftCorner<3, 3>();
  const double err = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (err > tolerance) {
    std::ostringstream s;
    s << "pose is not a rigid transform: rotation is not orthonormal (max |R^T R - I| = " << err << " > " << tolerance
      << ")";
    throw_frame_error(where, frame, s.str());
  }
  if (R.determinant() <= 0)
    throw_frame_error(where, frame, "pose is not a rigid transform: det(R) <= 0 (a reflection)");
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = svd.matrixU() * svd.matrixV().transpose();
  T.translation() = m.topRightCorner<3, 1>();
  return T;
}

}  // namespace fovea::server::capture
