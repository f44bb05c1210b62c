#include "fovea/common/lod_map.hpp"

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include "fovea/common/partition.hpp"
#include "codec/morton.hpp"

namespace fovea {

namespace {

constexpr double kInvQuantum = 1048576.0;           // 2^20 steps a metre
constexpr double kMaxOffsetM = 131072.0;            // 2^17 m from the anchor
constexpr std::size_t kMaxPoints = std::size_t{1} << 24;  // colour sums of a node fit 32 bits
constexpr double kDeg = 180.0 / std::numbers::pi;

std::uint64_t mix64(std::uint64_t h) {  // MurmurHash3 fmix64
  h ^= h >> 33;
  h *= 0xff51afd7ed558ccdull;
  h ^= h >> 33;
  h *= 0xc4ceb9fe1a85ec53ull;
  return h ^ (h >> 33);
}

std::uint8_t mean8(std::uint64_t sum, std::uint64_t n) { return static_cast<std::uint8_t>((sum + n / 2) / n); }

bool cell_less(const std::array<std::int32_t, 3>& a, const std::array<std::int32_t, 3>& b) { return a < b; }

}  // namespace

// ---------------------------------------------------------------------------------------------
// LodMap

static_assert(sizeof(LodMap::Node) == 48, "the memory stated in lod_map.hpp and docs/LOD.md: 48 B a node");

LodMap::LodMap(LodMapConfig config) : cfg_(config) {
  if (!(cfg_.leaf_edge_m >= 1e-4 && cfg_.leaf_edge_m <= 1.0))
    throw std::invalid_argument("lod map: leaf_edge_m must be in [0.0001, 1] m, got " + std::to_string(cfg_.leaf_edge_m));
  if (cfg_.root_level < 1 || cfg_.root_level > 20)
    throw std::invalid_argument("lod map: root_level must be in 1..20, got " + std::to_string(cfg_.root_level));
  if (cfg_.leaf_points < 1 || cfg_.leaf_points > 1024)
    throw std::invalid_argument("lod map: leaf_points must be in 1..1024, got " + std::to_string(cfg_.leaf_points));
  if (!(cfg_.level_cells_max >= 0 && cfg_.level_cells_max <= 1))
    throw std::invalid_argument("lod map: level_cells_max must be in [0, 1], got " + std::to_string(cfg_.level_cells_max));
  // The leaf edge as a power of two of fixed-point steps.
  leaf_shift_ = std::clamp(static_cast<int>(std::lround(std::log2(cfg_.leaf_edge_m * kInvQuantum))), 7, 20);
  leaf_edge_m_ = std::ldexp(kQuantum, leaf_shift_);
  if (leaf_shift_ + cfg_.root_level > 40) throw std::invalid_argument("lod map: roots larger than 2^20 m");
  if (cfg_.anchor.allFinite()) set_anchor(cfg_.anchor);
}

void LodMap::set_anchor(const Eigen::Vector3d& a) {
  anchor_ = a;
  anchored_ = true;
}

void LodMap::new_layout() {
  static std::atomic<std::uint64_t> next{0};
  layout_id_ = next.fetch_add(1, std::memory_order_relaxed) + 1;
}

void LodMap::clear() {
  roots_.clear();
  nodes_.clear();
  blocks_.clear();
  pts_.clear();
  links_.clear();
  ranges_ = false;
  changed_ = 0;
  layout_id_ = 0;
  free_nodes_.clear();
  free_blocks_.clear();
  free_slots_ = kNone;
  points_ = 0;
  slot_key_.clear();
  cells_.clear();
  cells_lo_ = 0;
  key_table_.clear();
  keys_ = 0;
}

LodMap::Fixed LodMap::to_fixed(const Point& p, const char* where) const {
  const double d[3] = {p.x - anchor_.x(), p.y - anchor_.y(), p.z - anchor_.z()};
  for (double v : d)
    if (!(std::abs(v) < kMaxOffsetM))
      throw std::invalid_argument(std::string("lod map: ") + where + ": point (" + std::to_string(p.x) + ", " +
                                  std::to_string(p.y) + ", " + std::to_string(p.z) +
                                  ") is not finite or farther than 131 km from the anchor");
  return {std::llround(d[0] * kInvQuantum), std::llround(d[1] * kInvQuantum), std::llround(d[2] * kInvQuantum)};
}

std::array<std::int32_t, 3> LodMap::cell(const Fixed& f, int level) const {
  const int sh = leaf_shift_ + level;  // arithmetic shifts floor negative offsets too
  return {static_cast<std::int32_t>(f.x >> sh), static_cast<std::int32_t>(f.y >> sh), static_cast<std::int32_t>(f.z >> sh)};
}

unsigned LodMap::octant(const Fixed& f, int level) const {
  const int sh = leaf_shift_ + level - 1;
  return static_cast<unsigned>(((f.x >> sh) & 1) | ((f.y >> sh) & 1) << 1 | ((f.z >> sh) & 1) << 2);
}

void LodMap::add(Node& n, const Fixed& f, int level, const Point& p, int sign) {
  // Offset inside the node's cube (Eq. 13's sums), in fixed-point steps: < 2^40, so 2^24 points fit.
  const std::int64_t mask = (std::int64_t{1} << (leaf_shift_ + level)) - 1;
  const auto ox = static_cast<std::uint64_t>(f.x & mask), oy = static_cast<std::uint64_t>(f.y & mask),
             oz = static_cast<std::uint64_t>(f.z & mask);
  n.first = kNone;  // its points change: no longer one run (set_ranges()/compact() lay them out again)
  if (sign > 0) {
    n.sx += ox, n.sy += oy, n.sz += oz, n.sr += p.r, n.sg += p.g, n.sb += p.b, ++n.count;
  } else {
    n.sx -= ox, n.sy -= oy, n.sz -= oz, n.sr -= p.r, n.sg -= p.g, n.sb -= p.b, --n.count;
  }
}

std::uint32_t LodMap::new_node() {
  std::uint32_t i;
  if (!free_nodes_.empty()) {
    i = free_nodes_.back();
    free_nodes_.pop_back();
  } else {
    i = static_cast<std::uint32_t>(nodes_.size());
    nodes_.emplace_back();
  }
  nodes_[i] = Node{0, 0, 0, 0, 0, 0, 0, kNone, kNone};
  return i;
}

std::uint32_t LodMap::new_block() {
  std::uint32_t i;
  if (!free_blocks_.empty()) {
    i = free_blocks_.back();
    free_blocks_.pop_back();
  } else {
    i = static_cast<std::uint32_t>(blocks_.size());
    blocks_.emplace_back();
  }
  blocks_[i].fill(kNone);
  return i;
}

std::uint32_t LodMap::new_slot() {
  if (free_slots_ != kNone) {
    const std::uint32_t i = free_slots_;
    free_slots_ = links_[i].next;
    return i;
  }
  pts_.emplace_back();
  links_.emplace_back();
  slot_key_.push_back(0);
  return static_cast<std::uint32_t>(links_.size() - 1);
}

std::uint32_t LodMap::child(std::uint32_t n, unsigned oct) {
  std::uint32_t c = blocks_[nodes_[n].link][oct];
  if (c == kNone) {
    c = new_node();
    blocks_[nodes_[n].link][oct] = c;
  }
  return c;
}

void LodMap::insert(const Point& p, std::uint32_t s) {
  const Fixed f = to_fixed(p, "insert");
  const std::array<std::int32_t, 3> rc = cell(f, cfg_.root_level);
  auto it = std::lower_bound(roots_.begin(), roots_.end(), rc, [](const Root& r, const auto& c) { return cell_less(r.cell, c); });
  std::uint32_t n;
  if (it == roots_.end() || it->cell != rc) {
    n = new_node();
    roots_.insert(it, Root{rc, n});
  } else {
    n = it->node;
  }
  pts_[s] = p;
  insert_below(n, cfg_.root_level, f, p, s);
  ++points_;
}

void LodMap::insert_below(std::uint32_t n, int level, const Fixed& f, const Point& p, std::uint32_t s) {
  for (;;) {
    add(nodes_[n], f, level, p, +1);
    const std::uint32_t count = nodes_[n].count;
    if (is_leaf(count, level)) {
      Link& sl = links_[s];
      sl.prev = kNone;
      sl.next = nodes_[n].link;
      if (sl.next != kNone) links_[sl.next].prev = s;
      nodes_[n].link = s;
      return;
    }
    if (count == cfg_.leaf_points + 1) {
      // A full leaf becomes an inner node: its points (and this one) go one level down.
      std::uint32_t list = nodes_[n].link;
      nodes_[n].link = new_block();
      std::uint32_t c = child(n, octant(f, level));
      insert_below(c, level - 1, f, p, s);
      while (list != kNone) {
        const std::uint32_t next = links_[list].next;
        const Point& q = pts_[list];
        const Fixed fq = to_fixed(q, "insert");
        c = child(n, octant(fq, level));
        insert_below(c, level - 1, fq, q, list);
        list = next;
      }
      return;
    }
    n = child(n, octant(f, level));
    --level;
  }
}

void LodMap::collapse(std::uint32_t n, int level) {
  // The subtree's points become the node's list; its descendants and their blocks are freed. The
  // counts are those before the removal that triggers it (they tell leaves from inner nodes).
  std::uint32_t head = kNone;
  auto walk = [&](auto&& self, std::uint32_t i, int l) -> void {
    Node& nd = nodes_[i];
    if (is_leaf(nd.count, l)) {
      for (std::uint32_t s = nd.link; s != kNone;) {
        const std::uint32_t next = links_[s].next;
        links_[s].prev = kNone;
        links_[s].next = head;
        if (head != kNone) links_[head].prev = s;
        head = s;
        s = next;
      }
    } else if (nd.link != kNone) {
      for (std::uint32_t c : blocks_[nd.link])
        if (c != kNone) self(self, c, l - 1);
      free_blocks_.push_back(nd.link);
    }
    nd.link = kNone;
    nd.count = 0;
    free_nodes_.push_back(i);
  };
  const std::uint32_t block = nodes_[n].link;
  for (std::uint32_t c : blocks_[block])
    if (c != kNone) walk(walk, c, level - 1);
  free_blocks_.push_back(block);
  nodes_[n].link = head;
}

void LodMap::erase(std::uint32_t s) {
  const Point p = pts_[s];
  const Fixed f = to_fixed(p, "erase");
  const std::array<std::int32_t, 3> rc = cell(f, cfg_.root_level);
  auto it = std::lower_bound(roots_.begin(), roots_.end(), rc, [](const Root& r, const auto& c) { return cell_less(r.cell, c); });
  if (it == roots_.end() || it->cell != rc) throw std::logic_error("lod map: erased point has no root");
  std::uint32_t path[24];
  unsigned octs[24];
  int depth = 0;  // path[0] = root, path[depth] = the leaf
  int level = cfg_.root_level;
  std::uint32_t n = it->node;
  path[0] = n;
  while (!is_leaf(nodes_[n].count, level)) {
    octs[depth] = octant(f, level);
    n = blocks_[nodes_[n].link][octs[depth]];
    path[++depth] = n;
    --level;
  }
  Link& sl = links_[s];
  if (sl.prev != kNone) links_[sl.prev].next = sl.next;
  else nodes_[n].link = sl.next;
  if (sl.next != kNone) links_[sl.next].prev = sl.prev;
  sl.next = free_slots_;
  free_slots_ = s;
  --points_;
  // The topmost inner node that falls to leaf size takes its subtree's points (the shape stays a
  // function of the point set), decided on the counts before the removal.
  for (int d = 0; d < depth; ++d) {
    if (nodes_[path[d]].count == cfg_.leaf_points + 1) {
      collapse(path[d], cfg_.root_level - d);
      for (int e = 0; e <= d; ++e) add(nodes_[path[e]], f, cfg_.root_level - e, p, -1);
      return;
    }
  }
  for (int d = 0; d <= depth; ++d) add(nodes_[path[d]], f, cfg_.root_level - d, p, -1);
  if (nodes_[n].count == 0) {  // an emptied leaf goes
    nodes_[n].link = kNone;
    free_nodes_.push_back(n);
    if (depth == 0) roots_.erase(it);
    else blocks_[nodes_[path[depth - 1]].link][octs[depth - 1]] = kNone;
  }
}

void LodMap::build(std::span<const Point> cloud) {
  if (cloud.size() > kMaxPoints) throw std::invalid_argument("lod map: more than 2^24 points");
  std::vector<KeyedPoint> keyed(cloud.size());
  for (std::size_t i = 0; i < cloud.size(); ++i) keyed[i] = {i, cloud[i]};
  build_points(keyed);  // keys 0..n-1 are unique: the key table waits for the first apply()
}

void LodMap::build(std::span<const KeyedPoint> pts) {
  build_points(pts);
  ensure_keyed();  // checks that the caller's keys are unique
}

void LodMap::build_points(std::span<const KeyedPoint> pts) {
  if (pts.size() > kMaxPoints) throw std::invalid_argument("lod map: more than 2^24 points");
  clear();
  if (!cfg_.anchor.allFinite()) {
    anchored_ = false;
    if (!pts.empty()) {
      Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
      for (const KeyedPoint& k : pts) {
        const Eigen::Vector3d v(k.point.x, k.point.y, k.point.z);
        if (!v.allFinite()) throw std::invalid_argument("lod map: build: a point is not finite");
        lo = lo.cwiseMin(v), hi = hi.cwiseMax(v);
      }
      set_anchor(((lo + hi) / 2).array().round().matrix());
    }
  }
  // Insert in the order of the leaves along the Morton curve inside each root: each leaf's points
  // then take consecutive slots and neighbouring leaves neighbouring ones (the selection reads them
  // in that order).
  const int K = cfg_.root_level;
  struct Item {
    std::array<std::int32_t, 3> root;
    std::uint64_t morton;
    std::uint32_t index;
  };
  std::vector<Item> items(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const std::array<std::int32_t, 3> lc = cell(to_fixed(pts[i].point, "build"), 0);
    // The Morton code of the leaf cell inside its root: its low K bits an axis (K ≤ 20).
    const auto low = [&](std::int32_t v) { return static_cast<std::uint32_t>(v) & ((1u << K) - 1); };
    const std::uint64_t m = codec::detail::morton_encode(low(lc[0]), low(lc[1]), low(lc[2]));
    items[i] = {{lc[0] >> K, lc[1] >> K, lc[2] >> K}, m, static_cast<std::uint32_t>(i)};
  }
  std::sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    return a.root != b.root ? a.root < b.root : a.morton != b.morton ? a.morton < b.morton : a.index < b.index;
  });
  pts_.reserve(pts.size());
  links_.reserve(pts.size());
  slot_key_.reserve(pts.size());
  for (const Item& it : items) {
    const std::uint32_t s = static_cast<std::uint32_t>(links_.size());
    pts_.emplace_back();
    links_.emplace_back();
    slot_key_.push_back(pts[it.index].key);
    insert(pts[it.index].point, s);
  }
  relayout();
  set_ranges();
  build_cells();
}

