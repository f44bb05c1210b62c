#pragma once
// Which parts of a live map changed, for region reuse (issue 18, docs/RATE.md): the map's points
// binned into coarse cubic cells, each with the map version its content last changed in. A region
// the operator decoded at map version v still stands for the current map when no cell changed
// after v could hold a point of the region's cone (around the gaze the region was built for).
// A cell's content is an order-independent digest of its points (count and a sum of per-point
// hashes), so a snapshot that lists the same points in another order changes nothing.
// Immutable once built; thread-safe to read.
#include <cstdint>
#include <memory>
#include <span>
#include <unordered_map>
#include <vector>

#include "fovea/common/partition.hpp"
#include "fovea/common/point.hpp"

namespace fovea::rate {

class CellVersions {
 public:
  static constexpr double kDefaultCellM = 0.25;

  /// The cells of `points` at map version `version`: a cell whose points are those it had in
  /// `prev` keeps its version there, any other (changed, new, or emptied since) gets `version`.
  /// `prev` null (or of another cell size): every cell is new. Throws std::invalid_argument on a
  /// cell size that is not positive and finite, or a version not above prev's.
  static std::shared_ptr<const CellVersions> next(const CellVersions* prev, std::span<const Point> points,
                                                  std::uint64_t version, double cell_m = kDefaultCellM);

  /// Whether a cell changed after map version `since` may hold a point at an angle within
  /// [inner_deg, outer_deg] of `ray` (the cell's bounding sphere against the cone band; a cell the
  /// eye is inside counts). Conservative: false means no changed point lies in the band.
  bool changed_within(std::uint64_t since, const GazeRay& ray, double inner_deg, double outer_deg) const;

  std::uint64_t version() const { return version_; }
  double cell_m() const { return cell_m_; }
  std::size_t cells() const { return cells_.size(); }
  /// Cells whose version is this one (changed in the last step).
  std::size_t changed_cells() const;

 private:
  struct Cell {
    std::uint64_t digest = 0;
    std::uint32_t count = 0;
    std::uint64_t version = 0;
  };
  double cell_m_ = kDefaultCellM;
  std::uint64_t version_ = 0;
  std::unordered_map<std::uint64_t, Cell> cells_;  ///< by packed cell index
  /// (version, key) of every cell, newest first: changed_within stops at the first one not newer.
  std::vector<std::pair<std::uint64_t, std::uint64_t>> by_version_;
};

}  // namespace fovea::rate
