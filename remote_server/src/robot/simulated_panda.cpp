#include "fovea/server/robot/simulated_panda.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include "fovea/common/error.hpp"

namespace fovea::server::robot {
namespace {

// Largest velocity w ≥ 0 towards a limit d ahead (current velocity v towards it) such that after
// this step — covering (v + w)/2·h — the joint can still brake to rest at deceleration a:
//     (v + w)/2·h + w²/(2a) ≤ d.
double max_velocity_towards_limit(double v, double d, double a, double h) {
  const double c = 2.0 * d - v * h;
  if (c <= 0.0) return 0.0;
  return a * (-0.5 * h + std::sqrt(0.25 * h * h + c / a));
}

}  // namespace

void validate(const SimulatedPandaConfig& c, const std::string& where) {
  auto fail = [&](const std::string& what) { throw_input_error(where, what); };
  if (!(c.rate_hz > 0.0 && std::isfinite(c.rate_hz))) fail("rate_hz must be > 0");
  if (!(c.gripper_max_width_m > 0.0)) fail("gripper_max_width_m must be > 0");
  if (!(c.gripper_speed_m_per_s > 0.0)) fail("gripper_speed_m_per_s must be > 0");
  if (!(c.initial_gripper_width_m >= 0.0 && c.initial_gripper_width_m <= c.gripper_max_width_m)) {
    fail("initial_gripper_width_m must be in [0, gripper_max_width_m]");
  }
  if (!c.initial_q_rad.allFinite() || !fovea::robot::within_position_limits(c.initial_q_rad, c.limits)) {
    std::ostringstream os;
    os << "initial_q_rad [" << c.initial_q_rad.transpose() << "] is outside the joint position limits";
    fail(os.str());
  }
  if (!((c.limits.dq_max_rad_s.array() > 0).all() && (c.limits.ddq_max_rad_s2.array() > 0).all())) {
    fail("velocity and acceleration limits must be > 0");
  }
}

SimulatedPanda::SimulatedPanda(SimulatedPandaConfig config) : config_(std::move(config)) {
  validate(config_, "SimulatedPanda");
  state_.q_rad = config_.initial_q_rad;
  state_.gripper_width_m = config_.initial_gripper_width_m;
  state_.gripper_target_m = config_.initial_gripper_width_m;
}

SimulatedPanda::~SimulatedPanda() { stop_realtime(); }

void SimulatedPanda::command_velocity(const JointVector& dq) {
  std::lock_guard lock(mutex_);
  if (!dq.allFinite()) {
    state_.dq_target_rad_s.setZero();
    return;
  }
  state_.dq_target_rad_s = dq.cwiseMax(-config_.limits.dq_max_rad_s).cwiseMin(config_.limits.dq_max_rad_s);
}

void SimulatedPanda::stop() {
  std::lock_guard lock(mutex_);
  state_.dq_target_rad_s.setZero();
}

void SimulatedPanda::emergency_stop() {
  std::lock_guard lock(mutex_);
  state_.emergency_stopped = true;
  state_.dq_target_rad_s.setZero();
  state_.dq_rad_s.setZero();  // brakes: at once, not ramped
}

void SimulatedPanda::release_emergency_stop() {
  std::lock_guard lock(mutex_);
  state_.emergency_stopped = false;
  state_.dq_target_rad_s.setZero();
}

void SimulatedPanda::command_gripper_width(double width_m) {
  std::lock_guard lock(mutex_);
  if (!std::isfinite(width_m)) return;
  state_.gripper_target_m = std::clamp(width_m, 0.0, config_.gripper_max_width_m);
}

DriverState SimulatedPanda::read() const {
  std::lock_guard lock(mutex_);
  return state_;
}

void SimulatedPanda::step(double h) {
  if (!(h > 0.0)) return;
  std::lock_guard lock(mutex_);
  const JointLimits& lim = config_.limits;
  DriverState& s = state_;
  for (int i = 0; i < fovea::robot::kPandaJoints; ++i) {
    const double a = lim.ddq_max_rad_s2[i];
    const double v = s.dq_rad_s[i];
    double target =
        s.emergency_stopped ? 0.0 : std::clamp(s.dq_target_rad_s[i], -lim.dq_max_rad_s[i], lim.dq_max_rad_s[i]);
    const double up = max_velocity_towards_limit(v, lim.q_max_rad[i] - s.q_rad[i], a, h);
    const double down = max_velocity_towards_limit(-v, s.q_rad[i] - lim.q_min_rad[i], a, h);
    target = std::clamp(target, -down, up);
    double v_new = v + std::clamp(target - v, -a * h, a * h);
    double q_new = s.q_rad[i] + 0.5 * (v + v_new) * h;
    // The braking bound leaves at most a·h²/8 of overshoot from the last partial step; clamp it.
    if (q_new > lim.q_max_rad[i]) {
      q_new = lim.q_max_rad[i];
      if (std::abs(v_new) > a * h) ++s.position_limit_stops;
      v_new = 0.0;
    } else if (q_new < lim.q_min_rad[i]) {
      q_new = lim.q_min_rad[i];
      if (std::abs(v_new) > a * h) ++s.position_limit_stops;
      v_new = 0.0;
    }
    s.q_rad[i] = q_new;
    s.dq_rad_s[i] = v_new;
  }
  const double dw = config_.gripper_speed_m_per_s * h;
  s.gripper_width_m += std::clamp(s.gripper_target_m - s.gripper_width_m, -dw, dw);
  s.time_ns += static_cast<std::int64_t>(std::llround(h * 1e9));
}

void SimulatedPanda::start_realtime(TickHook hook) {
  if (running_.exchange(true)) return;
  thread_ = std::thread([this, hook = std::move(hook)] {
    using clock = std::chrono::steady_clock;
    const auto period =
        std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / config_.rate_hz));
    const double h = 1.0 / config_.rate_hz;
    auto next = clock::now();
    while (running_.load()) {
      const auto now = clock::now();
      if (hook) hook(std::chrono::duration_cast<std::chrono::nanoseconds>(now.time_since_epoch()).count());
      step(h);
      next += period;
      if (clock::now() > next + 10 * period) {  // fell behind (descheduled): skip ahead, do not burst
        overruns_.fetch_add(1);
        next = clock::now() + period;
      }
      std::this_thread::sleep_until(next);
    }
  });
}

void SimulatedPanda::stop_realtime() {
  if (!running_.exchange(false)) return;
  if (thread_.joinable()) thread_.join();
}

}  // namespace fovea::server::robot
