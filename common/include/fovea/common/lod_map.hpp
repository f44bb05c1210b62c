#pragma once
// Multi-resolution map (issue 20): a sparse octree over the map whose every node holds the sums of
// its points' positions and colours, so that a node stands for the centroid and mean colour of its
// points (Eq. 13 with the node as the voxel), and a per-frame selection by cone that reads only the
// nodes the frame needs, so its cost follows the points sent, not the map.
//
// Structure. Cells are aligned to an anchor A (a point of the map frame, in double). A node of
// level l is a cube of edge e·2^l (e = LodMapConfig::leaf_edge_m, a power of two of metres); roots
// (level root_level) sit in a small sorted table. A node with at most leaf_points points, or of
// level 0, is a leaf and keeps its points as they are; a fuller one has children. So the tree is
// as deep as the points are dense, and its shape is a function of the point set alone. Each node
// sums its points' offsets inside its own cube in fixed point (2^-20 m ≈ 0.95 µm steps) and their
// colours, in unsigned integers: the sums do not depend
// on the order points arrived in, so a map updated change by change equals one built at once, bit
// for bit. Positions are kept relative to A, so centroids keep their precision kilometres away from
// the map frame's origin (points must lie within 2^17 m = 131 km of A, at most 2^24 points).
//
// Memory (bounded, stated by memory()): 32 B per point (the point, its leaf links and its key),
// 48 B per node and 32 B per inner node (its 8 child links), plus for a keyed map (built from keyed
// points, or after the first apply()) a key table of 16 B a slot at a load of at most 1/2. Leaves
// hold on average several points, so there are fewer nodes than points (office1: docs/LOD.md).
// Plus the per-level cell arrays (cells()): 28 B a cell, every occupied cell of each level from the
// finest with at most LodMapConfig::level_cells_max (1/2) cells a point up to root_level − 1 (on
// office1 and its tilings about 0.57 cells, 16 B, a point: docs/LOD.md). Bound: no level built holds
// more cells than level_cells_max a point and there are at most root_level of them, so at most
// level_cells_max · root_level · 28 B a point (196 B at the defaults, for points too sparse to share
// cells at any level; coarser levels of real maps shrink about fourfold a level).
//
// Thread-safety: a LodMap is not thread-safe for build()/apply(); const members (and LodSelector
// runs over one const map) may run from any number of threads.
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <vector>

#include "fovea/common/foveate.hpp"
#include "fovea/common/parallel.hpp"
#include "fovea/common/point.hpp"

namespace fovea {

struct LodMapConfig {
  /// Edge of the smallest cells (metres), rounded to a power of two (2^-9 m = 1.95 mm by default).
  double leaf_edge_m = 1.0 / 512;
  int root_level = 14;       ///< roots are leaf_edge_m·2^root_level (32 m by default), 1..20
  std::uint32_t leaf_points = 8;  ///< a node with more points than this has children, 1..1024
  /// Per-level cell arrays (LodMap::cells()): built for every level from the finest one with at
  /// most this many occupied cells a point up to root_level − 1, whenever the map is laid out
  /// (build(), compact()). 0: none (the selection then walks the tree down to points). [0, 1].
  double level_cells_max = 0.5;
  /// Cell anchor A in the map frame (metres). When unset (NaN), build() takes the centre of the
  /// cloud's bounding box rounded to metres and apply() on an empty map its first point's.
  Eigen::Vector3d anchor = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
};

/// One point of a keyed map (the live map's surfels: keys unique for the map's lifetime).
struct KeyedPoint {
  std::uint64_t key;
  Point point;
};

/// A node as seen from outside (tests, tools): its cell at its level, point count, centroid (map
/// frame, metres) and mean colour.
struct LodNodeView {
  std::array<std::int32_t, 3> cell;
  std::uint32_t count;
  Eigen::Vector3d centroid;
  std::array<std::uint8_t, 3> rgb;
  bool operator==(const LodNodeView&) const = default;
};

struct LodMemory {
  std::size_t points = 0, nodes = 0, inner_nodes = 0;
  std::size_t cells = 0;       ///< cells of the per-level cell arrays (LodMap::cells())
  std::size_t cell_bytes = 0;  ///< their share of `bytes`
  std::size_t bytes = 0;  ///< what the structure holds allocated (capacities, not sizes)
};

/// One occupied cell of a level of the map's cell arrays (LodMap::cells()): the centroid of its
/// points relative to the anchor (metres, from the fixed-point sums, rounded to float: 2 µm at
/// 30 m from the anchor) and their colour sums; its count is the gap to the next cell's first slot.
struct LodCell {
  float x, y, z;
  std::uint32_t sr, sg, sb;
};

/// Every occupied cell of one level (edge leaf_edge·2^level) in the order of the points' slots
/// (the Morton order of a laid-out map): cell i holds the slots [first[i], first[i + 1]), so a node
/// of a coarser level whose points are the run [f, f + count) holds exactly the cells whose first
/// slot lies in that run (a leaf's points included: its cells are those of its points).
struct LodLevelCells {
  int level = 0;
  std::vector<std::uint32_t> first;  ///< cells + 1 entries, the last = the points laid out
  std::vector<LodCell> cells;
  std::size_t size() const { return cells.size(); }
  std::uint32_t count(std::size_t i) const { return first[i + 1] - first[i]; }
};

class LodMap {
 public:
  /// Throws std::invalid_argument for a leaf edge outside [0.1 mm, 1 m] or root_level outside 1..20.
  explicit LodMap(LodMapConfig config = {});

