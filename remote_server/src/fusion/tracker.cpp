// Frame-to-model point-to-plane ICP (see tracker.hpp).
#include "fovea/server/fusion/tracker.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <thread>

#include "parallel.hpp"

namespace fovea::server::fusion {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The per-pair work runs on 8 pairs at a time in GCC/Clang vector extensions (two SSE registers on
// plain x86-64, one AVX register in the AVX2 clone below), in float; the sums of a block of pairs
// are folded into double every kFold blocks (8 lanes × 32 pairs: float sums of 32 terms).
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define FOVEA_ICP_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FOVEA_ICP_CLONES
#endif
typedef float v8f __attribute__((vector_size(32)));
typedef std::int32_t v8i __attribute__((vector_size(32)));
constexpr int kLanes = 8;
constexpr int kFold = 32;  // blocks of 8 pairs summed in float before they are added in double
constexpr int kSums = 21 + 6 + 1;  // upper triangle of A, b, sum of r²

inline void load8(v8f& out, const float* p) { std::memcpy(&out, p, sizeof out); }
/// a where mask, else 0 (vectors are passed by reference: by value their ABI depends on AVX).
inline void masked(v8f& out, const v8i& mask, const v8f& a) {
  out = reinterpret_cast<v8f>(reinterpret_cast<v8i>(a) & mask);
}

/// One level's measurement pixels that have a vertex and normal, in pixel order, structure of arrays
/// (camera frame C), padded with zeros to a multiple of kLanes.
struct LevelPoints {
  std::vector<float> x, y, z, nx, ny, nz;
  std::size_t n = 0;
  std::size_t blocks() const { return (n + kLanes - 1) / kLanes; }
};

LevelPoints level_points(const MeasurementMaps& m, int stride) {
  LevelPoints L;
  const int W = m.k.width, H = m.k.height;
  for (int v = 0; v < H; v += stride)
    for (int u = 0; u < W; u += stride) {
      const std::size_t i = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
      if (m.alpha[i] == 0) continue;
      L.x.push_back(m.vertex[i].x()), L.y.push_back(m.vertex[i].y()), L.z.push_back(m.vertex[i].z());
      L.nx.push_back(m.normal[i].x()), L.ny.push_back(m.normal[i].y()), L.nz.push_back(m.normal[i].z());
    }
  L.n = L.x.size();
  const std::size_t padded = L.blocks() * kLanes;
  for (auto* a : {&L.x, &L.y, &L.z, &L.nx, &L.ny, &L.nz}) a->resize(padded, 0.f);
  return L;
}

struct Normal6 {
  double sums[kSums] = {};  ///< A's upper triangle row by row, then b, then Σ r²
  long n = 0;        ///< pairs that passed the gates
  long overlap = 0;  ///< vertices that found a model surfel in the predicted view
  void add(const Normal6& o) {
    for (int q = 0; q < kSums; ++q) sums[q] += o.sums[q];
    n += o.n, overlap += o.overlap;
  }
};

/// What one Gauss–Newton iteration of one level needs, in float.
struct StepParams {
  float Rw[9], tw[3];   ///< C → W (row-major rotation) at the current estimate
  float Rv[9], tv[3];   ///< C → the view's camera
  float fx, fy, cx, cy, width, height;
  float gate2, cos_gate, huber;
  int W;
};

/// Adds the pairs of points [block_begin, block_end) (in blocks of kLanes) to `out`. On x86-64 with
/// GCC compiled twice, for AVX2 and for the baseline, chosen at load time; ISO C++ mode contracts
/// nothing into FMAs, so both give the same bits (redkitchen ATE identical to the last digit).
FOVEA_ICP_CLONES void accumulate(const LevelPoints& L, const ModelView& view, const StepParams& sp, std::size_t block_begin,
                std::size_t block_end, Normal6& out) {
  v8f acc[kSums];
  v8i cnt{}, ovl{};
  for (auto& a : acc) a = v8f{};
  const v8i iota{0, 1, 2, 3, 4, 5, 6, 7};
  const v8i zero_i{};
  const auto fold = [&] {
    for (int q = 0; q < kSums; ++q) {
      double s = 0;
      for (int l = 0; l < kLanes; ++l) s += static_cast<double>(acc[q][l]);
      out.sums[q] += s;
      acc[q] = v8f{};
    }
  };
  int pending = 0;
  alignas(32) std::int32_t jj[kLanes];
  alignas(32) float mvx[kLanes], mvy[kLanes], mvz[kLanes], mnx[kLanes], mny[kLanes], mnz[kLanes];
  for (std::size_t blk = block_begin; blk < block_end; ++blk) {
    const std::size_t k = blk * kLanes;
    v8f vx, vy, vz, nfx, nfy, nfz;
    load8(vx, &L.x[k]), load8(vy, &L.y[k]), load8(vz, &L.z[k]);
    load8(nfx, &L.nx[k]), load8(nfy, &L.ny[k]), load8(nfz, &L.nz[k]);
    // Projective association into the predicted view.
    const v8f qx = sp.Rv[0] * vx + sp.Rv[1] * vy + sp.Rv[2] * vz + sp.tv[0];
    const v8f qy = sp.Rv[3] * vx + sp.Rv[4] * vy + sp.Rv[5] * vz + sp.tv[1];
    const v8f qz = sp.Rv[6] * vx + sp.Rv[7] * vy + sp.Rv[8] * vz + sp.tv[2];
    const v8f inv = 1.f / qz;
    const v8f fu = sp.fx * qx * inv + sp.cx + 0.5f, fv = sp.fy * qy * inv + sp.cy + 0.5f;
    v8i ok = (qz > 0.f) & (fu >= 0.f) & (fv >= 0.f) & (fu < sp.width) & (fv < sp.height) &
             ((static_cast<std::int32_t>(k) + iota) < static_cast<std::int32_t>(L.n));
    v8f su, sv;
    masked(su, ok, fu), masked(sv, ok, fv);
    const v8i iu = __builtin_convertvector(su, v8i), iv = __builtin_convertvector(sv, v8i);
    const v8i j = iv * sp.W + iu;
    std::memcpy(jj, &j, sizeof jj);
    for (int l = 0; l < kLanes; ++l) {
      const Eigen::Vector3f& mv = view.vertex[static_cast<std::size_t>(jj[l])];
      const Eigen::Vector3f& mn = view.normal[static_cast<std::size_t>(jj[l])];
      mvx[l] = mv.x(), mvy[l] = mv.y(), mvz[l] = mv.z(), mnx[l] = mn.x(), mny[l] = mn.y(), mnz[l] = mn.z();
    }
    v8f px, py, pz, nx, ny, nz;
    load8(px, mvx), load8(py, mvy), load8(pz, mvz), load8(nx, mnx), load8(ny, mny), load8(nz, mnz);
    ok &= (nx != 0.f) | (ny != 0.f) | (nz != 0.f);
    ovl -= ok;
    // The frame's vertex and normal in W at the current estimate, and the gates.
    const v8f wx = sp.Rw[0] * vx + sp.Rw[1] * vy + sp.Rw[2] * vz + sp.tw[0];
    const v8f wy = sp.Rw[3] * vx + sp.Rw[4] * vy + sp.Rw[5] * vz + sp.tw[1];
    const v8f wz = sp.Rw[6] * vx + sp.Rw[7] * vy + sp.Rw[8] * vz + sp.tw[2];
    const v8f dx = wx - px, dy = wy - py, dz = wz - pz;
    ok &= (dx * dx + dy * dy + dz * dz) <= sp.gate2;
    const v8f rnx = sp.Rw[0] * nfx + sp.Rw[1] * nfy + sp.Rw[2] * nfz;
    const v8f rny = sp.Rw[3] * nfx + sp.Rw[4] * nfy + sp.Rw[5] * nfz;
    const v8f rnz = sp.Rw[6] * nfx + sp.Rw[7] * nfy + sp.Rw[8] * nfz;
    ok &= (rnx * nx + rny * ny + rnz * nz) >= sp.cos_gate;
    if ((ok == zero_i)[0] && (ok == zero_i)[1] && (ok == zero_i)[2] && (ok == zero_i)[3] && (ok == zero_i)[4] &&
        (ok == zero_i)[5] && (ok == zero_i)[6] && (ok == zero_i)[7])
      continue;
    cnt -= ok;
    // Residual, Huber weight (zero for rejected pairs), Jacobian [p × n, n] of the left twist.
    v8f r, w;
    masked(r, ok, nx * dx + ny * dy + nz * dz);
    const v8f ar = reinterpret_cast<v8f>(reinterpret_cast<v8i>(r) & 0x7fffffff);
    const v8i big = ar > sp.huber;
    const v8f hv = v8f{} + sp.huber;
    const v8f den = reinterpret_cast<v8f>((reinterpret_cast<v8i>(ar) & big) | (reinterpret_cast<v8i>(hv) & ~big));
    masked(w, ok, sp.huber / den);
    const v8f J[6] = {wy * nz - wz * ny, wz * nx - wx * nz, wx * ny - wy * nx, nx, ny, nz};
    int q = 0;
    for (int a = 0; a < 6; ++a) {
      const v8f wa = w * J[a];
      for (int b = a; b < 6; ++b) acc[q++] += wa * J[b];
    }
    for (int a = 0; a < 6; ++a) acc[21 + a] -= w * J[a] * r;
    acc[27] += r * r;
    if (++pending == kFold) fold(), pending = 0;
  }
  fold();
  for (int l = 0; l < kLanes; ++l) out.n += cnt[l], out.overlap += ovl[l];
}

Eigen::Isometry3d twist_to_pose(const Eigen::Matrix<double, 6, 1>& x) {
  Eigen::Isometry3d d = Eigen::Isometry3d::Identity();
  const Eigen::Vector3d w = x.head<3>();
  const double angle = w.norm();
  if (angle > 0) d.linear() = Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
  d.translation() = x.tail<3>();
  return d;
}

void to_rows(const Eigen::Isometry3f& T, float R[9], float t[3]) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R[3 * r + c] = T.linear()(r, c);
    t[r] = T.translation()(r);
  }
}

