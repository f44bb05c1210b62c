// ElasticFusion-style surfel fusion on the CPU (see surfel_map.hpp for the algorithm).
#include "fovea/server/fusion/surfel_map.hpp"

#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>
#include <filesystem>
#include <limits>
#include <stdexcept>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/error.hpp"
#include "parallel.hpp"
#include "voxel_index.hpp"

#if defined(__SSE2__)
#include <immintrin.h>
#endif

namespace fovea::server::fusion {
namespace {

using detail::parallel_bands;
using detail::parallel_bands_after;
using detail::parallel_chunks;
using detail::parallel_for;
using Clock = std::chrono::steady_clock;

constexpr double kPi = 3.14159265358979323846;
constexpr std::uint64_t kNoCell = ~std::uint64_t{0};
constexpr int kBlock = 4;  ///< surfels kept per measurement pixel's block (the nearest)
constexpr double kFarMarginM = 0.25;  ///< of the index map's far plane beyond what can associate

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }
std::uint32_t cell_id(std::uint64_t c) { return static_cast<std::uint32_t>(c); }
float cell_z(std::uint64_t c) { return std::bit_cast<float>(static_cast<std::uint32_t>(c >> 32)); }

static_assert(sizeof(SurfelMap::HotBlock::px) / sizeof(float) == kBlock, "a HotBlock lane per block entry");

/// Lane j of a block's gate copies from surfel s.
void set_lane(SurfelMap::HotBlock& h, std::size_t j, const Surfel& s) {
  h.px[j] = s.position.x(), h.py[j] = s.position.y(), h.pz[j] = s.position.z(), h.radius_m[j] = s.radius_m;
  h.nx[j] = s.normal.x(), h.ny[j] = s.normal.y(), h.nz[j] = s.normal.z(), h.confidence[j] = s.confidence;
}
Eigen::Vector3f lane_position(const SurfelMap::HotBlock& h, std::size_t j) { return {h.px[j], h.py[j], h.pz[j]}; }
Eigen::Vector3f lane_normal(const SurfelMap::HotBlock& h, std::size_t j) { return {h.nx[j], h.ny[j], h.nz[j]}; }

// The gates on a block's four entries at once (GCC vector extensions: SSE on x86-64, whatever the
// target has elsewhere). Each lane computes exactly what the scalar gate did, in the same order
// (Eigen's 3-vector dot and squaredNorm are x0 + (x1 + x2)), so the map is the same bit for bit.
using F4 = float __attribute__((vector_size(16)));
using I4 = std::int32_t __attribute__((vector_size(16)));
F4 load4(const float* p) {
  F4 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
/// Bit j set when lane j of m is set (m from a vector comparison: 0 or −1 per lane).
unsigned bits4(I4 m) {
#if defined(__SSE2__)
  return static_cast<unsigned>(_mm_movemask_ps(reinterpret_cast<__m128>(m)));
#else
  return (m[0] & 1u) | (m[1] & 2u) | (m[2] & 4u) | (m[3] & 8u);
#endif
}
/// The lanes of a block's first n entries.
unsigned first_lanes(unsigned n) { return (1u << n) - 1u; }

/// Intrinsics of a map at 1/s of the frame's resolution (pixel centres at integers).
capture::Intrinsics scaled(const capture::Intrinsics& k, int s) {
  capture::Intrinsics m = k;
  m.width = k.width / s, m.height = k.height / s;
  m.fx = k.fx / s, m.fy = k.fy / s;
  m.cx = (k.cx - 0.5 * (s - 1)) / s, m.cy = (k.cy - 0.5 * (s - 1)) / s;
  return m;
}

}  // namespace

SurfelMap::SurfelMap(FusionConfig config) : config_(config), voxels_(std::make_unique<detail::VoxelIndex>()) {
  if (config_.threads < 1) throw std::invalid_argument("SurfelMap: threads must be >= 1");
  if (config_.max_surfels < 1) throw std::invalid_argument("SurfelMap: max_surfels must be >= 1");
  if (config_.scale < 1 || config_.index_supersample < 1)
    throw std::invalid_argument("SurfelMap: scale and index_supersample must be >= 1");
  feed_cos_normal_ = static_cast<float>(std::cos(kFeedNormalDeg * kPi / 180.0));
}

SurfelMap::~SurfelMap() = default;
SurfelMap::SurfelMap(SurfelMap&&) noexcept = default;
SurfelMap& SurfelMap::operator=(SurfelMap&&) noexcept = default;

namespace {
/// A surfel's averaged colour as the feed carries it (8-bit sRGB, rounded as to_cloud does).
std::array<std::uint8_t, 3> feed_rgb(const Eigen::Vector3f& c) {
  const auto q = [](float v) { return static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L)); };
  return {q(c.x()), q(c.y()), q(c.z())};
}
}  // namespace

bool SurfelMap::feed_due(std::size_t i) const {
  const Surfel& s = surfels_[i];
  const Reported& r = reported_[i];
  if (!stable(s)) return r.in_set;
  if (!r.in_set) return true;
  const float lim = kFeedMoveFraction * std::min(s.radius_m, r.disc.radius_m);
  return (s.position - r.disc.center).squaredNorm() > lim * lim || s.normal.dot(r.disc.normal) < feed_cos_normal_ ||
         std::abs(s.radius_m - r.disc.radius_m) > kFeedRadiusFraction * r.disc.radius_m;
}

void SurfelMap::feed_check(std::size_t i) {
  if (!feed_due(i)) return;
  const Surfel& s = surfels_[i];
  Reported& r = reported_[i];
  if (!stable(s)) {
    feed_leave(i);
    return;
  }
  r.in_set = true;
  r.disc = Disc{s.position, s.normal, s.radius_m, feed_rgb(s.colour)};
  if (r.slot >= 0) {
    pending_[static_cast<std::size_t>(r.slot)].kind = PendingEntry::kUpsert;
  } else {
    r.slot = static_cast<std::int32_t>(pending_.size());
    pending_.push_back({PendingEntry::kUpsert, s.key, static_cast<std::int64_t>(i)});
  }
}

void SurfelMap::feed_leave(std::size_t i) {
  Reported& r = reported_[i];
  if (!r.in_set) return;
  r.in_set = false;
  if (r.known) {  // the consumer holds it: it must hear that it went
    if (r.slot >= 0) {
      pending_[static_cast<std::size_t>(r.slot)].kind = PendingEntry::kRemove;
    } else {
      r.slot = static_cast<std::int32_t>(pending_.size());
      pending_.push_back({PendingEntry::kRemove, surfels_[i].key, static_cast<std::int64_t>(i)});
    }
  } else if (r.slot >= 0) {  // appeared and went between two takes: nothing to tell
    PendingEntry& e = pending_[static_cast<std::size_t>(r.slot)];
    e.kind = PendingEntry::kNone;
    e.index = -1;
    r.slot = -1;
  }
}

void SurfelMap::feed_moved(std::size_t from, std::size_t to) {
  reported_[to] = reported_[from];
  if (reported_[to].slot >= 0) pending_[static_cast<std::size_t>(reported_[to].slot)].index = static_cast<std::int64_t>(to);
}

