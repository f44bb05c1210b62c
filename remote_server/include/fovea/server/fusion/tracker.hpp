#pragma once
// Camera tracking for the live map: frame-to-model point-to-plane ICP on the CPU.
//
// The model is the surfel map seen from the last tracked pose: the vertex/normal maps that the last
// SurfelMap::fuse() left there (SurfelMap::view(), predicted once per frame), or rendered once when
// the guess is another pose. The frame side is SurfelMap::measure()'s maps (vertices and normals in
// the camera frame C at 1/fusion.scale of the frame's resolution), shared with fusion. Each iteration
// transforms the frame's vertices with the current estimate of T_world_camera, looks up the model
// vertex and normal where they project in the predicted view (projective data association), rejects
// pairs farther than `max_pair_distance_m` or with normals more than `max_pair_normal_deg` apart,
// and solves the Gauss–Newton normal equations of the residuals r = n_model·(T·v − p_model) with
// Huber weights (`huber_m`) for a small left-multiplied twist. Coarse to fine: the measurement maps
// are sampled every 4th, 2nd and every pixel (at most `iterations` per level; a level ends once a
// step's twist norm is below `converged_step`). Each level's valid measurement pixels are listed
// once per frame (structure of arrays); an iteration runs over that list 8 pairs at a time in float
// (AVX2 where the CPU has it, same bits as the baseline SSE path), each lane's sums over 32 pairs
// folded into double, on `threads` threads (contiguous parts of the list).
//
// Weak directions: each step is solved for a twist about the camera centre (rotation about the
// camera, then translation), whose normal matrix has the frame geometry's own conditioning. A scene
// that hardly constrains one motion (sliding along a wall, a corridor) leaves an eigenvalue far
// below the largest; noise then moves the estimate freely along it and the trajectory drifts. Every
// eigenvalue below `weak_ratio` × the largest is raised to that much, the added information pulling
// toward the prior pose (`weak_prior`: the guess, i.e. no motion, by default), so along that direction
// the step is the information-weighted mean of what the pairs say and the prior, and the
// well-constrained directions are exactly as the pairs say.
//
// Tracking loss: when the last level ends with fewer than `min_inliers` pairs, an inlier fraction below
// `min_inlier_fraction` of the vertices that
// found a model surfel in the predicted view (the overlap), an RMS residual above `max_rms_m`, or a jump from
// the previous pose larger than `max_jump_m` / `max_jump_deg`, the result is `lost` and the caller must
// not fuse the frame (FusionMapSource and fuse_source log it and, per `on_loss`, keep tracking
// against the model from the last good pose ("relocalize") or start a new map there ("reset")).
//
// Thread-safety: one Tracker per fusion thread; not thread-safe.
#include <Eigen/Geometry>
#include <string>
#include <vector>

#include "fovea/server/capture/frame.hpp"
#include "fovea/server/fusion/surfel_map.hpp"

namespace fovea::server::fusion {

struct TrackerConfig {
  int iterations[3] = {10, 5, 4};          ///< Gauss–Newton iterations at strides 4, 2, 1
  double max_pair_distance_m = 0.1;        ///< association gate at the coarsest level (halved per level), m
  double max_pair_normal_deg = 30.0;       ///< association gate, degrees
  double huber_m = 0.01;                   ///< robust weight threshold on the residual, metres
  int min_inliers = 1000;                  ///< loss: fewer pairs at the finest level
  double min_inlier_fraction = 0.25;       ///< loss: pairs / vertices with a model surfel
  double max_rms_m = 0.02;                 ///< loss: RMS point-to-plane residual of the pairs
  double max_jump_m = 0.3, max_jump_deg = 30.0;  ///< loss: pose change from the previous frame
  std::string on_loss = "relocalize";      ///< "relocalize" | "reset"
  double converged_step = 1e-5;            ///< a level ends when the step's twist norm is below this
  /// Weak-direction prior: an eigen-direction of a step's normal equations (twist about the camera
  /// centre) whose eigenvalue is below weak_ratio × the largest gets its eigenvalue raised to that
  /// much, the added information pulling toward `weak_prior` (0 = none). 5e-3 from the living-room
  /// seed sweep (docs/FUSION.md): no run above 10 mm, where without it 3 of 12 were.
  double weak_ratio = 5e-3;
  std::string weak_prior = "guess";        ///< "guess" (the last pose: no motion) | "start" (the start pose)
  int threads = 2;
};

struct TrackResult {
  Eigen::Isometry3d T_world_camera = Eigen::Isometry3d::Identity();  ///< estimate (C → W)
  bool lost = false;
  std::string reason;       ///< why it is lost ("" when tracked)
  int inliers = 0;          ///< pairs at the finest level
  double inlier_fraction = 0;  ///< pairs / vertices that found a model surfel
  double rms_m = 0;         ///< RMS point-to-plane residual, metres
  int iterations = 0;       ///< Gauss–Newton steps taken over all levels
  double conditioning = 0;  ///< smallest / largest eigenvalue of the last step's normal equations
  int weak_directions = 0;  ///< eigen-directions the weak-direction prior held, summed over the steps
};

class Tracker {
 public:
  explicit Tracker(TrackerConfig config = {});
  /// Aligns `frame` (depth in metres, intrinsics) to `map` predicted from `T_guess`, starting there.
  TrackResult track(const capture::Frame& frame, const SurfelMap& map, const Eigen::Isometry3d& T_guess) const;
  /// The same for the frame's measurement maps (SurfelMap::measure), which fusion then reuses.
  TrackResult track(const MeasurementMaps& m, const SurfelMap& map, const Eigen::Isometry3d& T_guess) const;
  /// The same with the model predicted from `T_guess` (normally the last tracked pose, whose view
  /// the last fuse left) and the iterations starting at `T_start` (e.g. a motion prior's
  /// prediction); the pose jump is measured from T_guess.
  TrackResult track(const MeasurementMaps& m, const SurfelMap& map, const Eigen::Isometry3d& T_guess,
                    const Eigen::Isometry3d& T_start) const;
  const TrackerConfig& config() const { return config_; }

 private:
  /// One Gauss–Newton step from the normal equations A x = b at estimate T (the weak-direction prior
  /// toward T_prior; records the conditioning in res).
  Eigen::Matrix<double, 6, 1> solve_step(const Eigen::Matrix<double, 6, 6>& A, const Eigen::Matrix<double, 6, 1>& b,
                                         const Eigen::Isometry3d& T, const Eigen::Isometry3d& T_prior,
                                         TrackResult& res) const;
  TrackerConfig config_;
};

/// Absolute trajectory error: RMSE (metres) of the translations after the rigid (no scale) alignment
/// of `estimate` onto `truth` (Horn/Umeyama), pose by pose. Throws std::invalid_argument for sizes
/// that differ or fewer than 3 poses.
double ate_rmse(const std::vector<Eigen::Isometry3d>& estimate, const std::vector<Eigen::Isometry3d>& truth);

}  // namespace fovea::server::fusion