/// The left twist x (twist_to_pose) with twist_to_pose(x) * from == to.
Eigen::Matrix<double, 6, 1> pose_to_twist(const Eigen::Isometry3d& from, const Eigen::Isometry3d& to) {
  const Eigen::Isometry3d d = to * from.inverse();
  const Eigen::AngleAxisd aa(d.linear());
  Eigen::Matrix<double, 6, 1> x;
  x.head<3>() = aa.angle() * aa.axis();
  x.tail<3>() = d.translation();
  return x;
}

Eigen::Matrix3d skew(const Eigen::Vector3d& c) {
  Eigen::Matrix3d S;
  S << 0, -c.z(), c.y(), c.z(), 0, -c.x(), -c.y(), c.x(), 0;
  return S;
}

}  // namespace

Eigen::Matrix<double, 6, 1> Tracker::solve_step(const Eigen::Matrix<double, 6, 6>& A, const Eigen::Matrix<double, 6, 1>& b,
                                                const Eigen::Isometry3d& T, const Eigen::Isometry3d& T_prior,
                                                TrackResult& res) const {
  // The twist x = [w; t] turns about the world origin; y = [w; t'] turns about the camera centre c
  // (t = t' + c × w, x = M y), where the conditioning of the normal equations means something: a
  // weak direction there is a motion the frame's geometry hardly constrains (e.g. sliding along a
  // wall), whatever the map's origin.
  Eigen::Matrix<double, 6, 6> M = Eigen::Matrix<double, 6, 6>::Identity();
  M.block<3, 3>(3, 0) = skew(T.translation());
  Eigen::Matrix<double, 6, 6> Ay = M.transpose() * A * M;
  Eigen::Matrix<double, 6, 1> by = M.transpose() * b;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es(Ay);
  if (es.info() != Eigen::Success) return Eigen::Matrix<double, 6, 1>::Constant(std::numeric_limits<double>::quiet_NaN());
  const auto& lambda = es.eigenvalues();  // ascending
  res.conditioning = lambda(5) > 0 ? lambda(0) / lambda(5) : 0.0;
  if (config_.weak_ratio > 0 && lambda(5) > 0) {
    // A prior on the weak directions only: each eigenvalue below weak_ratio·λmax is raised to it,
    // the added information pulling toward the prior pose, so the step there is the
    // information-weighted mean of what the pairs say and the prior; well-constrained directions
    // are left exactly as the pairs say.
    Eigen::Matrix<double, 6, 1> prior_y = M.inverse() * pose_to_twist(T, T_prior);
    const double floor = config_.weak_ratio * lambda(5);
    for (int i = 0; i < 6; ++i) {
      const double add = floor - std::max(lambda(i), 0.0);
      if (add <= 0) break;
      const Eigen::Matrix<double, 6, 1> v = es.eigenvectors().col(i);
      Ay += add * v * v.transpose();
      by += add * v * v.dot(prior_y);
      ++res.weak_directions;
    }
  }
  return M * Ay.ldlt().solve(by);
}