void SurfelMap::remove_listed(std::vector<std::uint32_t>& list) {
  std::sort(list.begin(), list.end(), std::greater<>());
  for (const std::uint32_t i : list) {
    // Descending: every listed index above i is gone already, so the last surfel is a live one.
    feed_leave(i);
    if (reported_[i].slot >= 0) pending_[static_cast<std::size_t>(reported_[i].slot)].index = -1;
    const std::size_t last = surfels_.size() - 1;
    if (i != last) {
      surfels_[i] = surfels_[last];
      feed_moved(last, i);
      ++disorder_;
    }
    voxels_->remove_swap(i, static_cast<std::uint32_t>(last));
    dead_[i] = 0;
    surfels_.pop_back();
    reported_.pop_back();
    dead_.pop_back();
  }
  list.clear();
}

void SurfelMap::clear() {
  for (std::size_t i = 0; i < surfels_.size(); ++i) feed_leave(i);
  for (PendingEntry& e : pending_) e.index = -1;
  surfels_.clear();
  reported_.clear();
  dead_.clear();
  voxels_->clear();
  disorder_ = 0;
  view_ = ModelView{};
}

void SurfelMap::compact() {
  const std::vector<std::uint32_t> perm = voxels_->compact(config_.threads);
  const std::size_t n = surfels_.size();
  if (perm.size() != n) throw std::logic_error("SurfelMap::compact: a surfel is in no voxel");
  surfels_tmp_.resize(n);
  reported_tmp_.resize(n);
  // The feed's pending entries name surfels by index: a surfel with an entry (its slot; one surfel
  // per entry) relabels it on the way (the keys are what the feed publishes).
  parallel_for(config_.threads, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) {
      surfels_tmp_[k] = surfels_[perm[k]];
      reported_tmp_[k] = reported_[perm[k]];
      if (reported_tmp_[k].slot >= 0) pending_[static_cast<std::size_t>(reported_tmp_[k].slot)].index = static_cast<std::int64_t>(k);
    }
  }, 1 << 14);
  surfels_.swap(surfels_tmp_);
  reported_.swap(reported_tmp_);
  disorder_ = 0;
}

DiscChanges SurfelMap::take_stable_changes() {
  DiscChanges c;
  for (const PendingEntry& e : pending_) {
    if (e.kind == PendingEntry::kUpsert) {
      Reported& r = reported_[static_cast<std::size_t>(e.index)];
      c.upserted.emplace_back(e.key, r.disc);
      r.known = true;
      r.slot = -1;
    } else if (e.kind == PendingEntry::kRemove) {
      c.removed.push_back(e.key);
      if (e.index >= 0) {
        reported_[static_cast<std::size_t>(e.index)].known = false;
        reported_[static_cast<std::size_t>(e.index)].slot = -1;
      }
    }
  }
  pending_.clear();
  return c;
}

std::size_t SurfelMap::stable_count() const {
  return static_cast<std::size_t>(
      std::count_if(surfels_.begin(), surfels_.end(), [&](const Surfel& s) { return stable(s); }));
}

std::size_t SurfelMap::project(const capture::Intrinsics& k, int S, const Eigen::Isometry3d& T_world_camera, bool stable_only,
                        std::vector<std::uint64_t>& cells, std::vector<std::uint32_t>* expired, std::int64_t now_ns,
                        double far_m, bool cells_clear) const {
  const int Wb = k.width, Hb = k.height;
  const std::size_t S2 = static_cast<std::size_t>(S) * static_cast<std::size_t>(S);
  const std::size_t ncells = static_cast<std::size_t>(Wb) * static_cast<std::size_t>(Hb) * S2;
  const int T = config_.threads;
  if (cells_clear && cells.size() != ncells) {
    cells.assign(ncells, kNoCell);
  } else if (!cells_clear) {
    cells.resize(ncells);
    parallel_for(T, ncells, [&](std::size_t b, std::size_t e) { std::fill(cells.begin() + static_cast<std::ptrdiff_t>(b), cells.begin() + static_cast<std::ptrdiff_t>(e), kNoCell); }, 1 << 16);
  }
  const Eigen::Isometry3f T_cw = T_world_camera.inverse().cast<float>();
  const Eigen::Matrix3f R = T_cw.linear();
  const Eigen::Vector3f t = T_cw.translation();
  // Cell column cu = floor((u + 0.5)·S) for the pixel coordinate u = fx·x/z + cx.
  const float fxs = static_cast<float>(k.fx) * static_cast<float>(S), fys = static_cast<float>(k.fy) * static_cast<float>(S);
  const float cxs = (static_cast<float>(k.cx) + 0.5f) * static_cast<float>(S);
  const float cys = (static_cast<float>(k.cy) + 0.5f) * static_cast<float>(S);
  const float Wc = static_cast<float>(Wb * S), Hc = static_cast<float>(Hb * S);
  const float thr = static_cast<float>(config_.confidence_threshold);
  const auto window_ns = static_cast<std::int64_t>(config_.unstable_window_s * 1e9);
  constexpr float kNear = 0.05f;

  // The voxels to visit: those whose box (grown by 1 cm, far more than any rounding of the per-surfel
  // test below) meets the frustum, i.e. lies on the inner side of none of its planes wholly outside;
  // with `expired` also those out of view whose bound says an unstable surfel may be past its window.
  // A plane g(p_c) = a·p_c + d ≥ 0 in camera coordinates is, in the world, (Rᵀa)·p + (a·t + d); its
  // largest value over a box of centre c and half-edge h is (Rᵀa)·c + a·t + d + h·|Rᵀa|₁.
  const detail::VoxelIndex& vx = *voxels_;
  const Eigen::Matrix3d Rd = T_world_camera.inverse().linear();
  const Eigen::Vector3d td = T_world_camera.inverse().translation();
  struct Plane {
    Eigen::Vector3d n;
    double d, l1;
  };
  std::vector<Plane> planes;
  auto add_plane = [&](const Eigen::Vector3d& a, double d) {
    const Eigen::Vector3d n = Rd.transpose() * a;
    planes.push_back({n, a.dot(td) + d, n.cwiseAbs().sum()});
  };
  add_plane({0, 0, 1}, -kNear);                                           // z > near
  add_plane({fxs, 0, cxs}, 0);                                            // u ≥ 0
  add_plane({-fxs, 0, static_cast<double>(Wc) - cxs}, 0);                 // u < W
  add_plane({0, fys, cys}, 0);                                            // v ≥ 0
  add_plane({0, -fys, static_cast<double>(Hc) - cys}, 0);                 // v < H
  if (std::isfinite(far_m)) add_plane({0, 0, -1}, far_m);                 // z < far
  const double half = 0.5 * detail::VoxelIndex::kVoxelM + 0.01;
  constexpr std::uint32_t kOutOfView = 1u << 31;
  std::vector<std::uint32_t> visit;  // voxel ids, | kOutOfView: visited for expiry only
  std::vector<std::size_t> start{0};  // prefix sums of the visited voxels' sizes
  for (std::uint32_t b = 0; b < static_cast<std::uint32_t>(vx.voxels()); ++b) {
    const std::size_t nb = vx.ids(b).size();
    if (nb == 0) continue;
    const Eigen::Vector3d c = (vx.coords(b).cast<double>() + Eigen::Vector3d::Constant(0.5)) * detail::VoxelIndex::kVoxelM;
    bool in_view = true;
    for (const Plane& pl : planes)
      if (pl.n.dot(c) + pl.d + half * pl.l1 < 0) {
        in_view = false;
        break;
      }
    if (!in_view && !(expired && vx.unstable_bound(b) != detail::VoxelIndex::kNoBound && now_ns - vx.unstable_bound(b) > window_ns))
      continue;
    visit.push_back(in_view ? b : b | kOutOfView);
    start.push_back(start.back() + nb);
  }
  const std::size_t n = start.back();
  std::vector<std::vector<std::uint32_t>> exp(static_cast<std::size_t>(T));
  std::vector<std::int64_t>* bounds = expired ? &voxels_->bounds() : nullptr;  // each voxel visited by one chunk
  const bool shared = T > 1 && n >= 4096;
  constexpr std::size_t kAhead = 8;  // surfel records prefetched this many ahead
  std::vector<std::vector<std::pair<std::size_t, std::uint64_t>>> splat(static_cast<std::size_t>(T));  // per chunk: cell, value
  // Chunks of the visited surfels; a chunk takes the voxels that start in it (whole voxels).
  parallel_chunks(T, n, [&](int ti, std::size_t b, std::size_t e) {
    auto& ex = exp[static_cast<std::size_t>(ti)];
    const std::size_t vb = static_cast<std::size_t>(std::lower_bound(start.begin(), start.end() - 1, b) - start.begin());
    for (std::size_t q = vb; q < visit.size() && start[q] < e; ++q) {
      const std::uint32_t vox = visit[q] & ~kOutOfView;
      const bool in_view = (visit[q] & kOutOfView) == 0;
      std::int64_t bound = detail::VoxelIndex::kNoBound;
      // Two passes over the voxel's surfels, so that the memory latency of their scattered records
      // and of their cells overlaps: the projection (records prefetched a few ahead) lists the cells
      // and prefetches them, then the minimum is taken.
      const std::vector<std::uint32_t>& ids = vx.ids(vox);
      auto& out = splat[static_cast<std::size_t>(ti)];
      out.clear();
      for (std::size_t j = 0; j < ids.size(); ++j) {
        if (j + kAhead < ids.size()) {
          const char* ahead = reinterpret_cast<const char*>(&surfels_[ids[j + kAhead]]);
          __builtin_prefetch(ahead);
          __builtin_prefetch(ahead + sizeof(Surfel) - 1);
        }
        const std::uint32_t i = ids[j];
        const Surfel& s = surfels_[i];
        const bool unstable = s.confidence < thr;
        if (unstable) {
          if (stable_only) continue;
          if (expired) {
            if (now_ns - s.update_time_ns > window_ns) {
              ex.push_back(i);
              continue;
            }
            bound = std::min(bound, s.update_time_ns);
          }
        }
        if (!in_view) continue;
        const Eigen::Vector3f p = R * s.position + t;
        if (!(p.z() > kNear)) continue;
        const float inv = 1.f / p.z();
        const float fu = fxs * p.x() * inv + cxs, fv = fys * p.y() * inv + cys;
        if (!(fu >= 0.f && fu < Wc && fv >= 0.f && fv < Hc)) continue;
        if ((R * s.normal).dot(p) > 0) continue;  // back-facing
        const int cu = static_cast<int>(fu), cv = static_cast<int>(fv);
        const std::size_t cell =
            ((static_cast<std::size_t>(cv / S) * static_cast<std::size_t>(Wb) + static_cast<std::size_t>(cu / S)) * S2) +
            static_cast<std::size_t>(cv % S) * static_cast<std::size_t>(S) + static_cast<std::size_t>(cu % S);
        __builtin_prefetch(&cells[cell], 1);
        out.push_back({cell, (static_cast<std::uint64_t>(std::bit_cast<std::uint32_t>(p.z())) << 32) | i});
      }
      for (const auto& [cell, val] : out) {
        if (shared) {
          std::atomic_ref<std::uint64_t> a(cells[cell]);
          std::uint64_t cur = a.load(std::memory_order_relaxed);
          while (val < cur && !a.compare_exchange_weak(cur, val, std::memory_order_relaxed)) {
          }
        } else if (val < cells[cell]) {
          cells[cell] = val;
        }
      }
      if (bounds) (*bounds)[vox] = bound;
    }
  }, shared ? 4096 : std::numeric_limits<std::size_t>::max());
  if (expired)
    for (const auto& ex : exp) expired->insert(expired->end(), ex.begin(), ex.end());
  return n;
}