void LodMap::relayout() {
  // Renumbers the nodes and blocks of a built map in the order a depth-first walk in octant order
  // reaches them, a node's children side by side: the selection, which walks that way, then reads
  // both arrays forward instead of jumping across hundreds of MB. Leaves keep their point lists;
  // freed nodes and blocks are dropped.
  const std::size_t live_nodes = nodes_.size() - free_nodes_.size(), live_blocks = blocks_.size() - free_blocks_.size();
  std::vector<Node> nodes;
  std::vector<std::array<std::uint32_t, 8>> blocks;
  nodes.reserve(live_nodes);
  blocks.reserve(live_blocks);
  const int K = cfg_.root_level;
  auto place = [&](auto&& self, std::uint32_t old_i, std::uint32_t new_i, int l) -> void {
    const Node& n = nodes_[old_i];
    if (is_leaf(n.count, l)) return;
    const auto b = static_cast<std::uint32_t>(blocks.size());
    blocks.emplace_back().fill(kNone);
    nodes[new_i].link = b;
    const std::array<std::uint32_t, 8>& ob = blocks_[n.link];
    std::array<std::uint32_t, 8> placed;
    placed.fill(kNone);
    for (unsigned o = 0; o < 8; ++o)
      if (ob[o] != kNone) {
        placed[o] = static_cast<std::uint32_t>(nodes.size());
        nodes.push_back(nodes_[ob[o]]);
      }
    blocks[b] = placed;
    for (unsigned o = 0; o < 8; ++o)
      if (ob[o] != kNone) self(self, ob[o], placed[o], l - 1);
  };
  std::vector<std::uint32_t> old_roots;
  old_roots.reserve(roots_.size());
  for (Root& r : roots_) {
    old_roots.push_back(r.node);
    r.node = static_cast<std::uint32_t>(nodes.size());
    nodes.push_back(nodes_[old_roots.back()]);
  }
  for (std::size_t i = 0; i < roots_.size(); ++i) place(place, old_roots[i], roots_[i].node, K);
  if (nodes.size() != live_nodes || blocks.size() != live_blocks) throw std::logic_error("lod map: relayout lost nodes");
  nodes_ = std::move(nodes);
  blocks_ = std::move(blocks);
  free_nodes_.clear();
  free_blocks_.clear();
}

void LodMap::compact() {
  // The layout of a build, from the tree as it is: nodes renumbered depth first, then the points
  // given slots 0..n-1 in the order of that walk (each leaf's list in turn), so every node's points
  // are one run again. The keys follow their points (slot_key_ and the key table).
  if (ranges_) return;
  relayout();
  const auto n = static_cast<std::uint32_t>(points_);
  std::vector<Point> pts(n);
  std::vector<Link> links(n);
  std::vector<std::uint64_t> keys(n);
  std::uint32_t next = 0;
  std::vector<std::pair<std::uint64_t, std::uint32_t>> order;
  std::vector<Point> tmp_pts;
  std::vector<std::uint64_t> tmp_keys;
  const auto morton0 = [&](const Point& p) {
    const std::array<std::int32_t, 3> lc = cell(to_fixed(p, "compact"), 0);
    const auto low = [&](std::int32_t v) { return static_cast<std::uint32_t>(v) & ((1u << cfg_.root_level) - 1); };
    return codec::detail::morton_encode(low(lc[0]), low(lc[1]), low(lc[2]));
  };
  auto walk = [&](auto&& self, std::uint32_t i, int l) -> void {
    Node& nd = nodes_[i];
    nd.first = next;
    if (is_leaf(nd.count, l)) {
      const std::uint32_t head = next;
      for (std::uint32_t s = nd.link; s != kNone; s = links_[s].next) {
        pts[next] = pts_[s];
        keys[next] = slot_key_[s];
        links[next] = {next + 1, next == head ? kNone : next - 1};
        ++next;
      }
      if (l > 0 && next - head > 1) {
        // A leaf's points in the Morton order of their level-0 cells, as a build lays them out, so
        // that every finer level's cells are runs of slots too (build_cells()).
        order.clear();
        for (std::uint32_t s = head; s < next; ++s) order.push_back({morton0(pts[s]), s});
        std::stable_sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
        tmp_pts.clear(), tmp_keys.clear();
        for (const auto& [m, s] : order) tmp_pts.push_back(pts[s]), tmp_keys.push_back(keys[s]);
        std::copy(tmp_pts.begin(), tmp_pts.end(), pts.begin() + head);
        std::copy(tmp_keys.begin(), tmp_keys.end(), keys.begin() + head);
      }
      if (next != head) links[next - 1].next = kNone;
      if (next - head != nd.count) throw std::logic_error("lod map: a leaf's list does not hold its count");
      nd.link = next != head ? head : kNone;
      return;
    }
    for (std::uint32_t c : blocks_[nd.link])
      if (c != kNone) self(self, c, l - 1);
    if (next - nd.first != nd.count) throw std::logic_error("lod map: a node's points are not one run");
  };
  for (const Root& r : roots_) walk(walk, r.node, cfg_.root_level);
  if (next != n) throw std::logic_error("lod map: compact lost points");
  pts_ = std::move(pts);
  links_ = std::move(links);
  slot_key_ = std::move(keys);
  free_slots_ = kNone;
  if (!key_table_.empty())
    for (std::uint32_t s = 0; s < n; ++s) *find_key(slot_key_[s]) = s;
  ranges_ = true;
  new_layout();
  changed_ = 0;
  build_cells();
}