Tracker::Tracker(TrackerConfig config) : config_(std::move(config)) {
  if (config_.threads < 1) throw std::invalid_argument("Tracker: threads must be >= 1");
  if (!(config_.weak_ratio >= 0 && config_.weak_ratio < 1))
    throw std::invalid_argument("Tracker: weak_ratio must be in [0, 1)");
  if (config_.weak_prior != "guess" && config_.weak_prior != "start")
    throw std::invalid_argument("Tracker: weak_prior '" + config_.weak_prior + "' is not guess or start");
}

TrackResult Tracker::track(const capture::Frame& frame, const SurfelMap& map, const Eigen::Isometry3d& T_guess) const {
  return track(map.measure(frame), map, T_guess);
}

TrackResult Tracker::track(const MeasurementMaps& m, const SurfelMap& map, const Eigen::Isometry3d& T_guess) const {
  return track(m, map, T_guess, T_guess);
}

TrackResult Tracker::track(const MeasurementMaps& m, const SurfelMap& map, const Eigen::Isometry3d& T_guess,
                           const Eigen::Isometry3d& T_start) const {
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
  StepParams sp{};
  sp.fx = static_cast<float>(k.fx), sp.fy = static_cast<float>(k.fy);
  sp.cx = static_cast<float>(k.cx), sp.cy = static_cast<float>(k.cy);
  sp.width = static_cast<float>(W), sp.height = static_cast<float>(H), sp.W = W;
  sp.cos_gate = static_cast<float>(std::cos(config_.max_pair_normal_deg * kPi / 180.0));
  sp.huber = static_cast<float>(config_.huber_m);

  TrackResult res;
  Eigen::Isometry3d T = T_start;
  const Eigen::Isometry3d& T_prior = config_.weak_prior == "start" ? T_start : T_guess;
  const int strides[3] = {4, 2, 1};
  Normal6 last_eq;
  for (int level = 0; level < 3; ++level) {
    // The level's valid measurement pixels, once per frame (not per iteration).
    const LevelPoints L = level_points(m, strides[level]);
    const float gate = static_cast<float>(config_.max_pair_distance_m / (1 << level));  // halves per finer level
    sp.gate2 = gate * gate;
    for (int it = 0; it < config_.iterations[level]; ++it) {
      const Eigen::Isometry3f Tf = T.cast<float>();
      to_rows(Tf, sp.Rw, sp.tw);
      to_rows(T_view_inv * Tf, sp.Rv, sp.tv);  // frame C → the view's camera, in one transform
      const int nt = config_.threads;
      std::vector<Normal6> parts(static_cast<std::size_t>(nt));
      detail::parallel_chunks(nt, L.blocks(), [&](int ti, std::size_t bb, std::size_t be) {
        accumulate(L, view, sp, bb, be, parts[static_cast<std::size_t>(ti)]);
      }, 64);
      Normal6 total;
      for (const auto& p : parts) total.add(p);
      last_eq = total;
      if (total.n < 6) break;
      Eigen::Matrix<double, 6, 6> A;
      Eigen::Matrix<double, 6, 1> b;
      int q = 0;
      for (int a = 0; a < 6; ++a)
        for (int c = a; c < 6; ++c) A(a, c) = A(c, a) = total.sums[q++];
      for (int a = 0; a < 6; ++a) b(a) = total.sums[21 + a];
      const Eigen::Matrix<double, 6, 1> x = solve_step(A, b, T, T_prior, res);
      if (!x.allFinite()) break;
      T = twist_to_pose(x) * T;
      ++res.iterations;
      // Converged at this level: the step is below a micrometre-scale motion (rotation in radians
      // times a metre, translation in metres).
      if (x.norm() < config_.converged_step) break;
    }
  }
  res.T_world_camera = T;
  res.inliers = static_cast<int>(last_eq.n);
  res.inlier_fraction = last_eq.overlap > 0 ? static_cast<double>(last_eq.n) / static_cast<double>(last_eq.overlap) : 0.0;
  res.rms_m = last_eq.n > 0 ? std::sqrt(last_eq.sums[27] / static_cast<double>(last_eq.n)) : 0.0;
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