Prediction SurfelMap::predict(const capture::Intrinsics& k, const Eigen::Isometry3d& T_world_camera,
                              bool stable_only) const {
  Prediction p;
  p.width = k.width;
  p.height = k.height;
  std::vector<std::uint64_t> cells;
  project(k, 1, T_world_camera, stable_only, cells, nullptr, 0);
  p.index.resize(cells.size());
  for (std::size_t i = 0; i < cells.size(); ++i)
    p.index[i] = cells[i] == kNoCell ? -1 : static_cast<std::int32_t>(cell_id(cells[i]));
  return p;
}

ModelView SurfelMap::render(const capture::Intrinsics& k, const Eigen::Isometry3d& T_world_camera) const {
  ModelView v;
  v.k = k;
  v.T_world_camera = T_world_camera;
  std::vector<std::uint64_t> cells;
  project(k, 1, T_world_camera, false, cells, nullptr, 0);
  v.vertex.assign(cells.size(), Eigen::Vector3f::Zero());
  v.normal.assign(cells.size(), Eigen::Vector3f::Zero());
  for (std::size_t i = 0; i < cells.size(); ++i)
    if (cells[i] != kNoCell) {
      const Surfel& s = surfels_[cell_id(cells[i])];
      v.vertex[i] = s.position, v.normal[i] = s.normal;
    }
  return v;
}