void LodMap::build_cells() {
  // One pass finds where each slot starts a new cell (the levels below the highest bit in which
  // its fixed-point position differs from the previous slot's: the slots are in Morton order, so
  // a cell's points are consecutive), counts the cells a level and picks the finest level worth an
  // array; a second fills the arrays: integer sums as the nodes', centroids rounded to float.
  cells_.clear();
  cells_lo_ = 0;
  const int K = cfg_.root_level;
  if (!ranges_ || points_ == 0 || cfg_.level_cells_max <= 0) return;
  if (pts_.size() != points_ || free_slots_ != kNone) throw std::logic_error("lod map: a laid-out map has free slots");
  const auto n = static_cast<std::uint32_t>(points_);
  std::vector<std::uint8_t> starts(n);  // slot s starts a cell at every level < starts[s]
  std::vector<std::size_t> per(K + 1, 0);
  Fixed prev{0, 0, 0};
  for (std::uint32_t s = 0; s < n; ++s) {
    const Fixed f = to_fixed(pts_[s], "cells");
    int h = K;
    if (s > 0) {
      const auto x = static_cast<std::uint64_t>((f.x ^ prev.x) | (f.y ^ prev.y) | (f.z ^ prev.z)) >> leaf_shift_;
      h = std::min(K, static_cast<int>(std::bit_width(x)));
    }
    starts[s] = static_cast<std::uint8_t>(h);
    ++per[h];
    prev = f;
  }
  std::vector<std::size_t> count(K, 0);  // cells of level L: slots with starts > L
  for (int L = K - 1; L >= 0; --L) count[L] = per[L + 1] + (L + 1 < K ? count[L + 1] : 0);
  int lo = 0;
  while (lo < K && static_cast<double>(count[lo]) > cfg_.level_cells_max * n) ++lo;
  if (lo == K) return;
  cells_lo_ = lo;
  cells_.resize(K - lo);
  for (int L = lo; L < K; ++L) {
    LodLevelCells& c = cells_[L - lo];
    c.level = L;
    c.first.reserve(count[L] + 1);
    c.cells.reserve(count[L]);
  }
  struct Acc {
    std::uint64_t sx, sy, sz;
    std::uint32_t sr, sg, sb, count;
    Fixed at;
  };
  std::vector<Acc> acc(K - lo);
  // Points are summed at the finest level; a closing cell adds its sums to its parent's (its
  // offsets moved by its place in the parent), so the pass costs O(points + cells).
  const auto close = [&](int L) {
    Acc& a = acc[L - lo];
    if (a.count == 0) return;
    const double e = edge_m(L), c = a.count;
    const int sh = leaf_shift_ + L;
    cells_[L - lo].cells.push_back({static_cast<float>(static_cast<double>(a.at.x >> sh) * e + static_cast<double>(a.sx) / c * kQuantum),
                                    static_cast<float>(static_cast<double>(a.at.y >> sh) * e + static_cast<double>(a.sy) / c * kQuantum),
                                    static_cast<float>(static_cast<double>(a.at.z >> sh) * e + static_cast<double>(a.sz) / c * kQuantum),
                                    a.sr, a.sg, a.sb});
    if (L + 1 < K) {
      Acc& up = acc[L + 1 - lo];
      const auto moved = [&](std::int64_t at) { return static_cast<std::uint64_t>((at >> sh) & 1) << sh; };
      up.sx += a.sx + a.count * moved(a.at.x), up.sy += a.sy + a.count * moved(a.at.y), up.sz += a.sz + a.count * moved(a.at.z);
      up.sr += a.sr, up.sg += a.sg, up.sb += a.sb, up.count += a.count;
    }
    a = Acc{};
  };
  const std::int64_t mask = (std::int64_t{1} << (leaf_shift_ + lo)) - 1;
  for (std::uint32_t s = 0; s < n; ++s) {
    const Fixed f = to_fixed(pts_[s], "cells");
    const Point& p = pts_[s];
    const int top = std::min<int>(starts[s], K);
    for (int L = lo; L < top; ++L) close(L);  // finer first: each adds into its parent
    for (int L = lo; L < top; ++L) {
      cells_[L - lo].first.push_back(s);
      acc[L - lo].at = f;
    }
    Acc& a = acc[0];
    a.sx += static_cast<std::uint64_t>(f.x & mask), a.sy += static_cast<std::uint64_t>(f.y & mask),
        a.sz += static_cast<std::uint64_t>(f.z & mask);
    a.sr += p.r, a.sg += p.g, a.sb += p.b, ++a.count;
  }
  for (int L = lo; L < K; ++L) {
    close(L);
    cells_[L - lo].first.push_back(n);
    if (cells_[L - lo].size() != count[L]) throw std::logic_error("lod map: the cell arrays lost cells");
  }
}

void LodMap::set_ranges() {
  // Slots were filled in the Morton order of the points' cells, so a node's points are one run:
  // a leaf's run starts at its smallest slot, an inner node's at its first child's, and the
  // children's runs follow each other in octant order (the Morton digit). Checked as it goes.
  const int K = cfg_.root_level;
  std::uint32_t expect = 0;
  auto walk = [&](auto&& self, std::uint32_t i, int l) -> void {
    Node& n = nodes_[i];
    n.first = expect;
    if (is_leaf(n.count, l)) {
      std::uint32_t lo = kNone, hi = 0;
      for (std::uint32_t s = n.link; s != kNone; s = links_[s].next) lo = std::min(lo, s), hi = std::max(hi, s);
      if (n.count > 0 && (lo != expect || hi + 1 - lo != n.count)) throw std::logic_error("lod map: a leaf's points are not one run");
      expect += n.count;
      return;
    }
    for (std::uint32_t c : blocks_[n.link])
      if (c != kNone) self(self, c, l - 1);
    if (expect - n.first != n.count) throw std::logic_error("lod map: a node's points are not one run");
  };
  for (const Root& r : roots_) walk(walk, r.node, K);
  ranges_ = true;
  new_layout();
  changed_ = 0;
}

void LodMap::ensure_keyed() {
  if (!key_table_.empty() || points_ == 0) return;
  std::size_t cap = 1024;
  while (cap < 2 * points_ + 2) cap *= 2;
  key_table_.assign(cap, KeyEntry{0, kNone});
  keys_ = 0;
  // Every live slot: free slots are those on the free list.
  std::vector<bool> is_free(links_.size(), false);
  for (std::uint32_t f = free_slots_; f != kNone; f = links_[f].next) is_free[f] = true;
  for (std::uint32_t s = 0; s < links_.size(); ++s) {
    if (is_free[s]) continue;
    if (find_key(slot_key_[s])) throw std::invalid_argument("lod map: key " + std::to_string(slot_key_[s]) + " appears twice");
    put_key(slot_key_[s], s);
  }
}

std::uint32_t* LodMap::find_key(std::uint64_t key) {
  if (key_table_.empty()) return nullptr;
  const std::size_t mask = key_table_.size() - 1;
  for (std::size_t i = mix64(key) & mask;; i = (i + 1) & mask) {
    KeyEntry& e = key_table_[i];
    if (e.slot == kNone) return nullptr;
    if (e.key == key) return &e.slot;
  }
}

void LodMap::put_key(std::uint64_t key, std::uint32_t slot) {
  if (key_table_.empty() || 2 * (keys_ + 1) > key_table_.size()) {
    std::vector<KeyEntry> old(std::max<std::size_t>(1024, key_table_.size() * 2), KeyEntry{0, kNone});
    old.swap(key_table_);
    keys_ = 0;
    for (const KeyEntry& e : old)
      if (e.slot != kNone) put_key(e.key, e.slot);
  }
  const std::size_t mask = key_table_.size() - 1;
  std::size_t i = mix64(key) & mask;
  while (key_table_[i].slot != kNone && key_table_[i].key != key) i = (i + 1) & mask;
  if (key_table_[i].slot == kNone) ++keys_;
  key_table_[i] = {key, slot};
}