  /// Replaces the content with `cloud`, point i keyed i. Throws std::invalid_argument for a
  /// non-finite point, one farther than 131 km from the anchor or more than 2^24 points.
  void build(std::span<const Point> cloud);
  /// Replaces the content with keyed points (keys unique, else std::invalid_argument).
  void build(std::span<const KeyedPoint> points);
  /// Keyed changes (the live map's change feed): every key of `removed` leaves the map (unknown
  /// keys are ignored: they may have been dropped before); every upserted key is added or replaces
  /// its point. Cost O((removed + upserted)·root_level), whatever the map's size.
  void apply(std::span<const std::uint64_t> removed, std::span<const KeyedPoint> upserted);

  /// Lays the map out as build() does (points in the Morton order of their cells, nodes depth
  /// first), so that ranges() holds again after apply(): the selection then copies runs of points
  /// instead of walking the leaves' lists. The points, keys, shape and sums are unchanged.
  /// O(points + nodes); a no-op when ranges() holds.
  void compact();

  std::size_t size() const { return points_; }
  const LodMapConfig& config() const { return cfg_; }
  const Eigen::Vector3d& anchor() const { return anchor_; }
  double edge_m(int level) const { return leaf_edge_m_ * static_cast<double>(1u << level); }
  /// Whether a node of `level` keeps its points (no children).
  bool is_leaf(std::uint32_t count, int level) const { return level == 0 || count <= cfg_.leaf_points; }
  /// Centroid of the whole map (map frame), zero for an empty map.
  Eigen::Vector3d centroid() const;
  /// Nodes of one level (0 = the smallest cells; leaves may sit at any level) sorted by cell: two maps
  /// with the same points agree exactly.
  std::vector<LodNodeView> nodes(int level) const;
  /// Every point, in no particular order.
  Cloud points() const;
  LodMemory memory() const;

  // The representation, for LodSelector (lod_map.cpp).
  struct Node {
    std::uint64_t sx, sy, sz;  ///< sums of the points' offsets in the node's cube, fixed-point steps
    std::uint32_t sr, sg, sb;  ///< colour sums
    std::uint32_t count;       ///< points below (0 = free)
    std::uint32_t link;        ///< inner node: child block; leaf: first point slot (kNone: none)
    /// The node's points are the slots [first, first + count); kNone when they are not one run
    /// (the node's points changed by apply() since the last build() or compact()).
    std::uint32_t first;
  };
  struct Link {
    std::uint32_t next, prev;  ///< the leaf's list (kNone at the ends); a free slot: next free
  };
  struct Root {
    std::array<std::int32_t, 3> cell;
    std::uint32_t node;
  };
  static constexpr std::uint32_t kNone = UINT32_MAX;
  static constexpr double kQuantum = 1.0 / 1048576.0;  ///< fixed-point step of positions, metres (2^-20)

