#include "fovea/common/lod_map.hpp"

#include <algorithm>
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

void LodMap::clear() {
  roots_.clear();
  nodes_.clear();
  blocks_.clear();
  pts_.clear();
  links_.clear();
  ranges_ = false;
  changed_ = 0;
  free_nodes_.clear();
  free_blocks_.clear();
  free_slots_ = kNone;
  points_ = 0;
  slot_key_.clear();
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
  changed_ = 0;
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
  m.bytes = nodes_.capacity() * sizeof(Node) + blocks_.capacity() * sizeof(blocks_[0]) +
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
}  // namespace

namespace {
/// floor(v) for |v| < 2^63, without a libm call (the build targets baseline x86-64, no roundsd).
inline std::int64_t floor64(double v) {
  const auto t = static_cast<std::int64_t>(v);
  return t - (static_cast<double>(t) > v);
}
}  // namespace

/// One frame's traversal state, in the anchor's frame (local = map − anchor) so that a map far
/// from the map frame's origin is classified with the same precision as one at it.
struct LodSelector::Frame {
  const LodMap& map;
  const ConeClassifier& cone;
  Eigen::Vector3d eye;  ///< local
  Eigen::Vector3d dir;  ///< unit
  std::size_t last = 0;
  double outer[16] = {};
  double voxel[16] = {};       ///< Eq. 12 size per region, 0 = unsampled
  double use_edge[16] = {};    ///< largest edge of a node across voxels that stands for its points
  double inv_voxel[16] = {};   ///< 1 / voxel
  FoveatedFrame& out;
  std::vector<VoxelSampler>& samplers;
  LodSelectStats& stats;
  // d0 pass
  double fovea_deg = 5.0;
  double inv_d0 = 0;  ///< angular selection: 1/d0, else 0
  double fx = 0, fy = 0, fz = 0;
  std::size_t fn = 0;

  /// Eccentricity range (degrees) of a node's bounding sphere; [0, 180] when the eye is inside it.
  void range(int level, const std::array<std::int32_t, 3>& c, double& lo, double& hi) const {
    const double e = map.edge_m(level);
    const Eigen::Vector3d centre((c[0] + 0.5) * e, (c[1] + 0.5) * e, (c[2] + 0.5) * e);
    const Eigen::Vector3d v = centre - eye;
    // Radius with a margin for the fixed-point rounding of the points into their cells.
    const double rho = e * 0.8660254037844387 + 2 * LodMap::kQuantum;
    const double D = v.norm();
    if (D <= rho * 1.000001) {
      lo = 0, hi = 180;
      return;
    }
    const double h = v.dot(dir);
    const double perp = v.cross(dir).norm();
    const double theta = std::atan2(perp, h);
    // 1e-6 rad: wider than the partition's boundary tolerance (2e-6 relative on d²).
    const double alpha = std::asin(rho / D) + 1e-6;
    lo = std::max(0.0, (theta - alpha) * kDeg);
    hi = std::min(180.0, (theta + alpha) * kDeg);
  }
  std::size_t region_of(double deg) const {
    if (deg >= 90.0) return last;
    for (std::size_t k = 0; k < last; ++k)
      if (deg <= outer[k]) return k;
    return last;
  }

  void fovea_pass(std::uint32_t i, int level, std::array<std::int32_t, 3> c) {
    const LodMap::Node& n = map.node(i);
    ++stats.nodes_visited;
    double lo, hi;
    range(level, c, lo, hi);
    if (lo > fovea_deg || lo >= 90.0) return;
    if (hi < fovea_deg && hi < 90.0) {
      const Eigen::Vector3d m = map.anchor() + map.local_centroid(n, level, c);
      fx += m.x() * n.count, fy += m.y() * n.count, fz += m.z() * n.count;
      fn += n.count;
      return;
    }
    if (map.is_leaf(n.count, level)) {
      for_points(n, [&](const Point& p) {
        bool in;
        cone.classify(p, in);
        if (in) fx += p.x, fy += p.y, fz += p.z, ++fn;
      });
      stats.points_read += n.count;
      stats.points_classified += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) { fovea_pass(ch, level - 1, cc); });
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

  template <class F>
  void for_children(const LodMap::Node& n, int level, const std::array<std::int32_t, 3>& c, F&& f) {
    (void)level;
    const auto& b = map.children(n);
    for (unsigned o = 0; o < 8; ++o)
      if (b[o] != LodMap::kNone)
        f(b[o], std::array<std::int32_t, 3>{2 * c[0] + static_cast<int>(o & 1), 2 * c[1] + static_cast<int>((o >> 1) & 1),
                                            2 * c[2] + static_cast<int>((o >> 2) & 1)});
  }

  void add_raw(std::size_t k, const Point& p) {
    if (voxel[k] > 0) samplers[k].add(p.x, p.y, p.z, p.x, p.y, p.z, p.r, p.g, p.b, 1);
    else out.regions[k].points.push_back(p);
    ++out.regions[k].points_in;
  }
  void add_node(std::size_t k, const LodMap::Node& n, int level, const std::array<std::int32_t, 3>& c) {
    const Eigen::Vector3d m = map.anchor() + map.local_centroid(n, level, c);
    const double w = n.count;
    samplers[k].add(m.x(), m.y(), m.z(), m.x() * w, m.y() * w, m.z() * w, n.sr, n.sg, n.sb, n.count);
    out.regions[k].points_in += n.count;
    ++stats.nodes_used;
  }