MeasurementMaps SurfelMap::measure(const capture::Frame& frame) const {
  const auto t0 = Clock::now();
  const capture::Intrinsics& fk = frame.intrinsics;
  const std::string where = (frame.origin.empty() ? std::string("frame") : frame.origin) + " (frame " +
                            std::to_string(frame.index) + ")";
  if (fk.width <= 0 || fk.height <= 0 || !(fk.fx > 0) || !(fk.fy > 0) || !std::isfinite(fk.fx) ||
      !std::isfinite(fk.fy) || !std::isfinite(fk.cx) || !std::isfinite(fk.cy))
    throw std::invalid_argument(where + ": intrinsics do not fit (" + std::to_string(fk.width) + "x" +
                                std::to_string(fk.height) + ", fx " + std::to_string(fk.fx) + ", fy " +
                                std::to_string(fk.fy) + ")");
  const std::size_t FP = frame.pixels();
  if (frame.depth_m.size() != FP || frame.rgb.size() != 3 * FP)
    throw std::invalid_argument(where + ": frame buffers do not match the intrinsics (depth " +
                                std::to_string(frame.depth_m.size()) + " values, colour " +
                                std::to_string(frame.rgb.size()) + " bytes for " + std::to_string(fk.width) + "x" +
                                std::to_string(fk.height) + ")");
  const int s = config_.scale;
  if (fk.width / s < 8 || fk.height / s < 8)
    throw std::invalid_argument(where + ": image too small for fusion.scale " + std::to_string(s));
  MeasurementMaps m;
  m.k = scaled(fk, s);
  m.timestamp_ns = frame.timestamp_ns;
  const int W = m.k.width, H = m.k.height, FW = fk.width;
  const std::size_t P = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  m.depth.assign(P, 0.f);
  m.vertex.assign(P, Eigen::Vector3f::Zero());
  m.normal.assign(P, Eigen::Vector3f::Zero());
  m.radius.assign(P, 0.f);
  m.alpha.assign(P, 0.f);
  m.rgb.resize(P);
  const float zmin = static_cast<float>(config_.min_depth_m), zmax = static_cast<float>(config_.max_depth_m);
  const float jump = static_cast<float>(config_.depth_edge_jump_m);
  const int T = config_.threads;
  // Depth (mean of the block's depths within the jump limit of its first valid one) and colour.
  parallel_for(T, static_cast<std::size_t>(H), [&](std::size_t vb, std::size_t ve) {
    for (int v = static_cast<int>(vb); v < static_cast<int>(ve); ++v)
      for (int u = 0; u < W; ++u) {
        float ref = 0, sum = 0;
        int n = 0;
        unsigned rgb[3] = {0, 0, 0};
        for (int dy = 0; dy < s; ++dy)
          for (int dx = 0; dx < s; ++dx) {
            const std::size_t fp = static_cast<std::size_t>(v * s + dy) * static_cast<std::size_t>(FW) +
                                   static_cast<std::size_t>(u * s + dx);
            for (int c = 0; c < 3; ++c) rgb[c] += frame.rgb[3 * fp + static_cast<std::size_t>(c)];
            const float d = frame.depth_m[fp];
            if (!(d >= zmin && d <= zmax)) continue;
            if (n == 0) ref = d;
            if (std::abs(d - ref) > jump * (1.f + ref)) continue;
            sum += d;
            ++n;
          }
        const std::size_t p = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
        m.depth[p] = n > 0 ? sum / static_cast<float>(n) : 0.f;
        const unsigned area = static_cast<unsigned>(s * s);
        for (int c = 0; c < 3; ++c)
          m.rgb[p][static_cast<std::size_t>(c)] = static_cast<std::uint8_t>((rgb[c] + area / 2) / area);
      }
  });
  const float fx = static_cast<float>(m.k.fx), fy = static_cast<float>(m.k.fy);
  const float cx = static_cast<float>(m.k.cx), cy = static_cast<float>(m.k.cy);
  const float max_r = static_cast<float>(config_.max_radius_m);
  const float gamma_norm = 1.f / std::sqrt(cx * cx + cy * cy);
  const int kR = std::max(1, config_.normal_radius_px / s);
  auto depth_at = [&](int u, int v) { return m.depth[static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u)]; };
  auto vertex = [&](int u, int v, float d) {
    return Eigen::Vector3f((static_cast<float>(u) - cx) * d / fx, (static_cast<float>(v) - cy) * d / fy, d);
  };
  parallel_for(T, static_cast<std::size_t>(H), [&](std::size_t vb, std::size_t ve) {
    for (int v = static_cast<int>(vb); v < static_cast<int>(ve); ++v)
      for (int u = kR; u < W - kR; ++u) {
        if (v < kR || v >= H - kR) break;
        const float d = depth_at(u, v);
        if (d == 0) continue;
        const float dl = depth_at(u - kR, v), dr = depth_at(u + kR, v), du = depth_at(u, v - kR), dd = depth_at(u, v + kR);
        const float lim = jump * (1.f + d);
        if (dl == 0 || dr == 0 || du == 0 || dd == 0 || std::abs(dl - d) > lim || std::abs(dr - d) > lim ||
            std::abs(du - d) > lim || std::abs(dd - d) > lim)
          continue;
        const Eigen::Vector3f c = vertex(u, v, d);
        const Eigen::Vector3f dx = vertex(u + kR, v, dr) - vertex(u - kR, v, dl);
        const Eigen::Vector3f dy = vertex(u, v + kR, dd) - vertex(u, v - kR, du);
        Eigen::Vector3f n = dx.cross(dy);
        const float nn = n.norm();
        if (!(nn > 0)) continue;
        n /= nn;
        if (n.dot(c) > 0) n = -n;
        if (std::abs(n.dot(c.normalized())) < 0.1f) continue;  // grazing: unreliable
        const float cos_view = std::abs(n.z());  // ElasticFusion's radius uses the optical-axis angle
        const std::size_t p = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
        m.vertex[p] = c;
        m.normal[p] = n;
        m.radius[p] = std::min(max_r, 1.41421356f * d / fx / std::max(cos_view, 0.26f));
        const float gx = (static_cast<float>(u) - cx) * gamma_norm, gy = (static_cast<float>(v) - cy) * gamma_norm;
        m.alpha[p] = std::exp(-(gx * gx + gy * gy) / (2.f * 0.36f));
      }
  });
  m.measure_ms = ms_since(t0);
  return m;
}

FuseStats SurfelMap::fuse(const capture::Frame& frame, const Eigen::Isometry3d& T_world_camera) {
  return fuse(measure(frame), T_world_camera);
}