void LodMap::erase_key(std::uint64_t key) {
  const std::size_t mask = key_table_.size() - 1;
  std::size_t i = mix64(key) & mask;
  while (key_table_[i].slot != kNone && key_table_[i].key != key) i = (i + 1) & mask;
  if (key_table_[i].slot == kNone) return;
  // Backward-shift deletion: later entries of the run move into the hole when their home allows.
  std::size_t hole = i;
  for (std::size_t j = (i + 1) & mask; key_table_[j].slot != kNone; j = (j + 1) & mask) {
    const std::size_t home = mix64(key_table_[j].key) & mask;
    if (((j - home) & mask) >= ((j - hole) & mask)) {
      key_table_[hole] = key_table_[j];
      hole = j;
    }
  }
  key_table_[hole].slot = kNone;
  --keys_;
}

void LodMap::apply(std::span<const std::uint64_t> removed, std::span<const KeyedPoint> upserted) {
  ensure_keyed();
  if (!removed.empty() || !upserted.empty()) ranges_ = false;
  changed_ += removed.size() + upserted.size();
  if (!anchored_ && !upserted.empty()) {
    const Point& p = upserted.front().point;
    const Eigen::Vector3d a(p.x, p.y, p.z);
    if (!a.allFinite()) throw std::invalid_argument("lod map: apply: an upserted point is not finite");
    set_anchor(a.array().round().matrix());
  }
  for (std::uint64_t key : removed) {
    if (const std::uint32_t* s = find_key(key)) {
      const std::uint32_t slot = *s;
      erase_key(key);
      erase(slot);
    }
  }
  for (const KeyedPoint& k : upserted) {
    (void)to_fixed(k.point, "apply");  // reject before touching anything
    if (const std::uint32_t* s = find_key(k.key)) {
      const std::uint32_t slot = *s;
      erase(slot);
      free_slots_ = links_[slot].next;  // erase() put the slot at the head of the free list: take it back
      insert(k.point, slot);
      continue;
    }
    if (points_ >= kMaxPoints) throw std::invalid_argument("lod map: more than 2^24 points");
    const std::uint32_t s = new_slot();
    slot_key_[s] = k.key;
    insert(k.point, s);
    put_key(k.key, s);
  }
}

Eigen::Vector3d LodMap::centroid() const {
  if (points_ == 0) return Eigen::Vector3d::Zero();
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  for (const Root& r : roots_) {
    const Node& n = nodes_[r.node];
    s += static_cast<double>(n.count) * local_centroid(n, cfg_.root_level, r.cell);
  }
  return anchor_ + s / static_cast<double>(points_);
}

std::vector<LodNodeView> LodMap::nodes(int level) const {
  std::vector<LodNodeView> out;
  const int K = cfg_.root_level;
  if (level < 0 || level > K) return out;
  auto walk = [&](auto&& self, std::uint32_t i, int l, std::array<std::int32_t, 3> c) -> void {
    const Node& n = nodes_[i];
    if (l == level) {
      const Eigen::Vector3d m = anchor_ + local_centroid(n, l, c);
      out.push_back({c, n.count, m, {mean8(n.sr, n.count), mean8(n.sg, n.count), mean8(n.sb, n.count)}});
      return;
    }
    if (is_leaf(n.count, l)) return;
    const auto& b = blocks_[n.link];
    for (unsigned o = 0; o < 8; ++o)
      if (b[o] != kNone)
        self(self, b[o], l - 1, {2 * c[0] + static_cast<int>(o & 1), 2 * c[1] + static_cast<int>((o >> 1) & 1),
                                 2 * c[2] + static_cast<int>((o >> 2) & 1)});
  };
  for (const Root& r : roots_) walk(walk, r.node, K, r.cell);
  std::sort(out.begin(), out.end(), [](const LodNodeView& a, const LodNodeView& b) { return a.cell < b.cell; });
  return out;
}

Cloud LodMap::points() const {
  Cloud out;
  out.reserve(points_);
  std::vector<bool> is_free(links_.size(), false);
  for (std::uint32_t f = free_slots_; f != kNone; f = links_[f].next) is_free[f] = true;
  for (std::uint32_t s = 0; s < links_.size(); ++s)
    if (!is_free[s]) out.push_back(pts_[s]);
  return out;
}

LodMemory LodMap::memory() const {
  LodMemory m;
  m.points = points_;
  m.nodes = nodes_.size() - free_nodes_.size();
  m.inner_nodes = blocks_.size() - free_blocks_.size();
  for (const LodLevelCells& c : cells_) {
    m.cells += c.size();
    m.cell_bytes += c.cells.capacity() * sizeof(LodCell) + c.first.capacity() * sizeof(std::uint32_t);
  }
  m.bytes = m.cell_bytes + cells_.capacity() * sizeof(LodLevelCells) + nodes_.capacity() * sizeof(Node) + blocks_.capacity() * sizeof(blocks_[0]) +
            pts_.capacity() * sizeof(Point) + links_.capacity() * sizeof(Link) + slot_key_.capacity() * sizeof(std::uint64_t) +
            key_table_.capacity() * sizeof(KeyEntry) + roots_.capacity() * sizeof(Root) +
            (free_nodes_.capacity() + free_blocks_.capacity()) * sizeof(std::uint32_t);
  return m;
}

// ---------------------------------------------------------------------------------------------
// LodSelector

namespace {
double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

/// floor(v) for |v| < 2^63, without a libm call (the build targets baseline x86-64, no roundsd).
inline std::int64_t floor64(double v) {
  const auto t = static_cast<std::int64_t>(v);
  return t - (static_cast<double>(t) > v);
}

/// Cosines of the ends of the eccentricity range [max(0, θ − α), min(180°, θ + α)] of a node's
/// bounding sphere (θ: the angle of its centre from the gaze, α: the half-angle it subtends, with
/// a margin of at least 1e-6 rad, wider than the partition's boundary tolerance of 2e-6 relative
/// on d²), seen from `eye` (local) along the unit `dir`; [1, -1] when the eye is inside it. No
/// atan2/asin: sin and cos of θ and α come from the vectors, and the ends from the angle-sum
/// formulas.
inline void cone_range(const LodMap& map, const Eigen::Vector3d& eye, const Eigen::Vector3d& dir, int level,
                       const std::array<std::int32_t, 3>& c, double& clo, double& chi) {
  const double e = map.edge_m(level);
  const Eigen::Vector3d v((c[0] + 0.5) * e - eye.x(), (c[1] + 0.5) * e - eye.y(), (c[2] + 0.5) * e - eye.z());
  // Radius with a margin for the fixed-point rounding of the points into their cells.
  const double rho = e * 0.8660254037844387 + 2 * LodMap::kQuantum;
  const double D2 = v.squaredNorm(), r2 = rho * 1.000001;
  if (D2 <= r2 * r2) {
    clo = 1, chi = -1;
    return;
  }
  const double inv = 1.0 / std::sqrt(D2);
  const double ct = v.dot(dir) * inv, st = v.cross(dir).norm() * inv;  // cos θ, sin θ
  // sin(asin(ρ/D) + 1e-6) <= ρ/D + 1e-6: a margin of at least 1e-6 rad.
  const double sa = std::min(1.0, rho * inv + 1e-6), ca = std::sqrt(1.0 - sa * sa);
  clo = st * ca - ct * sa <= 0 ? 1.0 : ct * ca + st * sa;    // sin(θ − α) <= 0: θ − α <= 0
  chi = st * ca + ct * sa <= 0 ? -1.0 : ct * ca - st * sa;   // sin(θ + α) <= 0: θ + α >= 180°
}

/// A keep cone of the frame (KeepCone) in the anchor's frame: a point is kept when `cone` (regions
/// {inside_deg, 180°}) puts it in region 0; a node's eccentricity range decides for all its points
/// at once when it lies wholly on one side (the margin of cone_range()).
struct Keep {
  Eigen::Vector3d eye;  ///< local
  Eigen::Vector3d dir;  ///< unit
  double cos_inside;
  ConeClassifier cone;
};

/// The frame's keep cones from `keep` (validated: at most 32, inside_deg in (0, 180]).
void make_keeps(const LodMap& map, std::span<const KeepCone> keep, std::vector<Keep>& out) {
  if (keep.size() > 32) throw std::invalid_argument("lod selection: more than 32 keep cones (" + std::to_string(keep.size()) + ")");
  out.clear();
  for (std::size_t j = 0; j < keep.size(); ++j) {
    const double deg = keep[j].inside_deg;
    if (!(deg > 0 && deg <= 180))
      throw std::invalid_argument("lod selection: keep cone " + std::to_string(j) + ": inside_deg must be in (0, 180], got " +
                                  std::to_string(deg));
    const double norm = keep[j].ray.direction.norm();
    if (!(norm > 0) || !std::isfinite(norm) || !keep[j].ray.eye.allFinite())
      throw std::invalid_argument("lod selection: keep cone " + std::to_string(j) + ": its eye is not finite or its direction zero or not finite");
    const double bounds[2] = {deg, 180.0};
    const ConeClassifier cone(keep[j].ray, bounds);
    out.push_back({keep[j].ray.eye - map.anchor(), keep[j].ray.direction.normalized(), std::cos(deg / kDeg), cone});
  }
}

/// One piece of the walk's voxel grid for a sampled region: the exact path's grid (edge v anchored
/// at the origin, index floor(x / v) in double, so that it stays exact kilometres from the origin), weighted by the
/// nodes' counts. Voxels are found through blocks of 4×4×4 (the walk adds in spatial order, so one
/// block serves many consecutive adds), and an add into the voxel of the previous add goes straight
/// to its sums. Each chunk of the walk fills its own grid; merge() adds another chunk's voxels in
/// that chunk's order, so the merged grid lists its voxels in the order of their first add over the
/// chunks in order: the serial walk's order. Colour sums fit 32 bits (at most 2^24 points a map).
class LodGrid {
 public:
  struct Acc {
    double sx, sy, sz;
    std::uint32_t sr, sg, sb, count;
    std::int32_t ix, iy, iz;
    /// Whether the voxel's cube may reach beyond the walk item that created it (then other items,
    /// and so other chunks, may add to it too); else only that item's points fall into it.
    std::uint32_t seam;
  };

