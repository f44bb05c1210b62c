// Frame-to-model point-to-plane ICP (see tracker.hpp).
#include "fovea/server/fusion/tracker.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "parallel.hpp"

namespace fovea::server::fusion {
namespace {

constexpr double kPi = 3.14159265358979323846;

struct Normal6 {
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
  double sum_r2 = 0;
  int n = 0;        ///< pairs that passed the gates
  int overlap = 0;  ///< vertices that found a model surfel in the predicted view
  void add(const Normal6& o) {
    A += o.A, b += o.b, sum_r2 += o.sum_r2, n += o.n, overlap += o.overlap;
  }
};

Eigen::Isometry3d twist_to_pose(const Eigen::Matrix<double, 6, 1>& x) {
  Eigen::Isometry3d d = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d w = x.head<3>();
  const double angle = w.norm();
  if (angle > 0) d.linear() = Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
  d.translation() = x.tail<3>();
  return d;
}

}  // namespace

Tracker::Tracker(TrackerConfig config) : config_(std::move(config)) {
  if (config_.threads < 1) throw std::invalid_argument("Tracker: threads must be >= 1");
}

TrackResult Tracker::track(const capture::Frame& frame, const SurfelMap& map, const Eigen::Isometry3d& T_guess) const {
  return track(map.measure(frame), map, T_guess);
}

TrackResult Tracker::track(const MeasurementMaps& m, const SurfelMap& map, const Eigen::Isometry3d& T_guess) const {
  const capture::Intrinsics& k = m.k;
  const int W = k.width, H = k.height;
  // The model seen from the guess: the view the last fuse() left when it was taken there (the usual
  // case: the guess is the last fused pose), else rendered now. Either way once per frame.
  const ModelView& last = map.view();
  ModelView rendered;
  const bool reuse = !last.empty() && last.k.width == W && last.k.height == H && last.k.fx == k.fx &&
                     last.k.fy == k.fy && last.k.cx == k.cx && last.k.cy == k.cy &&
                     last.T_world_camera.matrix() == T_guess.matrix();
  if (!reuse) rendered = map.render(k, T_guess);
  const ModelView& view = reuse ? last : rendered;
  const Eigen::Isometry3f T_view_inv = view.T_world_camera.inverse().cast<float>();
  const float fx = static_cast<float>(k.fx), fy = static_cast<float>(k.fy);
  const float cx = static_cast<float>(k.cx), cy = static_cast<float>(k.cy);
  const float cos_gate = static_cast<float>(std::cos(config_.max_pair_normal_deg * kPi / 180.0));
  const float huber = static_cast<float>(config_.huber_m);

  TrackResult res;
  Eigen::Isometry3d T = T_guess;
  const int strides[3] = {4, 2, 1};
  Normal6 last_eq;
  for (int level = 0; level < 3; ++level) {
    const int s = strides[level];
    const float gate = static_cast<float>(config_.max_pair_distance_m / (1 << level));  // halves per finer level
    const std::size_t rows = static_cast<std::size_t>((H + s - 1) / s);
    for (int it = 0; it < config_.iterations[level]; ++it) {
      const Eigen::Isometry3f Tf = T.cast<float>();
      const Eigen::Matrix3f R = Tf.linear();
      const Eigen::Vector3f t = Tf.translation();
      // Frame C → the view's camera, in one transform.
      const Eigen::Isometry3f T_vc = T_view_inv * Tf;
      const int nt = config_.threads;
      std::vector<Normal6> parts(static_cast<std::size_t>(nt));
      detail::parallel_chunks(nt, rows, [&](int ti, std::size_t rb, std::size_t re) {
        Normal6& acc = parts[static_cast<std::size_t>(ti)];
        for (std::size_t row = rb; row < re; ++row) {
          const int v = static_cast<int>(row) * s;
          for (int u = 0; u < W; u += s) {
            const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
            if (m.alpha[i] == 0) continue;
            const Eigen::Vector3f pv = T_vc * m.vertex[i];  // in the view's camera
            if (!(pv.z() > 0)) continue;
            const float inv = 1.f / pv.z();
            const float fu = fx * pv.x() * inv + cx + 0.5f, fv = fy * pv.y() * inv + cy + 0.5f;
            if (!(fu >= 0.f && fv >= 0.f && fu < static_cast<float>(W) && fv < static_cast<float>(H))) continue;
            const std::size_t j = static_cast<std::size_t>(fv) * static_cast<std::size_t>(W) + static_cast<std::size_t>(fu);
            const Eigen::Vector3f& n = view.normal[j];
            if (n.isZero()) continue;
            ++acc.overlap;
            const Eigen::Vector3f p = R * m.vertex[i] + t;  // W
            const Eigen::Vector3f diff = p - view.vertex[j];
            if (diff.squaredNorm() > gate * gate) continue;
            if ((R * m.normal[i]).dot(n) < cos_gate) continue;
            const float r = n.dot(diff);
            const float w = std::abs(r) <= huber ? 1.f : huber / std::abs(r);
            const Eigen::Vector3f pxn = p.cross(n);
            const double J[6] = {pxn.x(), pxn.y(), pxn.z(), n.x(), n.y(), n.z()};
            for (int a = 0; a < 6; ++a) {  // upper triangle only
              const double wa = static_cast<double>(w) * J[a];
              for (int b = a; b < 6; ++b) acc.A(a, b) += wa * J[b];
              acc.b(a) -= wa * static_cast<double>(r);
            }
            acc.sum_r2 += static_cast<double>(r) * r;
            ++acc.n;
          }
        }
      }, 2);
      Normal6 total;
      for (const auto& p : parts) total.add(p);
      total.A = total.A.selfadjointView<Eigen::Upper>();
      last_eq = total;
      if (total.n < 6) break;
      const Eigen::Matrix<double, 6, 1> x = total.A.ldlt().solve(total.b);
      if (!x.allFinite()) break;
      T = twist_to_pose(x) * T;
      ++res.iterations;
      // Converged at this level: the step is below a micrometre-scale motion (rotation in radians
      // times a metre, translation in metres).
      if (x.norm() < config_.converged_step) break;
    }
  }
  res.T_world_camera = T;
  res.inliers = last_eq.n;
  res.inlier_fraction = last_eq.overlap > 0 ? static_cast<double>(last_eq.n) / last_eq.overlap : 0.0;
  res.rms_m = last_eq.n > 0 ? std::sqrt(last_eq.sum_r2 / last_eq.n) : 0.0;
  const Eigen::Isometry3d jump = T_guess.inverse() * T;
  const double jump_deg = Eigen::AngleAxisd(jump.linear()).angle() * 180.0 / kPi;
  if (res.inliers < config_.min_inliers)
    res.reason = "only " + std::to_string(res.inliers) + " model pairs";
  else if (res.inlier_fraction < config_.min_inlier_fraction)
    res.reason = "inlier fraction " + std::to_string(res.inlier_fraction);
  else if (res.rms_m > config_.max_rms_m)
    res.reason = "residual " + std::to_string(res.rms_m * 1000) + " mm RMS";
  else if (jump.translation().norm() > config_.max_jump_m || jump_deg > config_.max_jump_deg)
    res.reason = "pose jump " + std::to_string(jump.translation().norm()) + " m, " + std::to_string(jump_deg) + " deg";
  res.lost = !res.reason.empty();
  return res;
}

double ate_rmse(const std::vector<Eigen::Isometry3d>& estimate, const std::vector<Eigen::Isometry3d>& truth) {
  if (estimate.size() != truth.size() || estimate.size() < 3)
    throw std::invalid_argument("ate_rmse: need two trajectories of the same length >= 3");
  Eigen::Matrix3Xd src(3, static_cast<Eigen::Index>(estimate.size())), dst(3, static_cast<Eigen::Index>(truth.size()));
  for (std::size_t i = 0; i < estimate.size(); ++i) {
    src.col(static_cast<Eigen::Index>(i)) = estimate[i].translation();
    dst.col(static_cast<Eigen::Index>(i)) = truth[i].translation();
  }
  const Eigen::Matrix4d A = Eigen::umeyama(src, dst, false);
  double sum = 0;
  for (Eigen::Index i = 0; i < src.cols(); ++i)
    sum += ((A.topLeftCorner<3, 3>() * src.col(i) + A.topRightCorner<3, 1>()) - dst.col(i)).squaredNorm();
  return std::sqrt(sum / static_cast<double>(src.cols()));
}

}  // namespace fovea::server::fusion
