#pragma once
// The built-in synthetic RGB-D source: procedural indoor scenes (in the spirit of ICL-NUIM's living
// room and office, and of the paper's BAL sequence with a moving balloon) rendered along a smooth
// closed camera path, with a Kinect-like noise model. Primary visibility is scan conversion of the
// boxes' faces and the spheres' outlines into a z-buffer, then the exact depth of the primitive seen
// at each pixel centre; Embree ray casting does the same for intrinsics with lens distortion (and on
// request, as the reference).
//
// The scene model (boxes, spheres, materials, motions, camera path) is plain data with no Embree in
// sight, so tests can intersect it analytically and compare with what the renderer drew. All
// positions are in the world frame W (right-handed, y up, metres); camera poses use the optical
// camera frame C of frame.hpp (x right, y down, z forward).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fovea/server/capture/frame.hpp"

namespace fovea::server::capture::synth {

/// SplitMix64's finalizer: the one hash behind the scenes' random layout and the noise model, so
/// that the same seed gives the same scene and the same frames.
inline std::uint64_t mix64(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

/// The scenes make_scene() knows: two static rooms and a room with moving balloons.
inline constexpr const char* kSceneNames[] = {"living_room", "office", "balloon"};

/// Procedural surface patterns, evaluated at the hit point in the primitive's local frame.
enum class Pattern : std::uint8_t {
  kSolid,    ///< base colour with a faint mottle
  kPlanks,   ///< wooden floor boards along local x, per-board tone, grain and dark seams
  kTiles,    ///< square tiles (scale_m) with grout lines in the accent colour
  kStripes,  ///< vertical wallpaper stripes, base/accent
  kChecker,  ///< checkerboard (rugs, cushions)
  kFabric,   ///< fractal noise between base and accent
  kGrain,    ///< wood grain stripes (furniture)
  kScreen,   ///< dark glass with a soft bright patch (monitors, TV)
};

struct Material {
  Eigen::Vector3f base{0.7f, 0.7f, 0.7f};    ///< linear RGB albedo in [0, 1]
  Eigen::Vector3f accent{0.3f, 0.3f, 0.3f};  ///< second colour of the pattern
  Pattern pattern = Pattern::kSolid;
  float scale_m = 0.2f;   ///< pattern feature size, metres
  float emission = 0.0f;  ///< added radiance (lamps, windows), [0, 1]
};

/// A box rotated by `yaw_rad` about +y through its centre. Local frame: x, y, z along its edges.
struct Box {
  Eigen::Vector3d center_m;
  Eigen::Vector3d half_extent_m;
  double yaw_rad = 0.0;
  int material = 0;
  int motion = -1;  ///< index into Scene::motions, −1 = static
};

struct Sphere {
  Eigen::Vector3d center_m;
  double radius_m = 0.1;
  int material = 0;
  int motion = -1;
};

/// Offset of a moving group at time t: Σ_k amplitude_k ⊙ sin(2π·frequency_k·t + phase_k) per axis
/// (two terms so that paths are not a plain ellipse). Smooth and periodic.
struct Motion {
  Eigen::Vector3d amplitude_m[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  Eigen::Vector3d frequency_hz[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  Eigen::Vector3d phase_rad[2] = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};
  Eigen::Vector3d offset_m(double t_s) const;
};

/// Closed smooth camera path with period `period_s` (ω = 2π/period): the eye moves on the Lissajous
/// curve center + (rx·cos ωt, ry·sin 2ωt, rz·sin ωt) and turns its head smoothly:
/// yaw(t) = yaw0 + yaw_amplitude·sin(ωt + 0.4) about +y (0 = looking along −z, positive = to the
/// left), pitch(t) = pitch0 + pitch_amplitude·sin(2ωt + 1.1) (positive = up). No roll.
struct Trajectory {
  Eigen::Vector3d center_m{0, 1.4, 0};
  Eigen::Vector3d radius_m{1.0, 0.1, 0.8};
  double yaw0_rad = 0.0, yaw_amplitude_rad = 1.2;
  double pitch0_rad = -0.3, pitch_amplitude_rad = 0.1;
  double period_s = 30.0;
  Eigen::Vector3d eye_m(double t_s) const;
  /// Camera-to-world pose at time t (C: x right, y down, z forward; x stays horizontal).
  Eigen::Isometry3d T_world_camera(double t_s) const;
};

struct Scene {
  std::string name;
  std::vector<Material> materials;
  std::vector<Box> boxes;
  std::vector<Sphere> spheres;
  std::vector<Motion> motions;
  Eigen::Vector3d light_m{0, 2.5, 0};  ///< point light, W
  Eigen::AlignedBox3d interior;        ///< free space of the room (inside the walls)
  Trajectory trajectory;

  /// Boxes and spheres at time t (moving ones displaced by their motion; `motion` kept).
  Scene at(double t_s) const;
  bool dynamic() const { return !motions.empty(); }
};

/// Builds a named scene ("living_room", "office", "balloon"); `seed` varies the small random details
/// (book colours, object placement jitter). Throws InputError naming `where` for an unknown name.
Scene make_scene(const std::string& name, std::uint64_t seed, const std::string& where = "synthetic.scene");

/// Albedo (linear RGB) of a material at a point given in the primitive's local frame, on a face with
/// the given local normal.
Eigen::Vector3f albedo(const Material& m, const Eigen::Vector3d& p_local, const Eigen::Vector3d& n_local);

/// Kinect (v1) style depth noise. Applied in this order to the exact depth z at a pixel whose ray
/// meets the surface at incidence angle θ (0 = head on):
///  1. dropped (0) if z is outside [min_depth_m, max_depth_m];
///  2. dropped with a probability that ramps linearly from 0 at θ = grazing_start_deg to 1 at
///     grazing_full_deg (no return from surfaces seen edge-on);
///  3. dropped with probability edge_dropout at depth discontinuities: where a 4-neighbour's exact
///     depth differs by more than edge_jump_m + edge_jump_rel·z (the projector shadow at edges);
///  4. z + σ(z, θ)·n, n ~ N(0, 1) approximated by a sum of four uniforms (so |n| ≤ 2√3), with
///     σ(z, θ) = sigma_a_m + sigma_b_per_m2·(z − sigma_z0_m)² + sigma_angle_m·θ²/(π/2 − θ)²/√z
///     (the axial model of Nguyen, Izadi & Lovell 2012);
///  5. quantized in disparity: d = baseline_m·disparity_focal_px/z in 1/subpixel pixels, rounded,
///     back to depth (steps of z²/(b·f·subpixel): ~3 mm at 1 m, ~26 mm at 3 m).
/// Colour gets σ = colour_sigma (8-bit levels) of the same approximate Gaussian per channel.
/// Disabled, depth is exact (float) for every hit and colour is noise free.
struct NoiseModel {
  bool enabled = true;
  double min_depth_m = 0.45, max_depth_m = 7.0;
  double grazing_start_deg = 72.0, grazing_full_deg = 86.0;
  double edge_jump_m = 0.04, edge_jump_rel = 0.03, edge_dropout = 0.7;
  double sigma_a_m = 0.0012, sigma_b_per_m2 = 0.0019, sigma_z0_m = 0.4, sigma_angle_m = 0.0001;
  double baseline_m = 0.075, disparity_focal_px = 580.0, subpixel = 8.0;
  double colour_sigma = 2.0;

  double sigma_m(double z_m, double incidence_rad) const {
    const double th = incidence_rad < 1.52 ? incidence_rad : 1.52, g = 1.5707963267948966 - th;
    return sigma_a_m + sigma_b_per_m2 * (z_m - sigma_z0_m) * (z_m - sigma_z0_m) +
           sigma_angle_m * th * th / (g * g * std::sqrt(z_m > 0.1 ? z_m : 0.1));
  }
  double quantization_step_m(double z_m) const;  ///< depth step of one disparity unit at z
  /// Largest |measured − exact| the model can produce at z, θ (noise bound + half a step).
  double max_error_m(double z_m, double incidence_rad) const;
};

/// How primary visibility is computed: scan conversion (pinhole intrinsics only; with distortion the
/// source falls back to Embree) or Embree ray casting (the reference, any intrinsics).
enum class Renderer : std::uint8_t { kRaster, kEmbree };

struct SyntheticOptions {
  std::string scene = "living_room";
  Renderer renderer = Renderer::kRaster;
  std::uint64_t seed = 1;
  NoiseModel noise;
  Intrinsics intrinsics;     ///< default: 640×480, fx = fy = 525, cx = 319.5, cy = 239.5
  double rate_hz = 30.0;     ///< frame i has timestamp i/rate_hz (rounded to the microsecond)
  std::uint64_t frames = 0;  ///< sequence length, 0 = unbounded
  int threads = 2;           ///< render threads, ≥ 1 (results do not depend on it)
  double trajectory_period_s = 30.0;
};

/// Per-pixel by-products of the last rendered frame (for tests and tools).
struct RenderAux {
  std::vector<float> exact_depth_m;  ///< noise-free z, 0 where no surface was hit
  std::vector<float> incidence_rad;  ///< angle between ray and surface normal
  std::vector<float> normal_world;   ///< 3 floats per pixel, unit surface normal facing the camera
  double trace_ms = 0;               ///< wall time of the visibility (raster or ray cast) and shading pass
  double noise_ms = 0;               ///< wall time of the noise and colour conversion pass
};

/// Renders frame i at t = timestamp: colour (Lambert + ambient, procedural albedo, sRGB), depth
/// with the noise model, ground-truth pose. Deterministic for (scene, seed, intrinsics, noise,
/// frame index), whatever the thread count. Not thread-safe (one caller); uses `threads` workers
/// inside read().
class SyntheticSource final : public FrameSource {
 public:
  /// Throws InputError for an unknown scene or bad options (naming `where`).
  explicit SyntheticSource(const SyntheticOptions& options, const std::string& where = "source");
  ~SyntheticSource() override;

  bool read(Frame& out) override;
  std::uint64_t skip(std::uint64_t n) override;  ///< moves the cursor (renders nothing)
  void rewind() override;
  SourceInfo info() const override;

  /// Renders frame `index` directly (does not move the cursor).
  void render(std::uint64_t index, Frame& out);
  const Scene& scene() const;
  const SyntheticOptions& options() const;
  const RenderAux& last_aux() const;  ///< of the last render()/read()
  std::int64_t timestamp_ns(std::uint64_t index) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fovea::server::capture::synth