  void begin(double voxel_m) {
    inv_ = 1.0 / voxel_m;
    acc_.clear();
    for (const Block& b : blocks_) table_[b.slot] = kNone;  // touch only the used entries
    blocks_.clear();
    std::fill(std::begin(recent_), std::end(recent_), kNone);
    if (table_.empty()) table_.assign(256, kNone);
    last_block_ = kNone;
    cur_ = kNone;
  }
  void add(double x, double y, double z, double sx, double sy, double sz, std::uint32_t sr, std::uint32_t sg,
           std::uint32_t sb, std::uint32_t count) {
    Acc& a = at(cell(x), cell(y), cell(z));
    a.sx += sx, a.sy += sy, a.sz += sz;
    a.sr += sr, a.sg += sg, a.sb += sb;
    a.count += count;
  }
  void add(const Point& p) { add(p.x, p.y, p.z, p.x, p.y, p.z, p.r, p.g, p.b, 1); }
  /// The cube (map frame, edge e, lower corner lo) of the walk item whose points come next: a voxel
  /// they create wholly inside it (by a margin for the points' fixed-point cells) is not a seam.
  void bound(const Eigen::Vector3d& lo, double e) {
    const double m = 2 * LodMap::kQuantum;
    for (int a = 0; a < 3; ++a) {
      // Conservative: floor + 1 >= ceil, so a voxel on the cube's face counts as a seam.
      // Kept inside the clamped index range, so that a clamped index is never inside.
      in_lo_[a] = std::max<std::int64_t>(floor64(std::max((lo[a] + m) * inv_, -4e18)) + 1, -2147483519);
      in_hi_[a] = std::min<std::int64_t>(floor64(std::min((lo[a] + e - m) * inv_, 4e18)) - 1, 2147483519);
    }
  }
  const std::vector<Acc>& voxels() const { return acc_; }
  /// Adds `s`'s sums to its voxel; `created`: whether the voxel was new here.
  Acc& merge(const Acc& s, bool& created) {
    const std::size_t n = acc_.size();
    Acc& a = at(s.ix, s.iy, s.iz);
    created = acc_.size() != n;
    a.sx += s.sx, a.sy += s.sy, a.sz += s.sz;
    a.sr += s.sr, a.sg += s.sg, a.sb += s.sb;
    a.count += s.count;
    return a;
  }
  /// A voxel's centroid and mean colour, as VoxelSampler computes them.
  static Point centroid(const Acc& v) {
    const double n = v.count;
    // (sum + n/2) / n rounded down, as mean8(): the double quotient of integers below 2^53 is
    // correctly rounded, and a quotient that is not an integer lies >= 1/n (> 2^-25) below the next
    // one, far more than its rounding (< 2^-44 at 255), so truncating it is exact.
    const auto m8 = [&](std::uint32_t sum) {
      return static_cast<std::uint8_t>(static_cast<double>(sum + std::uint64_t{v.count / 2}) / n);
    };
    return {static_cast<float>(v.sx / n), static_cast<float>(v.sy / n), static_cast<float>(v.sz / n), m8(v.sr), m8(v.sg),
            m8(v.sb), 255};
  }

 private:
  static constexpr std::uint32_t kNone = UINT32_MAX;
  static constexpr int kB = 2;  ///< blocks of 2^kB voxels an axis
  struct Block {
    std::int32_t bx, by, bz;
    std::uint32_t slot;  ///< its entry in table_
    std::uint32_t idx[1 << (3 * kB)];
  };
  std::int32_t cell(double c) const {
    return static_cast<std::int32_t>(floor64(std::clamp(c * inv_, -2147483520.0, 2147483520.0)));
  }
  static std::size_t hash(std::int32_t x, std::int32_t y, std::int32_t z) {
    return mix64((static_cast<std::uint64_t>(static_cast<std::uint32_t>(x)) << 32 | static_cast<std::uint32_t>(y)) ^
                 static_cast<std::uint64_t>(static_cast<std::uint32_t>(z)) * 0x9E3779B97F4A7C15ull);
  }
  Acc& at(std::int32_t ix, std::int32_t iy, std::int32_t iz) {
    if (cur_ != kNone && ix == cur_i_[0] && iy == cur_i_[1] && iz == cur_i_[2]) return acc_[cur_];
    return at_slow(ix, iy, iz);
  }
  __attribute__((noinline)) Acc& at_slow(std::int32_t ix, std::int32_t iy, std::int32_t iz) {
    const std::int32_t bx = ix >> kB, by = iy >> kB, bz = iz >> kB;
    if (!(last_block_ != kNone && last_b_[0] == bx && last_b_[1] == by && last_b_[2] == bz)) {
      // The walk's input comes in Morton order, so it goes back and forth between a few
      // neighbouring blocks: a direct-mapped cache of the 4×4×4 blocks around, before the hash.
      std::uint32_t& r = recent_[(bx & 3) | (by & 3) << 2 | (bz & 3) << 4];
      if (r == kNone || blocks_[r].bx != bx || blocks_[r].by != by || blocks_[r].bz != bz) r = find_block(bx, by, bz);
      last_block_ = r;
      last_b_[0] = bx, last_b_[1] = by, last_b_[2] = bz;
    }
    constexpr std::int32_t m = (1 << kB) - 1;
    std::uint32_t& idx = blocks_[last_block_].idx[(ix & m) | (iy & m) << kB | (iz & m) << (2 * kB)];
    if (idx == kNone) {
      idx = static_cast<std::uint32_t>(acc_.size());
      const bool inner = ix >= in_lo_[0] && ix <= in_hi_[0] && iy >= in_lo_[1] && iy <= in_hi_[1] && iz >= in_lo_[2] &&
                         iz <= in_hi_[2];
      acc_.push_back({0, 0, 0, 0, 0, 0, 0, ix, iy, iz, inner ? 0u : 1u});
    }
    cur_ = idx;
    cur_i_[0] = ix, cur_i_[1] = iy, cur_i_[2] = iz;
    return acc_[idx];
  }
  std::uint32_t find_block(std::int32_t bx, std::int32_t by, std::int32_t bz) {
    std::size_t mask = table_.size() - 1;
    for (std::size_t s = hash(bx, by, bz) & mask;; s = (s + 1) & mask) {
      const std::uint32_t i = table_[s];
      if (i == kNone) {
        const auto n = static_cast<std::uint32_t>(blocks_.size());
        Block& b = blocks_.emplace_back();
        b.bx = bx, b.by = by, b.bz = bz, b.slot = static_cast<std::uint32_t>(s);
        std::fill(std::begin(b.idx), std::end(b.idx), kNone);
        table_[s] = n;
        if (blocks_.size() * 2 > table_.size()) {  // double (load <= 1/2) and re-insert the blocks
          table_.assign(table_.size() * 2, kNone);
          mask = table_.size() - 1;
          for (std::uint32_t k = 0; k < blocks_.size(); ++k) {
            std::size_t t = hash(blocks_[k].bx, blocks_[k].by, blocks_[k].bz) & mask;
            while (table_[t] != kNone) t = (t + 1) & mask;
            table_[t] = k;
            blocks_[k].slot = static_cast<std::uint32_t>(t);
          }
        }
        return n;
      }
      const Block& b = blocks_[i];
      if (b.bx == bx && b.by == by && b.bz == bz) return i;
    }
  }

  double inv_ = 0;
  std::vector<Acc> acc_;
  std::vector<Block> blocks_;
  std::vector<std::uint32_t> table_;
  std::uint32_t last_block_ = kNone, cur_ = kNone;
  std::uint32_t recent_[64];  ///< blocks by the low 2 bits of their coordinates (begin() clears it)
  std::int32_t last_b_[3] = {0, 0, 0}, cur_i_[3] = {0, 0, 0};
  std::int64_t in_lo_[3] = {1, 1, 1}, in_hi_[3] = {0, 0, 0};  ///< voxels inside the current item (none: all seams)
};

/// A subtree of the walk: the node, its level and cell, and the region it lies in (-1: not known
/// to lie in one).
struct WalkItem {
  std::uint32_t node;
  std::int32_t level;
  std::array<std::int32_t, 3> cell;
  std::int32_t region;
  std::uint32_t keep;  ///< the keep cones it straddles (bit j: cone j); 0: wholly inside them all
};

/// One chunk of the walk: a run of consecutive items (in the serial walk's order) and what they
/// put into each region.
struct WalkChunk {
  /// A piece of an unsampled region's output: a node's run of map slots, or points of `points`.
  struct Piece {
    std::uint32_t first, count;
    bool run;
  };
  std::size_t first = 0, last = 0;
  std::vector<LodGrid> grids;      ///< by region (sampled regions)
  std::vector<Cloud> points;       ///< by region (unsampled regions): points read one by one
  std::vector<std::vector<Piece>> pieces;  ///< by region (unsampled regions), in the walk's order
  void put(std::size_t k, const Point& p) {
    std::vector<Piece>& v = pieces[k];
    if (v.empty() || v.back().run) v.push_back({static_cast<std::uint32_t>(points[k].size()), 0, false});
    points[k].push_back(p);
    ++v.back().count;
  }
  std::vector<std::size_t> points_in;
  LodSelectStats stats;
};
}  // namespace