  const std::vector<Root>& roots() const { return roots_; }
  const Node& node(std::uint32_t i) const { return nodes_[i]; }
  const std::array<std::uint32_t, 8>& children(const Node& n) const { return blocks_[n.link]; }
  const Point& point(std::uint32_t slot) const { return pts_[slot]; }
  std::uint32_t next(std::uint32_t slot) const { return links_[slot].next; }
  /// Whether every node's points are one contiguous run of slots (Node::first), in the Morton order
  /// of their cells: true after build() and compact(). apply() breaks the runs of the nodes whose
  /// points it changes (Node::first = kNone: the selection reads their leaves' lists), the others
  /// keep theirs; ranges() is then false.
  bool ranges() const { return ranges_; }
  /// Points removed or upserted by apply() since the last build() or compact().
  std::size_t changes_since_compact() const { return changed_; }
  /// A stamp of the map's layout, unique in the process: set by build() and by a compact() that
  /// lays the map out anew, kept by apply() and by copies; 0 for a map never laid out. While it
  /// stands, a node that holds a run (Node::first != kNone) holds the same points in the same slots
  /// as when it was set (apply() clears the runs of the nodes whose points it changes), so
  /// (layout_id(), first, count) names those points for as long as they exist: a server encodes
  /// such a run once and sends the bytes in many frames and to many operators (RegionPart).
  std::uint64_t layout_id() const { return layout_id_; }
  /// A node's points when it holds a run (Node::first != kNone).
  std::span<const Point> range(const Node& n) const { return {pts_.data() + n.first, n.count}; }
  /// The cell array of `level` as the map was last laid out (build(), compact()), nullptr when that
  /// level has none (finer than the finest built, see LodMapConfig::level_cells_max, or the map was
  /// never laid out). A node that holds a run (Node::first != kNone: its points are those of the
  /// layout, apply() clears it on the nodes it changes) holds exactly the cells of any finer level
  /// whose first slot lies in its run; the other nodes' cells are stale.
  const LodLevelCells* cells(int level) const {
    return level >= cells_lo_ && level - cells_lo_ < static_cast<int>(cells_.size()) ? &cells_[level - cells_lo_] : nullptr;
  }
  int root_level() const { return cfg_.root_level; }
  /// Centroid of a node of `level` whose cube is `cell`, relative to the anchor (metres).
  Eigen::Vector3d local_centroid(const Node& n, int level, const std::array<std::int32_t, 3>& cell) const {
    const double e = edge_m(level), c = n.count;
    return {cell[0] * e + static_cast<double>(n.sx) / c * kQuantum, cell[1] * e + static_cast<double>(n.sy) / c * kQuantum,
            cell[2] * e + static_cast<double>(n.sz) / c * kQuantum};
  }

 private:
  struct Fixed {
    std::int64_t x, y, z;
  };
  Fixed to_fixed(const Point& p, const char* where) const;
  std::array<std::int32_t, 3> cell(const Fixed& f, int level) const;
  unsigned octant(const Fixed& f, int level) const;  ///< child of a level-`level` node holding f
  void add(Node& n, const Fixed& f, int level, const Point& p, int sign);
  void clear();
  void build_points(std::span<const KeyedPoint> points);
  void set_anchor(const Eigen::Vector3d& a);
  void insert(const Point& p, std::uint32_t slot);
  void insert_below(std::uint32_t node, int level, const Fixed& f, const Point& p, std::uint32_t slot);
  std::uint32_t child(std::uint32_t node, unsigned oct);  ///< creates it when missing
  void erase(std::uint32_t slot);
  void collapse(std::uint32_t node, int level);
  std::uint32_t new_node();
  std::uint32_t new_block();
  std::uint32_t new_slot();
  // Key table (open addressing, linear probing, backward-shift deletion): key -> slot.
  std::uint32_t* find_key(std::uint64_t key);
  void put_key(std::uint64_t key, std::uint32_t slot);
  void erase_key(std::uint64_t key);
  void ensure_keyed();