  /// Angular selection: how much coarser than Eq. 12 a node may be at its distance (>= 1).
  double scale(int level, const std::array<std::int32_t, 3>& c) const {
    if (inv_d0 == 0) return 1.0;
    const double e = map.edge_m(level);
    const Eigen::Vector3d centre((c[0] + 0.5) * e, (c[1] + 0.5) * e, (c[2] + 0.5) * e);
    return std::max(1.0, ((centre - eye).norm() - e) * inv_d0);
  }

  /// A node wholly inside region k.
  void inside(std::uint32_t i, int level, const std::array<std::int32_t, 3>& c, std::size_t k) {
    const LodMap::Node& n = map.node(i);
    ++stats.nodes_visited;
    if (voxel[k] == 0 && n.first != LodMap::kNone) {  // an unsampled region takes the node's run at once
      const std::span<const Point> run = map.range(n);
      out.regions[k].points.insert(out.regions[k].points.end(), run.begin(), run.end());
      out.regions[k].points_in += n.count;
      stats.points_read += n.count;
      return;
    }
    if (voxel[k] > 0 && (map.edge_m(level) <= use_edge[k] * scale(level, c) || in_one_voxel(k, level, c))) {
      add_node(k, n, level, c);
      return;
    }
    if (map.is_leaf(n.count, level)) {
      if (voxel[k] > 0 && n.first != LodMap::kNone) {
        VoxelSampler& g = samplers[k];
        for (const Point& p : map.range(n)) g.add(p.x, p.y, p.z, p.x, p.y, p.z, p.r, p.g, p.b, 1);
        out.regions[k].points_in += n.count;
      } else {
        for_points(n, [&](const Point& p) { add_raw(k, p); });
      }
      stats.points_read += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) { inside(ch, level - 1, cc, k); });
  }

  void select(std::uint32_t i, int level, const std::array<std::int32_t, 3>& c) {
    double lo, hi;
    range(level, c, lo, hi);
    const std::size_t klo = region_of(lo), khi = region_of(hi);
    if (klo == khi) return inside(i, level, c, klo);
    const LodMap::Node& n = map.node(i);
    ++stats.nodes_visited;
    if (map.is_leaf(n.count, level)) {
      for_points(n, [&](const Point& p) {
        bool in;
        add_raw(cone.classify(p, in), p);
      });
      stats.points_read += n.count;
      stats.points_classified += n.count;
      return;
    }
    for_children(n, level, c, [&](std::uint32_t ch, const std::array<std::int32_t, 3>& cc) { select(ch, level - 1, cc); });
  }
};

LodSelector::LodSelector(LodSelectConfig config) : cfg_(config) {
  if (!(cfg_.node_fraction > 0 && cfg_.node_fraction <= 1))
    throw std::invalid_argument("lod selection: node_fraction must be in (0, 1], got " + std::to_string(cfg_.node_fraction));
}

const FoveatedFrame& LodSelector::run(const LodMap& map, const GazeRay& ray, const Profile& profile,
                                      const Eigen::Vector3d* gaze_hit) {
  FoveatedFrame& f = frame_;
  stats_ = {};
  f.points_in = map.size();
  auto t0 = std::chrono::steady_clock::now();
  outer_.clear();
  for (const auto& r : profile.regions) outer_.push_back(r.outer_deg);
  const double fovea_deg = kRetinalRegions[0].outer_deg;
  const ConeClassifier cone(ray, outer_, fovea_deg);  // validates the ray and the regions
  Frame fr{map, cone, ray.eye - map.anchor(), ray.direction.normalized(), outer_.size() - 1, {}, {}, {}, {}, f, samplers_, stats_};
  for (std::size_t k = 0; k < outer_.size(); ++k) fr.outer[k] = outer_[k];
  fr.fovea_deg = fovea_deg;
  const int K = map.root_level();

  // d0 (Eq. 9–10): the points inside the 5° cone, as fovea_distance() does.
  for (const LodMap::Root& r : map.roots()) fr.fovea_pass(r.node, K, r.cell);
  if (fr.fn > 0) {
    f.d0 = {(Eigen::Vector3d(fr.fx, fr.fy, fr.fz) / static_cast<double>(fr.fn) - ray.eye).norm(), D0Source::fovea_centroid};
  } else if (gaze_hit) {
    f.d0 = {(*gaze_hit - ray.eye).norm(), D0Source::gaze_hit};
  } else if (map.size() > 0) {
    f.d0 = {(map.centroid() - ray.eye).norm(), D0Source::cloud_centroid};
  } else {
    f.d0 = {0.0, D0Source::none};
  }
  f.partition_ms = ms_since(t0);

  t0 = std::chrono::steady_clock::now();
  const std::size_t n = profile.regions.size();
  f.regions.resize(n);
  if (samplers_.size() < n) samplers_.resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    FoveatedRegion& out = f.regions[k];
    out.spec = &profile.regions[k];
    out.voxel_size_m = region_voxel_m(profile, profile.regions[k], f.d0.d0_m);
    out.points_in = 0;
    out.points.clear();
    fr.voxel[k] = out.voxel_size_m > 0 ? out.voxel_size_m : 0;
    fr.use_edge[k] = fr.voxel[k] * cfg_.node_fraction;
    fr.inv_voxel[k] = fr.voxel[k] > 0 ? 1.0 / fr.voxel[k] : 0.0;
    fr.inv_d0 = cfg_.angular && f.d0.d0_m > 0 ? 1.0 / f.d0.d0_m : 0.0;
    if (fr.voxel[k] > 0) samplers_[k].begin(fr.voxel[k]);
  }
  for (const LodMap::Root& r : map.roots()) fr.select(r.node, K, r.cell);
  for (std::size_t k = 0; k < n; ++k)
    if (fr.voxel[k] > 0) samplers_[k].finish(f.regions[k].points);
  f.sampling_ms = ms_since(t0);
  return f;
}

}  // namespace fovea