struct LodSelector::Work {
  std::vector<Keep> keeps;       ///< the frame's keep cones
  std::vector<WalkItem> items;
  std::vector<std::uint64_t> weights;  ///< each item's estimated cost (split())
  std::vector<WalkChunk> chunks;
  std::vector<LodGrid> seams;                   ///< by region: the seam voxels merged over the chunks
  std::vector<std::vector<std::uint32_t>> seam_at;  ///< by region: each seam voxel's place in the output
  std::vector<std::size_t> merged;              ///< by region: voxels more than one chunk added to
};

/// One frame's traversal state, in the anchor's frame (local = map − anchor) so that a map far
/// from the map frame's origin is classified with the same precision as one at it.
struct LodSelector::Frame {
  const LodMap& map;
  const ConeClassifier& cone;
  Eigen::Vector3d eye;  ///< local
  Eigen::Vector3d dir;  ///< unit
  std::size_t last = 0;
  double cos_outer[16] = {};   ///< cos of each region's outer eccentricity
  double voxel[16] = {};       ///< Eq. 12 size per region, 0 = unsampled
  double use_edge[16] = {};    ///< largest edge of a node across voxels that stands for its points
  double inv_voxel[16] = {};   ///< 1 / voxel
  int cell_level[16] = {};     ///< coarsest level of the map's cell arrays with edge <= use_edge, -1: none
  double inv_leaf_edge = 0;    ///< 1 / the map's leaf edge
  std::uint32_t cursor[24] = {};  ///< by level: where the last seek in its cell array ended (walk order)
  WalkChunk* out = nullptr;    ///< where the selection puts its points (pass 2)
  LodSelectStats* stats = nullptr;
  // d0 pass
  double cos_fovea = 1.0;
  double inv_d0 = 0;  ///< angular selection: 1/d0, else 0
  double fx = 0, fy = 0, fz = 0;
  std::size_t fn = 0;

  // Keep cones (run()'s `keep`): none when keeps is empty.
  const Keep* keeps = nullptr;
  std::uint32_t keep_all = 0;  ///< bit j for each keep cone j

  /// The eccentricity range of a node's bounding sphere around the gaze (cone_range()).
  void range(int level, const std::array<std::int32_t, 3>& c, double& clo, double& chi) const {
    cone_range(map, eye, dir, level, c, clo, chi);
  }
  /// Narrows `mask` (the keep cones a node's parent straddles) to those the node straddles; false
  /// when it lies wholly outside one of them (none of its points is kept).
  bool keep_node(int level, const std::array<std::int32_t, 3>& c, std::uint32_t& mask) const {
    for (std::uint32_t m = mask; m; m &= m - 1) {
      const int j = std::countr_zero(m);
      const Keep& k = keeps[j];
      double clo, chi;
      cone_range(map, k.eye, k.dir, level, c, clo, chi);
      if (clo <= 0 || clo < k.cos_inside) return false;               // as region_of(): the cone's outside
      if (chi > 0 && chi >= k.cos_inside) mask &= ~(std::uint32_t{1} << j);  // wholly inside
    }
    return true;
  }
  /// Whether a point lies inside every keep cone of `mask`, by the cones' exact rule.
  bool keep_point(const Point& p, std::uint32_t mask) const {
    for (std::uint32_t m = mask; m; m &= m - 1) {
      bool in;
      if (keeps[std::countr_zero(m)].cone.classify(p, in) != 0) return false;
    }
    return true;
  }
  /// The region of an eccentricity given by its cosine (>= 90°: the last).
  std::size_t region_of(double cs) const {
    if (cs <= 0) return last;
    for (std::size_t k = 0; k < last; ++k)
      if (cs >= cos_outer[k]) return k;
    return last;
  }

