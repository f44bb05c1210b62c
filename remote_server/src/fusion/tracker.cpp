// Frame-to-model point-to-plane ICP (see tracker.hpp).
#include "fovea/server/fusion/tracker.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>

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
  const capture::Intrinsics& k = frame.intrinsics;
  const int W = k.width, H = k.height;
  const double zmin = map.config().min_depth_m, zmax = map.config().max_depth_m;
  const Prediction pred = map.predict(k, T_guess, false);
  const Eigen::Isometry3d T_model_inv = T_guess.inverse();
  const auto& surfels = map.surfels();
  const double cos_gate = std::cos(config_.max_pair_normal_deg * kPi / 180.0);

  // Frame vertices (C) and a validity count for the inlier fraction.
  std::vector<Eigen::Vector3f> vc(frame.pixels());
  std::vector<std::uint8_t> ok(frame.pixels(), 0);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
      const float d = frame.depth_m[i];
      if (!(d >= zmin && d <= zmax)) continue;
      vc[i] = Eigen::Vector3f(static_cast<float>((u - k.cx) / k.fx) * d, static_cast<float>((v - k.cy) / k.fy) * d, d);
      ok[i] = 1;
    }

  TrackResult res;
  Eigen::Isometry3d T = T_guess;
  const int strides[3] = {4, 2, 1};
  Normal6 last;
  for (int level = 0; level < 3; ++level) {
    const int s = strides[level];
    const double gate = config_.max_pair_distance_m / (1 << level);  // halves per finer level
    for (int it = 0; it < config_.iterations[level]; ++it) {
      const Eigen::Matrix3d R = T.linear();
      const Eigen::Vector3d t = T.translation();
      const int nt = config_.threads;
      std::vector<Normal6> parts(static_cast<std::size_t>(nt));
      auto work = [&](int ti) {
        Normal6& acc = parts[static_cast<std::size_t>(ti)];
        for (int v = ti * s; v < H; v += s * nt)
          for (int u = 0; u < W; u += s) {
            const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
            if (!ok[i]) continue;
            const Eigen::Vector3d p = R * vc[i].cast<double>() + t;  // W
            const Eigen::Vector3d pm = T_model_inv * p;            // predicted camera
            if (pm.z() <= 0) continue;
            const int pu = static_cast<int>(std::lround(k.fx * pm.x() / pm.z() + k.cx));
            const int pv = static_cast<int>(std::lround(k.fy * pm.y() / pm.z() + k.cy));
            if (pu < 0 || pv < 0 || pu >= W || pv >= H) continue;
            const std::int32_t id = pred.index[static_cast<std::size_t>(pv) * static_cast<std::size_t>(W) + static_cast<std::size_t>(pu)];
            if (id < 0) continue;
            ++acc.overlap;
            const Surfel& sf = surfels[static_cast<std::size_t>(id)];
            const Eigen::Vector3d q = sf.position.cast<double>(), n = sf.normal.cast<double>();
            const Eigen::Vector3d diff = p - q;
            if (diff.squaredNorm() > gate * gate) continue;
            // Normal of the frame at this pixel from its neighbours (when they exist) for the gate.
            const std::size_t o = static_cast<std::size_t>(std::max(s, 3));
            if (u + static_cast<int>(o) < W && v + static_cast<int>(o) < H && ok[i + o] && ok[i + o * static_cast<std::size_t>(W)]) {
              const Eigen::Vector3f nf = (vc[i + o] - vc[i]).cross(vc[i + o * static_cast<std::size_t>(W)] - vc[i]);
              const double nn = nf.norm();
              if (nn > 0 && std::abs((R * nf.cast<double>()).dot(n)) / nn < cos_gate) continue;
            }
            const double r = n.dot(diff);
            const double w = std::abs(r) <= config_.huber_m ? 1.0 : config_.huber_m / std::abs(r);
            Eigen::Matrix<double, 6, 1> J;
            J.head<3>() = p.cross(n);
            J.tail<3>() = n;
            acc.A.noalias() += w * J * J.transpose();
            acc.b.noalias() -= w * r * J;
            acc.sum_r2 += r * r;
            ++acc.n;
          }
      };
      std::vector<std::thread> workers;
      for (int ti = 1; ti < nt; ++ti) workers.emplace_back(work, ti);
      work(0);
      for (auto& th : workers) th.join();
      Normal6 total;
      for (const auto& p : parts) total.add(p);
      last = total;
      if (total.n < 6) break;
      const Eigen::Matrix<double, 6, 1> x = total.A.ldlt().solve(total.b);
      if (!x.allFinite()) break;
      T = twist_to_pose(x) * T;
      if (x.norm() < 1e-6) break;
    }
  }
  res.T_world_camera = T;
  res.inliers = last.n;
  res.inlier_fraction = last.overlap > 0 ? static_cast<double>(last.n) / last.overlap : 0.0;
  res.rms_m = last.n > 0 ? std::sqrt(last.sum_r2 / last.n) : 0.0;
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