  LodMapConfig cfg_;
  Eigen::Vector3d anchor_ = Eigen::Vector3d::Zero();
  bool anchored_ = false;
  double leaf_edge_m_ = 0;
  int leaf_shift_ = 0;       ///< leaf edge = 2^leaf_shift_ fixed-point steps
  std::vector<Root> roots_;  ///< sorted by cell
  std::vector<Node> nodes_;
  std::vector<std::array<std::uint32_t, 8>> blocks_;
  std::vector<Point> pts_;   ///< by slot
  std::vector<Link> links_;  ///< by slot
  bool ranges_ = false;
  std::size_t changed_ = 0;
  std::uint64_t layout_id_ = 0;
  void new_layout();
  void set_ranges();
  void relayout();
  void build_cells();
  std::vector<LodLevelCells> cells_;  ///< levels cells_lo_.. (build_cells())
  int cells_lo_ = 0;
  std::vector<std::uint32_t> free_nodes_, free_blocks_;
  std::uint32_t free_slots_ = kNone;
  std::size_t points_ = 0;
  // Keys: slot -> key, and the table key -> slot (built on the first apply()).
  std::vector<std::uint64_t> slot_key_;
  struct KeyEntry {
    std::uint64_t key;
    std::uint32_t slot;  ///< kNone: empty
  };
  std::vector<KeyEntry> key_table_;
  std::size_t keys_ = 0;
};

/// How a frame was selected.
struct LodSelectStats {
  std::size_t nodes_visited = 0;  ///< nodes whose box was looked at
  std::size_t nodes_used = 0;     ///< nodes that stood for their points (one centroid each)
  std::size_t points_read = 0;    ///< leaf points read one by one
  std::size_t points_classified = 0;  ///< of those, points of leaves on a region boundary (d0 pass included)
  std::size_t cells_used = 0;     ///< cells of the map's cell arrays added to a sampled region's grid
  std::size_t voxels_merged = 0;  ///< output voxels that more than one chunk of the walk added to
};

struct LodSelectConfig {
  /// A node stands for its points in a sampled region when its edge <= node_fraction × v (edge v,
  /// Eq. 12; then its centroid goes to the voxel that holds it, though some of its points may lie
  /// in the next one); a coarser node adds its cells of the coarsest level of the map's cell arrays
  /// within node_fraction × v when it holds its run of slots (LodMap::cells()), else it stands for
  /// its points when all of them fall into one voxel of the region's grid (then exactly), else its
  /// children (or a leaf's points) are read. The output is resampled on the exact
  /// path's grid of edge v, so every region gets voxels of exactly its Eq. 12 size; smaller
  /// fractions read more nodes and follow the exact centroids more closely, and a tiny one (1e-6)
  /// gives the exact path's voxels and centroids (to float rounding). (0, 1].
  double node_fraction = 0.5;
  /// Angular selection: a node farther from the eye than d0 may be coarser in proportion,
  /// node_fraction·v·|H − node|/d0, i.e. it subtends no more than the Eq. 12 voxel does at d0.
  /// The output then no longer grows with the map behind the fixation (cost flat in map size), but
  /// is coarser than the exact path's far from the eye. Off by default: the exact path's sizes.
  bool angular = false;
  /// Pieces the selection's walk is cut into (1..1024): subtrees in the walk's order, grouped into
  /// this many runs of about equal estimated cost, each selected into its own voxel grids and point
  /// lists (on the selector's executor), then merged region by region in chunk order. The cut
  /// depends on the map and the frame only, so the frame is the same whatever the executor's
  /// threads; a voxel that points of two chunks fall into gets its position sums added in another
  /// order than one walk would (centroids equal to float rounding; counts, colours, voxels and their
  /// order are those of one walk). 1: one walk.
  std::uint32_t chunks = 16;
  /// An unsampled region's node taken whole with at least this many points is reported as a part
  /// of the region (FoveatedRegion::parts: its run of points, named by the map's layout_id() and
  /// its first slot); 0: no parts. The frame's points are the same either way. A part coded on its
  /// own costs about 0.8 KB more than inside its region (1 mm lossless, office1: 3.4 KB against
  /// 2.6 KB for 1,024 points): at 1,024 the fovea of an F2 frame on office1 4×4 has 49 % of its
  /// points in parts for 5.6 % more bytes (docs/LOD.md "Parts").
  std::uint32_t part_min_points = 1024;
};

/// A cone the selection keeps to (region reuse, docs/RATE.md: the rebuilt regions come from the
/// points every reused region leaves inside its own anchor gaze's cone): a point is kept when
/// partition() with regions {inside_deg, 180°} around `ray` puts it in the first (ConeClassifier:
/// in front of the eye, boundary included, its tolerance). inside_deg in (0, 180].
struct KeepCone {
  GazeRay ray;
  double inside_deg = 180;
};

/// Per frame and operator: the same result as Foveator::run() (the exact path: partition, d0,
/// Eq. 12 voxel sizes, voxel centroids), read from a LodMap by cone. d0 is computed as there from
/// the points inside the 5° cone. A node is classified by the eccentricity range of its bounding
/// sphere: one that lies in one region is emitted whole (an unsampled region: its points, one copy
/// of its run of slots; a sampled one: its centroid, or its children, see node_fraction), one that
/// straddles a boundary is descended down to its points, which are classified by the exact path's
/// rule (ConeClassifier), so the partition is the exact one. A sampled region's node coarser than
/// node_fraction·v that holds a run of slots adds its cells of the coarsest level of the map's cell
/// arrays within node_fraction·v (LodMap::cells(): found by a search from where the walk's last
/// search at that level ended) instead of being walked down to its points, so a leaf's points come
/// grouped into cells of that edge as an inner node's do; a node without a run (changed by
/// apply()) or a region whose node_fraction·v is finer than the finest level built is walked. FoveatedFrame::partition_ms is the
/// d0 pass (serial), sampling_ms the selection (its chunks on the executor, see
/// LodSelectConfig::chunks). Not thread-safe: one selector per pipeline thread.
class LodSelector {
 public:
  /// `parallel`: where the chunks of the walk and the regions' merges run (empty: on the caller,
  /// one after the other; the same frame either way).
  explicit LodSelector(LodSelectConfig config = {}, ParallelFor parallel = {});
  ~LodSelector();
  LodSelector(LodSelector&&) noexcept;
  LodSelector& operator=(LodSelector&&) noexcept;
  void set_parallel(ParallelFor parallel);
  /// With `keep` (at most 32 cones), the frame of the points inside every keep cone alone, as
  /// Foveator::run() gives it on those points (d0 from them too; points_in counts them): a node
  /// wholly outside one cone is skipped, one wholly inside all is selected as without cones, one
  /// that straddles a cone is descended to its points, which are tested by the cone's exact rule.
  /// Throws std::invalid_argument for a bad ray, region list or keep cone.
  const FoveatedFrame& run(const LodMap& map, const GazeRay& ray, const Profile& profile,
                           const Eigen::Vector3d* gaze_hit = nullptr, std::span<const KeepCone> keep = {});
  /// d0 (Eq. 9–10) as run() finds it for the same ray, gaze hit and keep cones (its first pass
  /// alone: the 5° cone's nodes and boundary leaves), e.g. for deciding region reuse before
  /// selecting. Pure; thread-safe.
  static D0 d0(const LodMap& map, const GazeRay& ray, const Eigen::Vector3d* gaze_hit = nullptr,
               std::span<const KeepCone> keep = {});
  const LodSelectStats& stats() const { return stats_; }

 private:
  struct Frame;
  struct Work;
  LodSelectConfig cfg_;
  ParallelFor parallel_;
  FoveatedFrame frame_;
  LodSelectStats stats_;
  std::vector<double> outer_;
  std::unique_ptr<Work> work_;  ///< also holds the frame's keep cones
};

}  // namespace fovea