  /// Sums the points inside the 5° cone (`all`: every point) and the keep cones of `mask` into
  /// fx, fy, fz, fn: whole nodes by their sums, boundary leaves point by point.
  void fovea_pass(std::uint32_t i, int level, std::array<std::int32_t, 3> c, std::uint32_t mask, bool all) {
    const LodMap::Node& n = map.node(i);
    ++stats->nodes_visited;
    if (mask && !keep_node(level, c, mask)) return;
    bool whole = true;
    if (!all) {
      double clo, chi;
      range(level, c, clo, chi);
      if (clo < cos_fovea || clo <= 0) return;  // wholly outside the 5° cone (or beyond 90°)
      whole = chi > cos_fovea && chi > 0;       // wholly inside
    }
    if (whole && mask == 0) {
      const Eigen::Vector3d m = map.anchor() + map.local_centroid(n, level, c);
      fx += m.x() * n.count, fy += m.y() * n.count, fz += m.z() * n.count;
      fn += n.count;
      return;
    }
    if (map.is_leaf(n.count, level)) {
      for_points(n, [&](const Point& p) {
        if (mask && !keep_point(p, mask)) return;
        bool in = true;
        if (!all) cone.classify(p, in);
        if (in) fx += p.x, fy += p.y, fz += p.z, ++fn;
      });
      stats->points_read += n.count;
      stats->points_classified += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) {
      fovea_pass(ch, level - 1, cc, mask, all);
    });
  }
  /// d0 (Eq. 9–10) from the points inside the keep cones: the 5° cone's centroid, else the gaze
  /// hit, else the kept points' centroid, as fovea_distance() over them.
  D0 find_d0(const GazeRay& ray, const Eigen::Vector3d* gaze_hit) {
    fx = fy = fz = 0, fn = 0;
    const int K = map.root_level();
    for (const LodMap::Root& r : map.roots()) fovea_pass(r.node, K, r.cell, keep_all, false);
    if (fn > 0) return {(Eigen::Vector3d(fx, fy, fz) / static_cast<double>(fn) - ray.eye).norm(), D0Source::fovea_centroid};
    if (gaze_hit) return {(*gaze_hit - ray.eye).norm(), D0Source::gaze_hit};
    if (keep_all == 0) {
      if (map.size() > 0) return {(map.centroid() - ray.eye).norm(), D0Source::cloud_centroid};
      return {0.0, D0Source::none};
    }
    for (const LodMap::Root& r : map.roots()) fovea_pass(r.node, K, r.cell, keep_all, true);
    if (fn > 0) return {(Eigen::Vector3d(fx, fy, fz) / static_cast<double>(fn) - ray.eye).norm(), D0Source::cloud_centroid};
    return {0.0, D0Source::none};
  }

  /// A leaf's points: its run of slots when it holds one, else its list.
  template <class F>
  void for_points(const LodMap::Node& n, F&& f) const {
    if (n.first != LodMap::kNone) {
      for (const Point& p : map.range(n)) f(p);
    } else {
      for (std::uint32_t s = n.link; s != LodMap::kNone; s = map.next(s)) f(map.point(s));
    }
  }

  /// Whether all of a node's points fall into one voxel of region k's grid (edge v anchored at the
  /// origin, the index floor(x / v) as VoxelSampler computes it): then its sums are that voxel's
  /// share exactly, whatever the node's size. The cube is widened by the fixed-point rounding.
  bool in_one_voxel(std::size_t k, int level, const std::array<std::int32_t, 3>& c) const {
    const double e = map.edge_m(level), m = 2 * LodMap::kQuantum, inv = inv_voxel[k];
    for (int a = 0; a < 3; ++a) {
      const double lo = map.anchor()[a] + c[a] * e;
      if (floor64((lo - m) * inv) != floor64((lo + e + m) * inv)) return false;
    }
    return true;
  }

  /// The children of an inner node of `level`, their nodes prefetched first, then what each child
  /// reads next (an inner child's block of links, a leaf's first point): a node's later children sit
  /// after its earlier children's subtrees (depth first), so their loads would miss one by one;
  /// so they miss together.
  template <class F>
  void for_children(const LodMap::Node& n, int level, const std::array<std::int32_t, 3>& c, F&& f) {
    const auto& b = map.children(n);
    for (unsigned o = 0; o < 8; ++o)
      if (b[o] != LodMap::kNone) __builtin_prefetch(&map.node(b[o]));
    for (unsigned o = 0; o < 8; ++o)
      if (b[o] != LodMap::kNone) {
        const LodMap::Node& ch = map.node(b[o]);
        if (!map.is_leaf(ch.count, level - 1)) __builtin_prefetch(&map.children(ch));
        else if (ch.first != LodMap::kNone) __builtin_prefetch(&map.point(ch.first));
      }
    for (unsigned o = 0; o < 8; ++o)
      if (b[o] != LodMap::kNone)
        f(b[o], std::array<std::int32_t, 3>{2 * c[0] + static_cast<int>(o & 1), 2 * c[1] + static_cast<int>((o >> 1) & 1),
                                            2 * c[2] + static_cast<int>((o >> 2) & 1)});
  }

  void add_raw(std::size_t k, const Point& p) {
    if (voxel[k] > 0) out->grids[k].add(p);
    else out->put(k, p);
    ++out->points_in[k];
  }
  void add_node(std::size_t k, const LodMap::Node& n, int level, const std::array<std::int32_t, 3>& c) {
    const Eigen::Vector3d m = map.anchor() + map.local_centroid(n, level, c);
    const double w = n.count;
    out->grids[k].add(m.x(), m.y(), m.z(), m.x() * w, m.y() * w, m.z() * w, n.sr, n.sg, n.sb, n.count);
    out->points_in[k] += n.count;
    ++stats->nodes_used;
  }

  /// Angular selection: how much coarser than Eq. 12 a node may be at its distance (>= 1).
  double scale(int level, const std::array<std::int32_t, 3>& c) const {
    if (inv_d0 == 0) return 1.0;
    const double e = map.edge_m(level);
    const Eigen::Vector3d centre((c[0] + 0.5) * e, (c[1] + 0.5) * e, (c[2] + 0.5) * e);
    return std::max(1.0, ((centre - eye).norm() - e) * inv_d0);
  }

  /// The level whose cells stand for the points of a node wholly inside sampled region k that is
  /// coarser than use_edge: the coarsest level of the map's cell arrays with edge <= use_edge (times
  /// the node's angular scale, the smallest of its points'), below `level`; -1 when it has none.
  int cells_level(std::size_t k, int level, double scale) const {
    const int L = scale > 1 ? cell_level_within(use_edge[k] * scale) : cell_level[k];
    return L < level ? L : -1;
  }
  /// The coarsest level of the map's cell arrays whose edge is <= `edge` (metres), -1 when none is.
  int cell_level_within(double edge) const {
    const double x = edge * inv_leaf_edge;
    const int L = x >= 1 ? std::ilogb(x) : -1;
    return L >= 0 && map.cells(L) ? L : -1;
  }

  /// The first cell of `lv` at or after the cursor whose first slot is >= `slot` (galloping from
  /// the cursor: the walk reads each level's cells forward; from 0 if it passed `slot`).
  static std::uint32_t seek(const LodLevelCells& lv, std::uint32_t j, std::uint32_t slot) {
    const std::uint32_t* first = lv.first.data();
    const auto n = static_cast<std::uint32_t>(lv.first.size());  // first[n - 1]: every point laid out, > slot
    if (j >= n || first[j] > slot) j = 0;
    std::uint32_t lo = j, hi = j, step = 1;
    while (hi < n && first[hi] < slot) {
      lo = hi + 1;
      hi += step;
      step *= 2;
    }
    return static_cast<std::uint32_t>(std::lower_bound(first + lo, first + std::min(hi + 1, n), slot) - first);
  }

  /// A node wholly inside sampled region k, with its run of slots: its cells of level L go into the
  /// region's grid, as its descendants of level L would, with no walk and no point read. A leaf's
  /// points come grouped into their level-L cells (of edge <= use_edge) too.
  void add_cells(std::size_t k, const LodMap::Node& n, int L) {
    const LodLevelCells& lv = *map.cells(L);
    std::uint32_t j = seek(lv, cursor[L], n.first);
    const std::uint32_t* first = lv.first.data();
    if (first[j] != n.first) throw std::logic_error("lod selection: a node's run does not start a cell");
    const std::uint32_t end = n.first + n.count, j0 = j;
    LodGrid& g = out->grids[k];
    const double ax = map.anchor().x(), ay = map.anchor().y(), az = map.anchor().z();
    for (; first[j] < end; ++j) {
      const LodCell& c = lv.cells[j];
      const std::uint32_t cnt = first[j + 1] - first[j];
      const double w = cnt, x = ax + c.x, y = ay + c.y, z = az + c.z;
      g.add(x, y, z, x * w, y * w, z * w, c.sr, c.sg, c.sb, cnt);
    }
    cursor[L] = j;
    out->points_in[k] += n.count;
    stats->cells_used += j - j0;
  }

  /// Whether a node wholly inside region k is taken at once: an unsampled region's node with a run
  /// of points, or a sampled region's node that stands for its points.
  bool taken_whole(std::size_t k, const LodMap::Node& n, int level, const std::array<std::int32_t, 3>& c) const {
    if (voxel[k] == 0) return n.first != LodMap::kNone;
    return map.edge_m(level) <= use_edge[k] * scale(level, c) || in_one_voxel(k, level, c);
  }

  /// A node wholly inside region k.
  void inside(std::uint32_t i, int level, const std::array<std::int32_t, 3>& c, std::size_t k) {
    const LodMap::Node& n = map.node(i);
    ++stats->nodes_visited;
    if (voxel[k] == 0 && n.first != LodMap::kNone) {  // an unsampled region takes the node's run at once
      out->pieces[k].push_back({n.first, n.count, true});  // copied once, into the frame (merge)
      out->points_in[k] += n.count;
      stats->points_read += n.count;
      return;
    }
    if (voxel[k] > 0) {
      const double sc = scale(level, c);
      if (map.edge_m(level) <= use_edge[k] * sc) {
        add_node(k, n, level, c);
        return;
      }
      if (n.first != LodMap::kNone) {
        const int L = cells_level(k, level, sc);
        if (L >= 0) {
          add_cells(k, n, L);
          return;
        }
      }
      if (in_one_voxel(k, level, c)) {
        add_node(k, n, level, c);
        return;
      }
    }
    if (map.is_leaf(n.count, level)) {
      if (voxel[k] > 0 && n.first != LodMap::kNone) {
        LodGrid& g = out->grids[k];
        for (const Point& p : map.range(n)) g.add(p);
        out->points_in[k] += n.count;
      } else {
        for_points(n, [&](const Point& p) { add_raw(k, p); });
      }
      stats->points_read += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) { inside(ch, level - 1, cc, k); });
  }

  void select(std::uint32_t i, int level, const std::array<std::int32_t, 3>& c) {
    double clo, chi;
    range(level, c, clo, chi);
    const std::size_t klo = region_of(clo), khi = region_of(chi);
    if (klo == khi) return inside(i, level, c, klo);
    const LodMap::Node& n = map.node(i);
    ++stats->nodes_visited;
    if (map.is_leaf(n.count, level)) {
      for_points(n, [&](const Point& p) {
        bool in;
        add_raw(cone.classify(p, in), p);
      });
      stats->points_read += n.count;
      stats->points_classified += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) { select(ch, level - 1, cc); });
  }

  /// A node that straddles the keep cones of `mask` (`k`: its region when known, else -1): what
  /// lies wholly inside them all is selected as without cones, the rest descended to its points,
  /// each kept by the cones' exact rule.
  void select_kept(std::uint32_t i, int level, const std::array<std::int32_t, 3>& c, int k, std::uint32_t mask) {
    if (!keep_node(level, c, mask)) {
      ++stats->nodes_visited;
      return;
    }
    if (k < 0) {
      double clo, chi;
      range(level, c, clo, chi);
      const std::size_t klo = region_of(clo);
      if (klo == region_of(chi)) k = static_cast<int>(klo);
    }
    if (mask == 0) {
      if (k >= 0) inside(i, level, c, static_cast<std::size_t>(k));
      else select(i, level, c);
      return;
    }
    const LodMap::Node& n = map.node(i);
    ++stats->nodes_visited;
    if (map.is_leaf(n.count, level)) {
      for_points(n, [&](const Point& p) {
        if (!keep_point(p, mask)) return;
        bool in;
        add_raw(k >= 0 ? static_cast<std::size_t>(k) : cone.classify(p, in), p);
      });
      stats->points_read += n.count;
      stats->points_classified += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) {
      select_kept(ch, level - 1, cc, k, mask);
    });
  }

  /// Cuts pass 2 into subtrees in the serial walk's order: a node is one item when it holds at most
  /// `most` points, is a leaf, or lies in one region that takes it whole; else its children are.
  /// `weights` estimates each item's cost (a run copied at once costs little, a node taken whole one
  /// add). Depends on the map and the frame only.
  void split(std::uint32_t i, int level, const std::array<std::int32_t, 3>& c, int k, std::uint32_t mask,
             std::size_t most, std::vector<WalkItem>& items, std::vector<std::uint64_t>& weights) {
    const LodMap::Node& n = map.node(i);
    if (mask && !keep_node(level, c, mask)) return;  // outside a keep cone: nothing of it is selected
    if (k < 0) {
      double clo, chi;
      range(level, c, clo, chi);
      const std::size_t klo = region_of(clo);
      if (klo == region_of(chi)) k = static_cast<int>(klo);
    }
    const bool whole = mask == 0 && k >= 0 && taken_whole(static_cast<std::size_t>(k), n, level, c);
    if (whole || n.count <= most || map.is_leaf(n.count, level)) {
      items.push_back({i, level, c, k, mask});
      // Costs: a run copied, one add, a node's cells (about a point's add each, fewer than its
      // points), its points.
      const bool cells = !whole && mask == 0 && k >= 0 && voxel[k] > 0 && n.first != LodMap::kNone &&
                         cells_level(static_cast<std::size_t>(k), level, scale(level, c)) >= 0;
      weights.push_back(whole ? (voxel[k] == 0 ? n.count / 16 + 1 : 1) : cells ? n.count / 2 + 1 : n.count);
      return;
    }
    ++stats->nodes_visited;
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) {
      split(ch, level - 1, cc, k, mask, most, items, weights);
    });
  }
  void run_item(const WalkItem& it) {
    const double e = map.edge_m(it.level);
    const Eigen::Vector3d lo = map.anchor() + Eigen::Vector3d(it.cell[0] * e, it.cell[1] * e, it.cell[2] * e);
    for (std::size_t k = 0; k <= last; ++k)
      if (voxel[k] > 0) out->grids[k].bound(lo, e);
    if (it.keep) select_kept(it.node, it.level, it.cell, it.region, it.keep);
    else if (it.region < 0) select(it.node, it.level, it.cell);
    else inside(it.node, it.level, it.cell, static_cast<std::size_t>(it.region));
  }
};

LodSelector::LodSelector(LodSelectConfig config, ParallelFor parallel)
    : cfg_(config), parallel_(std::move(parallel)), work_(std::make_unique<Work>()) {
  if (!(cfg_.node_fraction > 0 && cfg_.node_fraction <= 1))
    throw std::invalid_argument("lod selection: node_fraction must be in (0, 1], got " + std::to_string(cfg_.node_fraction));
  if (cfg_.chunks < 1 || cfg_.chunks > 1024)
    throw std::invalid_argument("lod selection: chunks must be in 1..1024, got " + std::to_string(cfg_.chunks));
}
LodSelector::~LodSelector() = default;
LodSelector::LodSelector(LodSelector&&) noexcept = default;
LodSelector& LodSelector::operator=(LodSelector&&) noexcept = default;

