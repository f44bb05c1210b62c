#pragma once
// 3D point partitioning (Algorithm 1, Eq. 7): concentric cones around the gaze ray.
#include <Eigen/Core>
#include <bit>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

#include "fovea/common/point.hpp"

namespace fovea {

/// Gaze ray in the map frame: eye position H (metres) and direction L (need not be unit).
struct GazeRay {
  Eigen::Vector3d eye = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
};

struct ConeLabels;

/// The per-point rule of partition() (Algorithm 1, Eq. 7), for every caller that classifies points
/// one at a time (partition() itself and the multi-resolution selection, lod_map.hpp), so that both
/// put a point in the same region with the same arithmetic. Construct once per frame; cheap, pure.
class ConeClassifier {
 public:
  /// Throws std::invalid_argument on a zero or non-finite direction, no regions or more than 16.
  ConeClassifier(const GazeRay& ray, std::span<const double> outer_deg, double fovea_deg = 5.0);

  std::size_t regions() const { return n_; }
  /// Region of a point (see partition()); `in_fovea` tells whether it is inside the fovea cone.
  std::uint8_t classify(const Point& p, bool& in_fovea) const {
    const double vx = p.x - hx_, vy = p.y - hy_, vz = p.z - hz_;
    const double h = vx * lx_ + vy * ly_ + vz * lz_;  // |HB| signed (HB·L)
    std::uint8_t k = last_;
    in_fovea = false;
    if (h > 0) {
      // |PB|² = |HP × L|² (Eq. 7 with a unit L).
      const double cx = vy * lz_ - vz * ly_, cy = vz * lx_ - vx * lz_, cz = vx * ly_ - vy * lx_;
      const double d2 = cx * cx + cy * cy + cz * cz;
      const double h2 = h * h;
      for (std::uint8_t j = 0; j < last_; ++j) {
        if (d2 <= t2_[j] * h2) {
          k = j;
          break;
        }
      }
      in_fovea = d2 <= fovea_t2_ * h2;
    }
    return k;
  }

  /// classify() for every point of `cloud`, in one pass: see ConeLabels. The same operations in the
  /// same order as classify() (four points at a time with AVX2 where the CPU has it), so every point
  /// gets the region classify() gives it.
  void classify(std::span<const Point> cloud, ConeLabels& out) const;

  /// The points of `cloud` inside the fovea cone (classify()'s `in_fovea`) and the sum of their
  /// positions, in input order: the same count and the same doubles as classify(std::span,
  /// ConeLabels&) leaves in fovea_cone_points / fovea_cone_sum, in one pass that writes nothing per
  /// point (d0 alone, Eq. 9–10).
  void fovea_cone(std::span<const Point> cloud, std::size_t& points, Eigen::Vector3d& sum) const;

  /// Replaces `out` with the points of `cloud`, in input order, that every classifier of `cones`
  /// puts in its region 0 (classify() == 0: in front of its eye and within its first bound, boundary
  /// and tolerance as partition()); a classifier of one region holds every point. One pass over
  /// `cloud` (AVX2 where the CPU has it), nothing copied but what is kept; reuses `out`'s capacity.
  static void select_first_region(std::span<const ConeClassifier> cones, std::span<const Point> cloud, Cloud& out);

 private:
  double hx_, hy_, hz_, lx_, ly_, lz_;
  double t2_[16];
  double fovea_t2_;
  std::size_t n_;
  std::uint8_t last_;
};

/// Each point's region, as ConeClassifier::classify(std::span) leaves it.
struct ConeLabels {
  std::vector<std::uint8_t> labels;   ///< region of each input point, in input order
  std::size_t fovea_cone_points = 0;  ///< points inside the fovea cone
  Eigen::Vector3d fovea_cone_sum = Eigen::Vector3d::Zero();  ///< sum of their positions, in input order

  /// Calls f(region, first, end) for each run [first, end) of consecutive points of one region, in
  /// input order.
  template <class F>
  void for_each_run(F&& f) const {
    const std::size_t n = labels.size();
    for (std::size_t i = 0, j; i < n; i = j) {
      j = run_end(labels.data(), i + 1, n, labels[i]);
      f(labels[i], i, j);
    }
  }

  /// The first index from `j` on (up to `n`) whose label is not `v`: eight labels a step (one
  /// 64-bit compare; a depth image's rows give runs of hundreds), then one at a time.
  static std::size_t run_end(const std::uint8_t* l, std::size_t j, std::size_t n, std::uint8_t v) {
    if constexpr (std::endian::native == std::endian::little) {
      const std::uint64_t all = 0x0101010101010101ull * v;
      for (; j + 8 <= n; j += 8) {
        std::uint64_t w;
        std::memcpy(&w, l + j, 8);
        if (const std::uint64_t x = w ^ all) return j + static_cast<std::size_t>(std::countr_zero(x) >> 3);
      }
    }
    while (j < n && l[j] == v) ++j;
    return j;
  }
};

struct PartitionResult {
  std::vector<Cloud> regions;           ///< one cloud per region, in input order
  std::size_t fovea_cone_points = 0;    ///< points inside the 5° fovea cone (whatever the profile)
  Eigen::Vector3d fovea_cone_sum = Eigen::Vector3d::Zero();  ///< sum of their positions
};

/// Assigns each point to the first region k with |PB| <= tan(outer_k)·|HB| (boundary included),
/// where B is the projection of P on the gaze ray. Points with HB·L <= 0 (at or behind the eye)
/// go to the outermost region. `outer_deg` are the regions' outer half-angles, strictly increasing;
/// a bound >= 90° holds every point in front of the eye. Also accumulates the points inside the
/// `fovea_deg` cone for d0 (Eq. 9–10). Throws std::invalid_argument on a zero direction or more
/// than 16 regions. Pure; this overload reuses the capacity of `out`'s clouds (no allocation in a
/// steady frame loop).
void partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
               PartitionResult& out, double fovea_deg = 5.0);

PartitionResult partition(std::span<const Point> cloud, const GazeRay& ray, std::span<const double> outer_deg,
                          double fovea_deg = 5.0);

/// Where d0 came from.
enum class D0Source { fovea_centroid, gaze_hit, cloud_centroid, none };
const char* to_string(D0Source s);

struct D0 {
  double d0_m = 0;
  D0Source source = D0Source::none;
};

/// d0 = |H − centroid of the fovea cone|; if that cone is empty, |H − gaze hit| when a hit is
/// given, else |H − centroid of the whole cloud|.
D0 fovea_distance(const PartitionResult& part, std::span<const Point> cloud, const GazeRay& ray,
                  const Eigen::Vector3d* gaze_hit);
/// The same from the fovea cone's point count and position sum. `cloud_sum` (may be null): the sum
/// of `cloud`'s positions as cloud_position_sum() gives it, for a cloud that is the map of many
/// frames (MapSnapshot::points_sum); without it the last fallback sums the cloud (one pass).
D0 fovea_distance(std::size_t fovea_cone_points, const Eigen::Vector3d& fovea_cone_sum, std::span<const Point> cloud,
                  const GazeRay& ray, const Eigen::Vector3d* gaze_hit, const Eigen::Vector3d* cloud_sum = nullptr);

/// The sum of the cloud's positions in input order, in doubles: the whole-cloud centroid's
/// numerator of fovea_distance()'s last fallback (the same additions, so the same bits).
Eigen::Vector3d cloud_position_sum(std::span<const Point> cloud);

}  // namespace fovea
