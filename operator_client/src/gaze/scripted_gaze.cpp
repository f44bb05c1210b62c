#include <cmath>
#include <numbers>
#include <random>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/common/frames.hpp"

namespace fovea::client {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

/// Rotates unit vector a towards unit vector b by at most max_rad.
Eigen::Vector3d rotate_towards(const Eigen::Vector3d& a, const Eigen::Vector3d& b, double max_rad) {
  const double ang = std::acos(std::clamp(a.dot(b), -1.0, 1.0));
  if (ang <= max_rad || ang < 1e-12) return b;
  const Eigen::Vector3d axis = a.cross(b).normalized();
  return Eigen::AngleAxisd(max_rad, axis) * a;
}

class ScriptedGaze final : public GazeSource {
 public:
  explicit ScriptedGaze(ScriptedGazeConfig c) : c_(std::move(c)), rng_(c_.seed) {
    head_U_ = frames::point_U_from_O(c_.head_O_m);
    dir_ = target_dir();
    goal_ = dir_;
    phase_end_ = 0;
  }

  std::optional<Gaze> at(double t) override {
    const double dt = std::max(0.0, t - last_t_);
    last_t_ = t;
    if (t >= phase_end_) next_phase(t);
    switch (mode_) {
      case Mode::fixation: {
        // Tremor: a small random walk around the fixated target.
        std::normal_distribution<double> n(0, 0.05 * kDeg);
        const Eigen::Vector3d jitter(n(rng_), n(rng_), n(rng_));
        dir_ = (rotate_towards(dir_, goal_, 500 * kDeg * dt) + jitter).normalized();
        break;
      }
      case Mode::saccade:
        dir_ = rotate_towards(dir_, goal_, 500 * kDeg * dt);
        if (dir_.isApprox(goal_, 1e-9)) mode_ = Mode::fixation;
        break;
      case Mode::pursuit:
        goal_ = (Eigen::AngleAxisd(10 * kDeg * dt, pursuit_axis_) * goal_).normalized();
        dir_ = rotate_towards(dir_, goal_, 30 * kDeg * dt);
        break;
    }
    Gaze g;
    g.head_position_cm = head_U_;
    g.direction = dir_;
    // The head faces the gaze (a fixed yaw/pitch offset would be as good: the server needs ᵁD).
    g.head_orientation = Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitX(), dir_);
    return g;
  }
  double rate_hz() const override { return c_.rate_hz; }
  std::string describe() const override { return "scripted(seed=" + std::to_string(c_.seed) + ")"; }

 private:
  enum class Mode { fixation, saccade, pursuit };

  Eigen::Vector3d target_dir() {
    std::uniform_real_distribution<double> u(0, 1);
    Eigen::Vector3d p_O;
    for (int a = 0; a < 3; ++a) p_O[a] = c_.scene.min_m[a] + u(rng_) * (c_.scene.max_m[a] - c_.scene.min_m[a]);
    Eigen::Vector3d d = frames::point_U_from_O(p_O) - head_U_;
    if (d.norm() < 1e-6) d = Eigen::Vector3d::UnitX();
    return d.normalized();
  }

  void next_phase(double t) {
    std::uniform_real_distribution<double> u(0, 1);
    const double r = u(rng_);
    if (r < 0.8) {  // saccade to a new target, then fixate there
      mode_ = Mode::saccade;
      goal_ = target_dir();
      phase_end_ = t + 0.2 + 0.4 * u(rng_);
    } else {  // smooth pursuit of a target drifting about a random axis
      mode_ = Mode::pursuit;
      pursuit_axis_ = dir_.cross(Eigen::Vector3d(u(rng_) - 0.5, u(rng_) - 0.5, u(rng_) - 0.5)).normalized();
      if (!pursuit_axis_.allFinite()) pursuit_axis_ = Eigen::Vector3d::UnitZ();
      goal_ = dir_;
      phase_end_ = t + 0.5 + u(rng_);
    }
  }

  ScriptedGazeConfig c_;
  std::mt19937 rng_;
  Eigen::Vector3d head_U_, dir_, goal_, pursuit_axis_ = Eigen::Vector3d::UnitZ();
  Mode mode_ = Mode::fixation;
  double phase_end_ = 0, last_t_ = 0;
};

}  // namespace

std::unique_ptr<GazeSource> make_scripted_gaze(const ScriptedGazeConfig& cfg) { return std::make_unique<ScriptedGaze>(cfg); }

}  // namespace fovea::client
