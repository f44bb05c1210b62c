#pragma once
// Embree gaze ray caster: the map's points (surfels) as oriented discs, answering the gaze ray
// from eye H along L with the hit G (Algorithm 1's ray L = H→G, and d0 when the fovea cone is
// empty). Embree stays behind a pimpl so that its headers never leak into other translation units.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <utility>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea::server {

/// One disc: centre (map frame, metres), unit normal and radius (metres), and the surfel's colour
/// (8-bit sRGB) when it came from the live map's change feed (the live multi-resolution map reads
/// it; the ray casters do not).
struct Disc {
  Eigen::Vector3f center;
  Eigen::Vector3f normal;
  float radius_m;
  std::array<std::uint8_t, 3> rgb{};
};

/// Changes to a set of keyed discs between two moments (the live map's stable surfels between two
/// fused frames): the feed from fusion::SurfelMap to an incrementally updated ray caster.
/// Keys are unique for a map's lifetime and never reused. A key in `removed` was reported in an
/// earlier `upserted` (it left the set: removed, merged, evicted, or no longer stable); a key in
/// `upserted` is new to the set or replaces its earlier disc (it moved or changed enough to matter
/// for a gaze hit). A key appears at most once per DiscChanges, in one of the two lists.
struct DiscChanges {
  std::vector<std::uint64_t> removed;
  std::vector<std::pair<std::uint64_t, Disc>> upserted;
  bool empty() const { return removed.empty() && upserted.empty(); }
};

struct GazeHit {
  Eigen::Vector3d point;      ///< hit G, map frame, metres
  double distance_m;          ///< |H − G|
  /// The disc that was hit. GazeRaycaster: its index in the span given to build()/build_facing().
  /// A LiveRaycaster view: its DiscChanges key truncated to 32 bits (use `key` for the full key).
  std::uint32_t surfel_id;
  /// GazeRaycaster: the same index as surfel_id. A LiveRaycaster view: the disc's DiscChanges key.
  std::uint64_t key;
};

/// What a map snapshot casts the gaze ray into: a one-time build (GazeRaycaster) or one committed
/// view of the incrementally updated live caster (LiveRaycaster, live_raycaster.hpp). Once
/// published (held as const) cast() and size() may be called from any number of threads.
class GazeCaster {
 public:
  virtual ~GazeCaster() = default;

  /// Nearest hit along eye + t·dir, t in (0, max_distance_m]; nullopt when nothing is hit or
  /// dir is zero.
  std::optional<GazeHit> cast(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                              double max_distance_m = 1e4) const {
    return cast_ray(eye, dir, max_distance_m);
  }
  /// Discs in the scene (invalid discs given to a build or commit are not).
  virtual std::size_t size() const = 0;

 protected:
  virtual std::optional<GazeHit> cast_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                                          double max_distance_m) const = 0;
};

/// One-time build of a whole disc set. Not thread-safe for build(); cast() may be called from
/// several threads once built.
class GazeRaycaster final : public GazeCaster {
 public:
  GazeRaycaster();
  ~GazeRaycaster() override;
  GazeRaycaster(const GazeRaycaster&) = delete;
  GazeRaycaster& operator=(const GazeRaycaster&) = delete;

  /// (Re)builds the scene from discs. An empty span gives a scene that never hits.
  void build(std::span<const Disc> discs);

  /// Builds from a plain cloud without normals: each point becomes a disc of `radius_m` facing
  /// the eye (normal = unit(eye − p)), which is how a static map is ray cast in one-shot mode.
  void build_facing(std::span<const Point> cloud, const Eigen::Vector3d& eye, float radius_m);

  std::size_t size() const override;

 private:
  std::optional<GazeHit> cast_ray(const Eigen::Vector3d& eye, const Eigen::Vector3d& dir,
                                  double max_distance_m) const override;

  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fovea::server