void LodSelector::set_parallel(ParallelFor parallel) { parallel_ = std::move(parallel); }

D0 LodSelector::d0(const LodMap& map, const GazeRay& ray, const Eigen::Vector3d* gaze_hit, std::span<const KeepCone> keep) {
  const double fovea_deg = kRetinalRegions[0].outer_deg;
  const double bounds[1] = {180.0};
  const ConeClassifier cone(ray, bounds, fovea_deg);  // validates the ray; its fovea test is run()'s
  std::vector<Keep> keeps;
  make_keeps(map, keep, keeps);
  LodSelectStats stats;
  Frame fr{map, cone, ray.eye - map.anchor(), ray.direction.normalized(), 0};
  fr.cos_fovea = std::cos(fovea_deg / kDeg);
  fr.stats = &stats;
  fr.keeps = keeps.data();
  fr.keep_all = keeps.empty() ? 0 : static_cast<std::uint32_t>((std::uint64_t{1} << keeps.size()) - 1);
  return fr.find_d0(ray, gaze_hit);
}

const FoveatedFrame& LodSelector::run(const LodMap& map, const GazeRay& ray, const Profile& profile,
                                      const Eigen::Vector3d* gaze_hit, std::span<const KeepCone> keep) {
  FoveatedFrame& f = frame_;
  stats_ = {};
  f.points_in = map.size();
  f.layout_id = map.layout_id();
  auto t0 = std::chrono::steady_clock::now();
  outer_.clear();
  for (const auto& r : profile.regions) outer_.push_back(r.outer_deg);
  const double fovea_deg = kRetinalRegions[0].outer_deg;
  const ConeClassifier cone(ray, outer_, fovea_deg);  // validates the ray and the regions
  if (!work_) work_ = std::make_unique<Work>();  // a moved-from selector
  Work& w = *work_;
  make_keeps(map, keep, w.keeps);
  Frame fr{map, cone, ray.eye - map.anchor(), ray.direction.normalized(), outer_.size() - 1};
  for (std::size_t k = 0; k < outer_.size(); ++k) fr.cos_outer[k] = std::cos(outer_[k] / kDeg);
  fr.cos_fovea = std::cos(fovea_deg / kDeg);
  fr.stats = &stats_;
  fr.keeps = w.keeps.data();
  fr.keep_all = w.keeps.empty() ? 0 : static_cast<std::uint32_t>((std::uint64_t{1} << w.keeps.size()) - 1);
  const int K = map.root_level();

  // d0 (Eq. 9–10): the points inside the 5° cone (and the keep cones), as fovea_distance() does.
  f.d0 = fr.find_d0(ray, gaze_hit);
  f.partition_ms = ms_since(t0);

  t0 = std::chrono::steady_clock::now();
  const std::size_t n = profile.regions.size();
  f.regions.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    FoveatedRegion& out = f.regions[k];
    out.spec = &profile.regions[k];
    out.voxel_size_m = region_voxel_m(profile, profile.regions[k], f.d0.d0_m);
    fr.voxel[k] = out.voxel_size_m > 0 ? out.voxel_size_m : 0;
    fr.use_edge[k] = fr.voxel[k] * cfg_.node_fraction;
    fr.inv_voxel[k] = fr.voxel[k] > 0 ? 1.0 / fr.voxel[k] : 0.0;
  }
  fr.inv_leaf_edge = 1.0 / map.edge_m(0);
  for (std::size_t k = 0; k < n; ++k) fr.cell_level[k] = fr.cell_level_within(fr.use_edge[k]);  // unsampled: edge 0, none
  fr.inv_d0 = cfg_.angular && f.d0.d0_m > 0 ? 1.0 / f.d0.d0_m : 0.0;

  // Pass 2 in chunks: the walk is cut into subtrees (split(), in the serial walk's order) and those
  // into cfg_.chunks runs of about equal estimated cost, each selected into its own grids and
  // point lists, on the executor; then each region merges its chunks in chunk order. The cut
  // depends on the map and the frame only, so the frame is the same whatever the threads.
  w.items.clear();
  w.weights.clear();
  const std::size_t C = cfg_.chunks;
  const std::size_t most = std::max<std::size_t>(map.config().leaf_points, map.size() / (C * 8));
  for (const LodMap::Root& r : map.roots()) fr.split(r.node, K, r.cell, -1, fr.keep_all, most, w.items, w.weights);
  std::uint64_t total = 0;
  for (const std::uint64_t x : w.weights) total += x;
  if (w.chunks.size() < C) w.chunks.resize(C);
  if (w.seams.size() < n) w.seams.resize(n), w.seam_at.resize(n);
  w.merged.assign(n, 0);
  {
    std::size_t c = 0;
    std::uint64_t sum = 0;
    w.chunks[0].first = 0;
    for (std::size_t j = 0; j < w.items.size(); ++j) {
      sum += w.weights[j];
      if (c + 1 < C && sum * C >= (c + 1) * total) {
        w.chunks[c].last = j + 1;
        w.chunks[++c].first = j + 1;
      }
    }
    w.chunks[c].last = w.items.size();
    for (++c; c < C; ++c) w.chunks[c].first = w.chunks[c].last = w.items.size();
  }
  const auto select_chunk = [&](std::size_t c) {
    WalkChunk& ck = w.chunks[c];
    ck.grids.resize(n);
    ck.points.resize(n);
    ck.pieces.resize(n);
    ck.points_in.assign(n, 0);
    ck.stats = {};
    for (std::size_t k = 0; k < n; ++k) {
      ck.points[k].clear();
      ck.pieces[k].clear();
      if (fr.voxel[k] > 0) ck.grids[k].begin(fr.voxel[k]);
    }
    Frame local = fr;
    local.out = &ck;
    local.stats = &ck.stats;
    for (std::size_t j = ck.first; j < ck.last; ++j) local.run_item(w.items[j]);
  };
  const auto merge_region = [&](std::size_t k) {
    FoveatedRegion& out = f.regions[k];
    out.points_in = 0;
    out.parts.clear();
    for (std::size_t c = 0; c < C; ++c) out.points_in += w.chunks[c].points_in[k];
    if (fr.voxel[k] > 0) {
      // The chunks' voxels in chunk order: a voxel inside its item is the frame's as it is; a seam
      // voxel goes into the seam grid (its sums added in chunk order) and takes the place of its
      // first add, filled once every chunk's share is in. So the voxels come in the order of their
      // first add over the whole walk.
      std::size_t size = 0;
      for (std::size_t c = 0; c < C; ++c) size += w.chunks[c].grids[k].voxels().size();
      out.points.clear();
      out.points.reserve(size);
      LodGrid& seams = w.seams[k];
      std::vector<std::uint32_t>& at = w.seam_at[k];
      seams.begin(fr.voxel[k]);
      at.clear();
      std::size_t merges = 0;
      for (std::size_t c = 0; c < C; ++c)
        for (const LodGrid::Acc& a : w.chunks[c].grids[k].voxels()) {
          if (!a.seam) {
            out.points.push_back(LodGrid::centroid(a));
            continue;
          }
          bool created;
          LodGrid::Acc& m = seams.merge(a, created);
          if (created) {
            at.push_back(static_cast<std::uint32_t>(out.points.size()));
            out.points.emplace_back();
          } else if (m.seam == 1) {  // a second chunk's share: counted once a voxel
            m.seam = 2;
            ++merges;
          }
        }
      const std::vector<LodGrid::Acc>& sv = seams.voxels();
      for (std::size_t i = 0; i < sv.size(); ++i) out.points[at[i]] = LodGrid::centroid(sv[i]);
      w.merged[k] = merges;
    } else {
      std::size_t size = 0;
      for (std::size_t c = 0; c < C; ++c)
        for (const WalkChunk::Piece& q : w.chunks[c].pieces[k]) size += q.count;
      out.points.clear();
      out.points.reserve(size);
      for (std::size_t c = 0; c < C; ++c)
        for (const WalkChunk::Piece& q : w.chunks[c].pieces[k]) {
          const Point* from = q.run ? &map.point(q.first) : w.chunks[c].points[k].data() + q.first;
          if (q.run && cfg_.part_min_points > 0 && q.count >= cfg_.part_min_points)
            out.parts.push_back({static_cast<std::uint32_t>(out.points.size()), q.count, q.first});
          out.points.insert(out.points.end(), from, from + q.count);
        }
    }
  };
  if (parallel_) {
    parallel_(C, select_chunk);
    parallel_(n, merge_region);
  } else {
    for (std::size_t c = 0; c < C; ++c) select_chunk(c);
    for (std::size_t k = 0; k < n; ++k) merge_region(k);
  }
  for (std::size_t k = 0; k < n; ++k) stats_.voxels_merged += w.merged[k];
  for (std::size_t c = 0; c < C; ++c) {
    const LodSelectStats& s = w.chunks[c].stats;
    stats_.nodes_visited += s.nodes_visited, stats_.nodes_used += s.nodes_used;
    stats_.points_read += s.points_read, stats_.points_classified += s.points_classified;
    stats_.cells_used += s.cells_used;
  }
  if (fr.keep_all) {  // the frame's input: the kept points
    f.points_in = 0;
    for (const FoveatedRegion& r : f.regions) f.points_in += r.points_in;
  }
  f.sampling_ms = ms_since(t0);
  return f;
}

}  // namespace fovea