FuseStats SurfelMap::fuse(const MeasurementMaps& m, const Eigen::Isometry3d& T_world_camera) {
  FuseStats st;
  st.measure_ms = m.measure_ms;
  const int W = m.k.width, H = m.k.height;
  const std::size_t P = m.pixels();
  if (W <= 0 || H <= 0 || P != static_cast<std::size_t>(W) * static_cast<std::size_t>(H) || m.vertex.size() != P ||
      m.normal.size() != P || m.radius.size() != P || m.alpha.size() != P || m.rgb.size() != P)
    throw std::invalid_argument("SurfelMap::fuse: measurement maps do not match their intrinsics");
  const int S = config_.index_supersample;
  const std::size_t S2 = static_cast<std::size_t>(S) * static_cast<std::size_t>(S);
  const std::int64_t now = m.timestamp_ns;
  const Eigen::Isometry3f T_wc = T_world_camera.cast<float>();
  const Eigen::Matrix3f R_wc = T_wc.linear();
  const int T = config_.threads;
  const std::size_t rows = static_cast<std::size_t>(H);
  auto pix_of = [W](int u, int v) { return static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u); };

  // 2. Index map, the unstable surfels past their window leave on the way; then per block the
  // (at most kBlock) nearest surfels.
  auto t0 = Clock::now();
  std::vector<std::uint32_t> dead_list;
  // Only surfels nearer than `far` enter it: a measurement is no deeper than max_depth_m, and a
  // surfel passes its association gates only within assoc_d·(1 + z²) along and 2·max_radius_m
  // across of one (together 0.23 m at 3.5 m with the defaults); beyond that a margin of kFarMarginM (the
  // tracker pairs model points within 0.1 m, merging needs two surfels within half a radius).
  const double zmax = config_.max_depth_m;
  const double far = zmax + config_.association_distance_m * (1 + zmax * zmax) + 2 * config_.max_radius_m + kFarMarginM;
  st.projected = project(m.k, S, T_world_camera, false, cells_, &dead_list, now, far, true);
  st.removed_unstable = dead_list.size();
  for (const std::uint32_t i : dead_list) dead_[i] = 1;
  std::vector<std::uint64_t>& blocks = block_cells_;
  blocks.resize(P * kBlock);
  std::vector<HotBlock>& hot = block_hot_;
  hot.resize(P);
  block_n_.resize(P);
  std::uint8_t* const nblk = block_n_.data();
  // The gate copies lag kAhead pixels behind the selection, whose surfels are prefetched meanwhile.
  constexpr std::size_t kAhead = 8;
  auto copy_hot = [&](std::size_t p) {
    const std::uint64_t* out = &blocks[p * kBlock];
    for (std::size_t j = 0; j < nblk[p]; ++j) set_lane(hot[p], j, surfels_[cell_id(out[j])]);
  };
  parallel_for(T, P, [&](std::size_t b, std::size_t e) {
    for (std::size_t p = b; p < e; ++p) {
      std::uint64_t* out = &blocks[p * kBlock];
      std::fill(out, out + kBlock, kNoCell);
      std::uint64_t* c = &cells_[p * S2];
      for (std::size_t j = 0; j < S2; ++j) {
        std::uint64_t v = c[j];
        if (v == kNoCell) continue;
        c[j] = kNoCell;  // cleared for the next frame while in cache (no separate pass over the 9.8 MB; lines never written stay clean)
        if (v >= out[kBlock - 1]) continue;
        int q = kBlock - 1;  // insertion, nearest first
        while (q > 0 && out[q - 1] > v) {
          out[q] = out[q - 1];
          --q;
        }
        out[q] = v;
      }
      int n = 0;
      for (; n < kBlock && out[n] != kNoCell; ++n) {
        const char* rec = reinterpret_cast<const char*>(&surfels_[cell_id(out[n])]);
        __builtin_prefetch(rec);
        __builtin_prefetch(rec + offsetof(Surfel, confidence));  // the gate fields' last line
      }
      nblk[p] = static_cast<std::uint8_t>(n);
      if (p >= b + kAhead) copy_hot(p - kAhead);
    }
    for (std::size_t p = e > b + kAhead ? e - kAhead : b; p < e; ++p) copy_hot(p);
  }, 4096);
  st.index_ms = ms_since(t0);

  // 3. Association (read-only, parallel): own block first, then the neighbours' for redundancy.
  t0 = Clock::now();
  const float cos_assoc = static_cast<float>(std::cos(config_.association_normal_deg * kPi / 180.0));
  const float assoc_d = static_cast<float>(config_.association_distance_m);
  match_.assign(P, -2);  // −2 none or redundant, −1 new surfel, ≥ 0 the associated surfel
  // Claims per block entry (a surfel is in at most one entry): local to the pixels, not scattered
  // over the surfels.
  std::vector<std::uint8_t>& claimed = claimed_;
  claimed.assign(P * kBlock, 0);
  entry_.assign(P, -1);
  // The hot loops below read through raw pointers and per-measurement constants (the lambdas'
  // captured vectors were reloaded from memory at every gate: the compiler cannot tell that the
  // claims and matches written do not alias them).
  const std::uint64_t* const blk = blocks.data();
  const HotBlock* const hs = hot.data();
  std::uint8_t* const clm = claimed.data();
  std::int32_t* const match = match_.data();
  std::int32_t* const entry = entry_.data();
  // A measurement as the gates see it: world vertex and normal, the along-normal limit
  // assoc_d·(1 + z²) and its radius.
  struct Probe {
    Eigen::Vector3f vw, nw;
    float along_max, radius;
  };
  auto probe = [&](std::size_t pix) {
    const float z = m.vertex[pix].z();
    return Probe{T_wc * m.vertex[pix], R_wc * m.normal[pix], assoc_d * (1.f + z * z), m.radius[pix]};
  };
  // The lanes of block h whose surfels pass the gates against measurement q (of the first n; n > 0),
  // with each lane's across-distance² in dist.
  auto gate = [cos_assoc](const Probe& q, const HotBlock& h, unsigned n, F4& dist) -> unsigned {
    const F4 nx = load4(h.nx), ny = load4(h.ny), nz = load4(h.nz);
    const F4 facing = nx * q.nw.x() + (ny * q.nw.y() + nz * q.nw.z());
    const F4 dx = q.vw.x() - load4(h.px), dy = q.vw.y() - load4(h.py), dz = q.vw.z() - load4(h.pz);
    const F4 along_signed = dx * nx + (dy * ny + dz * nz);
    const F4 along = reinterpret_cast<F4>(reinterpret_cast<I4>(along_signed) & 0x7fffffff);  // |·|
    const F4 across2 = (dx * dx + (dy * dy + dz * dz)) - along * along;
    const F4 r = load4(h.radius_m), qr = F4{} + q.radius;
    const F4 reach = 2.f * (r < qr ? qr : r);  // std::max(r, q.radius)
    dist = across2;
    return bits4((facing >= cos_assoc) & (along <= q.along_max) & (across2 <= reach * reach)) & first_lanes(n);
  };
  // Pass 1: the surfels of the measurement's own block (a surfel is in one block: no conflicts).
  auto own_row = [&](std::size_t v) {
    // Local copies of the pointers: a byte store (the claims) may alias anything, captured
    // references included, so through the closure they would be reloaded after every store.
    const float* const alpha = m.alpha.data();
    const std::uint8_t* const nblk_ = nblk;
    const HotBlock* const hs_ = hs;
    const std::uint64_t* const blk_ = blk;
    std::uint8_t* const clm_ = clm;
    for (std::size_t pix = v * static_cast<std::size_t>(W); pix < (v + 1) * static_cast<std::size_t>(W); ++pix) {
      if (alpha[pix] == 0) continue;
      std::int32_t best = -3;  // −3: try the neighbours in pass 2
      std::int32_t best_e = -1;
      if (const unsigned n = nblk_[pix]; n > 0) {
        const Probe q = probe(pix);
        float best_dist = std::numeric_limits<float>::infinity(), best_conf = -1;
        F4 dist;
        for (unsigned ok = gate(q, hs_[pix], n, dist); ok != 0; ok &= ok - 1) {
          const int j = std::countr_zero(ok);
          const float d = dist[j], conf = hs_[pix].confidence[j];
          if (d < best_dist || (d == best_dist && conf > best_conf)) {
            const std::size_t e = pix * kBlock + static_cast<std::size_t>(j);
            best = static_cast<std::int32_t>(cell_id(blk_[e])), best_e = static_cast<std::int32_t>(e), best_dist = d, best_conf = conf;
          }
        }
      }
      match[pix] = best;
      entry[pix] = best_e;
      if (best >= 0) clm_[static_cast<std::size_t>(best_e)] = 1;
    }
  };
  // Pass 2: a measurement without one takes the nearest unclaimed surfel of the neighbouring blocks
  // (a claim: each surfel is still updated once); failing that, one within a pixel footprint (r/√2)
  // across that is claimed makes it redundant; else it becomes a new surfel. A row reads and claims
  // the surfels of its own and the two adjacent rows, so bands of rows run in parallel without
  // sharing a surfel when each leaves out its last two rows, done afterwards on this thread in band
  // order: the result does not depend on which thread runs first (it did with racing claims at the
  // band borders, and ICP's trajectory with it). Pass 1 runs on each band just ahead of pass 2
  // (parallel_bands_after): a row's blocks are still in cache when its neighbours need them.
  auto claim_row = [&](int v) {
    const std::uint8_t* const nblk_ = nblk;
    const HotBlock* const hs_ = hs;
    const std::uint64_t* const blk_ = blk;
    std::uint8_t* const clm_ = clm;
    std::int32_t* const match_p = match;
    std::int32_t* const entry_p = entry;
    const int v0 = std::max(v - 1, 0), v1 = std::min(v + 1, H - 1);
    for (int u = 0; u < W; ++u) {
      const std::size_t pix = pix_of(u, v);
      if (match_p[pix] != -3) continue;
      const Probe q = probe(pix);
      const float foot2 = 0.5f * q.radius * q.radius;
      std::int32_t best = -1, best_e = -1;
      float best_dist = std::numeric_limits<float>::infinity();
      bool covered = false;
      const int u0 = std::max(u - 1, 0), u1 = std::min(u + 1, W - 1);
      for (int vv = v0; vv <= v1; ++vv)
        for (int uu = u0; uu <= u1; ++uu) {
          const std::size_t qp = pix_of(uu, vv);
          const unsigned n = nblk_[qp];
          if (n == 0 || qp == pix) continue;
          F4 dist;
          for (unsigned ok = gate(q, hs_[qp], n, dist); ok != 0; ok &= ok - 1) {
            const int j = std::countr_zero(ok);
            const std::size_t e = qp * kBlock + static_cast<std::size_t>(j);
            const float d = dist[j];
            covered = covered || d <= foot2;
            if (d < best_dist && clm_[e] == 0)
              best = static_cast<std::int32_t>(cell_id(blk_[e])), best_e = static_cast<std::int32_t>(e), best_dist = d;
          }
        }
      if (best >= 0) {
        clm_[static_cast<std::size_t>(best_e)] = 1;
        match_p[pix] = best;
        entry_p[pix] = best_e;
        continue;
      }
      match_p[pix] = covered ? -2 : -1;
    }
  };
  parallel_bands_after(T, rows, own_row, [&](int, std::size_t v) { claim_row(static_cast<int>(v)); });
  st.associate_ms = ms_since(t0);

  // 4./5. Update the associated surfels (each claimed by one measurement: no two threads touch the
  // same surfel), then add the unmatched measurements.
  t0 = Clock::now();
  // The feed's and the voxel index's checks of an updated surfel run here, while it is in cache
  // (read-only but for the voxel bound, an atomic minimum); the few that must tell the feed or change
  // voxels are listed and done at the end of the frame on this thread (a merge or a free-space
  // penalty after this may change the surfel again: those list it once more, and the listed ones
  // are checked again there, so what is done is what the surfel is at the end of the frame).
  struct Todo {
    std::vector<std::uint32_t> feed, place;
  };
  std::vector<Todo> todo_update(static_cast<std::size_t>(T));
  std::vector<std::array<std::size_t, 3>> counts(static_cast<std::size_t>(T), {0, 0, 0});
  parallel_chunks(T, rows, [&](int ti, std::size_t vb, std::size_t ve) {
    Todo& td = todo_update[static_cast<std::size_t>(ti)];
    auto& cnt = counts[static_cast<std::size_t>(ti)];
    constexpr std::size_t kFeedAhead = 16;  // surfel and feed records prefetched this many pixels ahead
    const std::size_t pe = ve * static_cast<std::size_t>(W);
    for (std::size_t pix = vb * static_cast<std::size_t>(W); pix < pe; ++pix) {
      if (pix + kFeedAhead < pe && match_[pix + kFeedAhead] >= 0) {
        const auto ahead = static_cast<std::size_t>(match_[pix + kFeedAhead]);
        const char* rec = reinterpret_cast<const char*>(&surfels_[ahead]);
        __builtin_prefetch(rec, 1);
        __builtin_prefetch(rec + sizeof(Surfel) - 1, 1);
        __builtin_prefetch(&reported_[ahead]);
      }
      if (m.alpha[pix] == 0) continue;
      ++cnt[0];
      const std::int32_t id = match_[pix];
      if (id == -2) ++cnt[2];
      if (id < 0) continue;
      Surfel& s = surfels_[static_cast<std::size_t>(id)];
      const Eigen::Vector3f vw = T_wc * m.vertex[pix];
      const Eigen::Vector3f nw = R_wc * m.normal[pix];
      const Eigen::Vector3f col(m.rgb[pix][0], m.rgb[pix][1], m.rgb[pix][2]);
      const float c = s.confidence, a = m.alpha[pix], w = c + a;
      s.position = (c * s.position + a * vw) / w;
      const Eigen::Vector3f n = c * s.normal + a * nw;
      if (n.squaredNorm() > 0) s.normal = n.normalized();
      s.colour = (c * s.colour + a * col) / w;
      s.radius_m = (c * s.radius_m + a * m.radius[pix]) / w;
      s.confidence = w;
      s.update_time_ns = now;
      const auto ent = static_cast<std::size_t>(entry_[pix]);
      set_lane(hot[ent / kBlock], ent % kBlock, s);
      const auto i = static_cast<std::uint32_t>(id);
      if (feed_due(i)) td.feed.push_back(i);
      if (voxels_->must_move(i, s.position))
        td.place.push_back(i);
      else if (!stable(s))
        voxels_->lower_bound_shared(i, now);
      ++cnt[1];
    }
  });
  for (const auto& c : counts) st.measurements += c[0], st.associated += c[1], st.redundant += c[2];
  std::vector<std::uint32_t> touched;  // what changed after the update: new surfels, merged into, penalized
  // New surfels in pixel order (keys too), written in parallel: per row chunk its count, then
  // each chunk fills its own range.
  std::vector<std::size_t> new_at(static_cast<std::size_t>(T) + 1, 0);
  parallel_chunks(T, rows, [&](int ti, std::size_t vb, std::size_t ve) {
    std::size_t n = 0;
    for (std::size_t pix = vb * static_cast<std::size_t>(W); pix < ve * static_cast<std::size_t>(W); ++pix) n += match_[pix] == -1;
    new_at[static_cast<std::size_t>(ti) + 1] = n;
  });
  for (std::size_t i = 0; i < static_cast<std::size_t>(T); ++i) new_at[i + 1] += new_at[i];
  const std::size_t first_new = surfels_.size(), added = new_at.back();
  const std::uint64_t first_key = next_key_;
  next_key_ += added;
  surfels_.resize(first_new + added);
  voxels_->grow(first_new + added);
  reported_.resize(first_new + added);
  dead_.resize(first_new + added, 0);
  touched.resize(added);
  parallel_chunks(T, rows, [&](int ti, std::size_t vb, std::size_t ve) {
    std::size_t k = new_at[static_cast<std::size_t>(ti)];
    for (std::size_t pix = vb * static_cast<std::size_t>(W); pix < ve * static_cast<std::size_t>(W); ++pix) {
      if (match_[pix] != -1) continue;
      const std::size_t i = first_new + k;
      Surfel& s = surfels_[i];
      s.position = T_wc * m.vertex[pix];
      s.normal = R_wc * m.normal[pix];
      s.colour = Eigen::Vector3f(m.rgb[pix][0], m.rgb[pix][1], m.rgb[pix][2]);
      s.confidence = m.alpha[pix];
      s.radius_m = m.radius[pix];
      s.init_time_ns = s.update_time_ns = now;
      s.key = first_key + k;
      match_[pix] = static_cast<std::int32_t>(i);  // from here on: the surfel of this pixel
      touched[k] = static_cast<std::uint32_t>(i);
      ++k;
    }
  });
  st.added = added;
  st.update_ms = ms_since(t0);

  // 6. Cleaning. Merging of redundant neighbours: within a block and with the adjacent blocks.
  t0 = Clock::now();
  const float cos_merge = static_cast<float>(std::cos(config_.merge_normal_deg * kPi / 180.0));
  const float merge_f = static_cast<float>(config_.merge_distance_factor);
  // What one band of rows merged: the dropped surfels, the kept ones (touched), how many.
  struct MergeOut {
    std::vector<std::uint32_t> dead, touched;
    std::size_t merged = 0;
  };
  // The gates on the block entries' copies (in step with the surfels: updates and merges write
  // them back), inline in the loop below; the merge itself (rare) on the surfels, out of line.
  // True when the surfel of entry ea was merged away.
  std::uint8_t* const dead = dead_.data();
  auto merge = [&](std::size_t ea, std::size_t eb, MergeOut& out) __attribute__((noinline)) -> bool {
    const std::uint32_t a = cell_id(blk[ea]), b = cell_id(blk[eb]);
    Surfel& sa = surfels_[a];
    Surfel& sb = surfels_[b];
    Surfel& keep = sa.confidence >= sb.confidence ? sa : sb;
    Surfel& drop = sa.confidence >= sb.confidence ? sb : sa;
    const float w = keep.confidence + drop.confidence;
    keep.position = (keep.confidence * keep.position + drop.confidence * drop.position) / w;
    keep.normal = (keep.confidence * keep.normal + drop.confidence * drop.normal).normalized();
    keep.colour = (keep.confidence * keep.colour + drop.confidence * drop.colour) / w;
    keep.radius_m = std::max(keep.radius_m, drop.radius_m);
    keep.confidence = std::max(keep.confidence, drop.confidence);  // one surface seen twice: no new evidence
    keep.init_time_ns = std::min(keep.init_time_ns, drop.init_time_ns);
    keep.update_time_ns = std::max(keep.update_time_ns, drop.update_time_ns);
    const auto di = static_cast<std::uint32_t>(&drop - surfels_.data());
    dead[di] = 1;
    out.dead.push_back(di);
    out.touched.push_back(static_cast<std::uint32_t>(&keep - surfels_.data()));
    const std::size_t ek = &keep == &sa ? ea : eb;
    set_lane(hot[ek / kBlock], ek % kBlock, keep);
    ++out.merged;
    return &drop == &sa;
  };
  // Entry ea (surfel a) against the entries of block qp from entry k0 on, until it is merged away:
  // the gates on all of them at once, then in entry order the merges of those that pass (the gates
  // again after a merge, which may have changed a's copy).
  auto merge_block = [&](std::size_t ea, std::uint32_t a, std::size_t qp, unsigned k0, MergeOut& out) {
    const unsigned n = nblk[qp];
    if (n <= k0) return false;
    const HotBlock& hb = hs[qp];
    const HotBlock& ha = hs[ea / kBlock];
    const std::size_t ja = ea % kBlock;
    unsigned left = first_lanes(n) & ~first_lanes(k0);
    while (left != 0) {
      const F4 ra = F4{} + ha.radius_m[ja], rb = load4(hb.radius_m);
      const F4 lim = merge_f * (rb < ra ? rb : ra);  // std::min(a's, b's)
      const F4 dx = ha.px[ja] - load4(hb.px), dy = ha.py[ja] - load4(hb.py), dz = ha.pz[ja] - load4(hb.pz);
      const F4 facing = ha.nx[ja] * load4(hb.nx) + (ha.ny[ja] * load4(hb.ny) + ha.nz[ja] * load4(hb.nz));
      const unsigned ok = bits4(((dx * dx + (dy * dy + dz * dz)) <= lim * lim) & (facing >= cos_merge)) & left;
      if (ok == 0) return false;
      const int k2 = std::countr_zero(ok);
      left &= ~first_lanes(static_cast<unsigned>(k2) + 1);
      const std::size_t eb = qp * kBlock + static_cast<std::size_t>(k2);
      const std::uint32_t b = cell_id(blk[eb]);
      if (a == b || dead[b]) continue;
      if (merge(ea, eb, out)) return true;
    }
    return false;
  };
  // A row's blocks merge with their own row's and the next row's: bands of rows run in parallel
  // without sharing a surfel when each leaves out its last row, merged afterwards on this thread.
  auto merge_row = [&](int v, MergeOut& out) {
    constexpr int kAheadPx = 8;  // the next row's blocks (cold since the index stage) prefetched this far ahead
    for (int u = 0; u < W; ++u) {
      const std::size_t pix = pix_of(u, v);
      if (v + 1 < H && u + kAheadPx < W) {
        const std::size_t ahead = pix_of(u + kAheadPx, v + 1);
        __builtin_prefetch(&blk[ahead * kBlock]);
        __builtin_prefetch(&hs[ahead]);
        __builtin_prefetch(reinterpret_cast<const char*>(&hs[ahead]) + 64);
      }
      for (unsigned j = 0; j < nblk[pix]; ++j) {
        const std::size_t ea = pix * kBlock + j;
        const std::uint32_t a = cell_id(blk[ea]);
        if (dead[a]) continue;
        bool gone = merge_block(ea, a, pix, j + 1, out);  // the same block
        // Right, below-left, below, below-right blocks (each pair of blocks once).
        const int nb[4][2] = {{1, 0}, {-1, 1}, {0, 1}, {1, 1}};
        for (int q = 0; q < 4 && !gone; ++q) {
          const int uu = u + nb[q][0], vv = v + nb[q][1];
          if (uu < 0 || uu >= W || vv >= H) continue;
          gone = merge_block(ea, a, pix_of(uu, vv), 0, out);
        }
      }
    }
  };
  std::vector<MergeOut> merge_t(static_cast<std::size_t>(T) + 1);
  parallel_bands(T, rows, 1, [&](int slot, std::size_t v) { merge_row(static_cast<int>(v), merge_t[static_cast<std::size_t>(slot)]); });
  for (const MergeOut& mo : merge_t) {
    dead_list.insert(dead_list.end(), mo.dead.begin(), mo.dead.end());
    touched.insert(touched.end(), mo.touched.begin(), mo.touched.end());
    st.merged += mo.merged;
  }
  // Free-space violations: a surfel of the block well in front of what the camera measures there
  // (each surfel lies in one block, so the rows work in parallel).
  const float margin = static_cast<float>(config_.free_space_margin_m);
  const float penalty = static_cast<float>(config_.free_space_penalty);
  const float conf_thr = static_cast<float>(config_.confidence_threshold);
  std::vector<std::vector<std::uint32_t>> penal_t(static_cast<std::size_t>(T)), dead_t(static_cast<std::size_t>(T));
  parallel_chunks(T, rows, [&](int ti, std::size_t vb, std::size_t ve) {
    for (std::size_t pix = vb * static_cast<std::size_t>(W); pix < ve * static_cast<std::size_t>(W); ++pix) {
      const float d = m.depth[pix];
      if (d == 0) continue;
      const float lim = d - margin * (1.f + d);
      for (int j = 0; j < kBlock; ++j) {
        const std::uint64_t c = blocks[pix * kBlock + static_cast<std::size_t>(j)];
        if (c == kNoCell || cell_z(c) >= lim) break;  // nearest first
        const std::uint32_t id = cell_id(c);
        if (dead_[id]) continue;
        // Unstable ones go at once; stable ones lose confidence (and go once it is used up).
        Surfel& s = surfels_[id];
        const bool was_stable = s.confidence >= conf_thr;
        s.confidence -= std::max(penalty, 0.25f * s.confidence);
        penal_t[static_cast<std::size_t>(ti)].push_back(id);
        if (!was_stable || s.confidence <= 0) {
          dead_[id] = 1;
          dead_t[static_cast<std::size_t>(ti)].push_back(id);
        }
      }
    }
  });
  for (std::size_t ti = 0; ti < penal_t.size(); ++ti) {
    touched.insert(touched.end(), penal_t[ti].begin(), penal_t[ti].end());
    dead_list.insert(dead_list.end(), dead_t[ti].begin(), dead_t[ti].end());
    st.removed_free_space += dead_t[ti].size();
  }
  // The model seen from this pose, for tracking the next frame.
  view_.k = m.k;
  view_.T_world_camera = T_world_camera;
  view_.vertex.resize(P);
  view_.normal.resize(P);
  parallel_for(T, P, [&](std::size_t b, std::size_t e) {
    for (std::size_t pix = b; pix < e; ++pix) {
      const std::int32_t id = match_[pix];
      if (id >= 0 && !dead_[static_cast<std::size_t>(id)]) {
        if (entry_[pix] >= 0) {  // associated: its block entry is up to date
          const auto e = static_cast<std::size_t>(entry_[pix]);
          view_.vertex[pix] = lane_position(hot[e / kBlock], e % kBlock), view_.normal[pix] = lane_normal(hot[e / kBlock], e % kBlock);
        } else {  // new
          view_.vertex[pix] = surfels_[static_cast<std::size_t>(id)].position;
          view_.normal[pix] = surfels_[static_cast<std::size_t>(id)].normal;
        }
        continue;
      }
      view_.vertex[pix] = view_.normal[pix] = Eigen::Vector3f::Zero();
      for (std::size_t j = 0; j < nblk[pix]; ++j)
        if (!dead_[cell_id(blocks[pix * kBlock + j])]) {
          view_.vertex[pix] = lane_position(hot[pix], j), view_.normal[pix] = lane_normal(hot[pix], j);
          break;
        }
    }
  }, 4096);
  // The other touched surfels' feed and voxel checks, read-only on all threads (a surfel may be
  // listed more than once: the checks are idempotent); then what must tell the feed or change voxels
  // (and the new ones) on this thread, the updated surfels' lists first, in list order.
  disorder_ += added;
  std::vector<Todo> todo(static_cast<std::size_t>(T));
  parallel_chunks(T, touched.size(), [&](int ti, std::size_t b, std::size_t e) {
    Todo& td = todo[static_cast<std::size_t>(ti)];
    for (std::size_t k = b; k < e; ++k) {
      const std::uint32_t i = touched[k];
      if (dead_[i]) continue;
      const Surfel& s = surfels_[i];
      if (feed_due(i)) td.feed.push_back(i);
      if (voxels_->must_move(i, s.position))
        td.place.push_back(i);
      else if (!stable(s))
        voxels_->lower_bound_shared(i, s.update_time_ns);
    }
  }, 4096);
  auto apply = [&](const Todo& td) {
    for (const std::uint32_t i : td.feed)
      if (!dead_[i]) feed_check(i);
    for (const std::uint32_t i : td.place) {
      if (dead_[i]) continue;
      const Surfel& s = surfels_[i];
      disorder_ += voxels_->place(i, s.position, !stable(s), s.update_time_ns) && i < first_new;
    }
  };
  for (const Todo& td : todo_update) apply(td);
  for (const Todo& td : todo) apply(td);
  remove_listed(dead_list);
  evict_to_cap(st, now);
  if (static_cast<double>(disorder_) > kCompactFraction * static_cast<double>(surfels_.size())) {
    st.compacted = surfels_.size();
    compact();
  }
  st.clean_ms = ms_since(t0);
  return st;
}

