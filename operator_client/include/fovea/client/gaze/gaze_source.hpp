#pragma once
// Gaze input of the operator site: head pose ᵁH and gaze direction ᵁD in Unreal's frame U
// (left-handed, z up, centimetres), sampled at the eye tracker's rate.
#include <Eigen/Geometry>
#include <memory>
#include <optional>
#include <string>

namespace fovea::client {

struct Gaze {
  Eigen::Vector3d head_position_cm = Eigen::Vector3d::Zero();           ///< U
  Eigen::Quaterniond head_orientation = Eigen::Quaterniond::Identity();  ///< U
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();                  ///< U, unit (Eq. 2 applied)
};

/// Scene extent (map frame O, metres) that a generated gaze should look into.
struct SceneBox {
  Eigen::Vector3d min_m = Eigen::Vector3d(-1, -1, 1), max_m = Eigen::Vector3d(1, 1, 4);
};

/// Not thread-safe: one reader.
class GazeSource {
 public:
  virtual ~GazeSource() = default;
  /// The gaze at time t (seconds since the source started); nullopt when the source has nothing
  /// (an idle UDP source, a trace that ended).
  virtual std::optional<Gaze> at(double t_s) = 0;
  /// Sample rate in Hz the client should poll at.
  virtual double rate_hz() const = 0;
  virtual std::string describe() const = 0;
};

/// A synthetic eye at 120 Hz like the Vive Pro Eye: fixations (200–600 ms, with 0.1° tremor),
/// saccades between them (~500°/s), and phases of smooth pursuit (a target moving at ~10°/s).
/// The head sits at `head_O_m` (map frame) and the targets are drawn inside the scene box;
/// deterministic for a seed.
struct ScriptedGazeConfig {
  SceneBox scene;
  Eigen::Vector3d head_O_m = Eigen::Vector3d::Zero();
  unsigned seed = 1;
  double rate_hz = 120.0;
};
std::unique_ptr<GazeSource> make_scripted_gaze(const ScriptedGazeConfig& cfg);

/// A recorded trace, CSV with a header line:
///   t_s,head_x_cm,head_y_cm,head_z_cm,head_qx,head_qy,head_qz,head_qw,gaze_x,gaze_y,gaze_z
/// (Unreal's frame; gaze already in U, Eq. 2). Interpolated linearly (direction renormalized);
/// `loop` restarts it at the end. Throws InputError "<path>:<line>: ..." for bad rows, a zero gaze,
/// or time going backwards.
std::unique_ptr<GazeSource> make_trace_gaze(const std::string& path, bool loop);

/// UDP input from an external tracker or engine plugin on 127.0.0.1:port (or any address with
/// bind_any). Datagram (96 bytes, little-endian): magic "FVGZ", version u32 = 1, sender time ns
/// i64, head position cm f64×3, head quaternion x y z w f64×4, gaze direction f64×3, all in U.
/// The latest valid datagram wins; malformed ones are counted and ignored.
std::unique_ptr<GazeSource> make_udp_gaze(unsigned short port, bool bind_any = false);

/// The gaze sources by name (gaze_sources.cpp holds the table: a new source is one entry there):
/// "scripted", "trace:FILE", "udp:PORT" → source. Throws InputError naming `where` for an unknown
/// spec or a source that cannot be made (a missing trace, a bad or busy port).
std::unique_ptr<GazeSource> make_gaze_source(const std::string& spec, const ScriptedGazeConfig& scripted,
                                             const std::string& where = "--gaze");
/// Whether the source `spec` names needs the scene box of the server's welcome (the scripted gaze
/// does); the others are made before connecting, so that a bad one fails before any streaming.
/// Throws InputError naming `where` for an unknown spec.
bool gaze_needs_scene(const std::string& spec, const std::string& where = "--gaze");

}  // namespace fovea::client