void SurfelMap::evict_to_cap(FuseStats& stats, std::int64_t now_ns) {
  if (surfels_.size() <= config_.max_surfels) return;
  const std::size_t excess = surfels_.size() - config_.max_surfels;
  const float thr = static_cast<float>(config_.confidence_threshold);
  // Eviction order: oldest last update first, then unstable before stable, then lowest confidence.
  auto before = [thr](const Surfel& a, const Surfel& b) {
    if (a.update_time_ns != b.update_time_ns) return a.update_time_ns < b.update_time_ns;
    const bool sa = a.confidence >= thr, sb = b.confidence >= thr;
    if (sa != sb) return !sa;
    return a.confidence < b.confidence;
  };
  std::vector<std::uint32_t> order(surfels_.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<std::uint32_t>(i);
  std::nth_element(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(excess), order.end(),
                   [&](std::uint32_t a, std::uint32_t b) { return before(surfels_[a], surfels_[b]); });
  order.resize(excess);
  for (const std::uint32_t i : order) stats.evicted_current += surfels_[i].update_time_ns == now_ns;
  remove_listed(order);
  stats.evicted += excess;
}

Cloud SurfelMap::to_cloud(bool stable_only) const {
  Cloud c;
  c.reserve(surfels_.size());
  Eigen::Vector3f lo, hi;
  to_cloud(stable_only, c, lo, hi);
  return c;
}

void SurfelMap::to_cloud(bool stable_only, Cloud& out, Eigen::Vector3f& lo, Eigen::Vector3f& hi) const {
  out.clear();
  float l[3] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity(),
                std::numeric_limits<float>::infinity()};
  float h[3] = {-l[0], -l[1], -l[2]};
  const auto q = [](float v) { return static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L)); };
  for (const Surfel& s : surfels_) {
    if (stable_only && !stable(s)) continue;
    Point p;
    p.x = s.position.x(), p.y = s.position.y(), p.z = s.position.z();
    p.r = q(s.colour.x()), p.g = q(s.colour.y()), p.b = q(s.colour.z());
    out.push_back(p);
    l[0] = std::min(l[0], p.x), l[1] = std::min(l[1], p.y), l[2] = std::min(l[2], p.z);
    h[0] = std::max(h[0], p.x), h[1] = std::max(h[1], p.y), h[2] = std::max(h[2], p.z);
  }
  if (out.empty()) {
    lo = hi = Eigen::Vector3f::Zero();
    return;
  }
  lo = Eigen::Vector3f(l[0], l[1], l[2]), hi = Eigen::Vector3f(h[0], h[1], h[2]);
}

std::vector<Disc> SurfelMap::to_discs(bool stable_only) const {
  std::vector<Disc> d;
  d.reserve(surfels_.size());
  for (const Surfel& s : surfels_) {
    if (stable_only && !stable(s)) continue;
    d.push_back(Disc{s.position, s.normal, s.radius_m, feed_rgb(s.colour)});
  }
  return d;
}

void SurfelMap::save(const std::string& path, bool stable_only) const {
  const std::string ext = std::filesystem::path(path).extension().string();
  if (ext == ".ply")
    save_ply(path, to_cloud(stable_only));
  else if (ext == ".pcd")
    save_pcd(path, to_cloud(stable_only));
  else
    throw_input_error(path, "map export: unknown extension '" + ext + "' (use .ply or .pcd)");
}

}  // namespace fovea::server::fusion
