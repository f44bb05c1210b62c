#include "fovea/server/rate/cell_versions.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numbers>
#include <stdexcept>

namespace fovea::rate {

namespace {

constexpr std::int64_t kOffset = 1 << 20;  // cell indices in [-2^20, 2^20): 262 km at 0.25 m
constexpr std::uint64_t kMask = (1u << 21) - 1;

std::uint64_t mix(std::uint64_t x) {  // splitmix64's finalizer
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

std::uint64_t point_hash(const Point& p) {
  std::uint64_t w[2];
  static_assert(sizeof w == sizeof(Point));
  std::memcpy(w, &p, sizeof w);
  w[1] |= 0xff00000000000000ULL;  // alpha is not part of a point's identity (operator==)
  return mix(w[0] * 0x9e3779b97f4a7c15ULL + w[1]);
}

std::int64_t cell_index(float v, double inv) { return static_cast<std::int64_t>(std::floor(v * inv)); }

std::uint64_t pack(std::int64_t i, std::int64_t j, std::int64_t k) {
  auto c = [](std::int64_t v) { return static_cast<std::uint64_t>(std::clamp(v + kOffset, std::int64_t{0}, 2 * kOffset - 1)) & kMask; };
  return c(i) | c(j) << 21 | c(k) << 42;
}

double unpack(std::uint64_t key, int shift) { return static_cast<double>(static_cast<std::int64_t>((key >> shift) & kMask) - kOffset); }

}  // namespace

std::shared_ptr<const CellVersions> CellVersions::next(const CellVersions* prev, std::span<const Point> points,
                                                       std::uint64_t version, double cell_m) {
  if (!(cell_m > 0) || !std::isfinite(cell_m)) throw std::invalid_argument("CellVersions: cell size must be positive");
  if (prev && version <= prev->version_) throw std::invalid_argument("CellVersions: version must grow");
  auto out = std::make_shared<CellVersions>();
  out->cell_m_ = cell_m;
  out->version_ = version;
  const double inv = 1.0 / cell_m;
  auto& cells = out->cells_;
  if (prev && prev->cell_m_ == cell_m) cells.reserve(prev->cells_.size() + 16);
  // Digest of each cell now, summed in a dense grid over the points' cells when it is small (one
  // array add a point), else in the hash map (a lookup a point: several times slower).
  std::int64_t lo[3] = {INT64_MAX, INT64_MAX, INT64_MAX}, hi[3] = {INT64_MIN, INT64_MIN, INT64_MIN};
  auto finite = [](const Point& p) { return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z); };
  for (const Point& p : points) {
    if (!finite(p)) continue;
    const std::int64_t ijk[3] = {cell_index(p.x, inv), cell_index(p.y, inv), cell_index(p.z, inv)};
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], ijk[a]), hi[a] = std::max(hi[a], ijk[a]);
  }
  const bool any = lo[0] <= hi[0];
  const std::int64_t nx = any ? hi[0] - lo[0] + 1 : 0, ny = any ? hi[1] - lo[1] + 1 : 0, nz = any ? hi[2] - lo[2] + 1 : 0;
  constexpr std::int64_t kDenseMax = 1 << 21;  // 32 MB of cells at most
  if (any && nx <= kDenseMax && ny <= kDenseMax && nz <= kDenseMax && nx * ny <= kDenseMax && nx * ny * nz <= kDenseMax) {
    struct Sum {
      std::uint64_t digest = 0;
      std::uint32_t count = 0;
    };
    std::vector<Sum> grid(static_cast<std::size_t>(nx * ny * nz));
    for (const Point& p : points) {
      if (!finite(p)) continue;
      const std::int64_t i = cell_index(p.x, inv) - lo[0], j = cell_index(p.y, inv) - lo[1], k = cell_index(p.z, inv) - lo[2];
      Sum& c = grid[static_cast<std::size_t>((k * ny + j) * nx + i)];
      c.digest += point_hash(p);
      ++c.count;
    }
    for (std::int64_t k = 0; k < nz; ++k)
      for (std::int64_t j = 0; j < ny; ++j)
        for (std::int64_t i = 0; i < nx; ++i) {
          const Sum& c = grid[static_cast<std::size_t>((k * ny + j) * nx + i)];
          if (c.count) cells[pack(i + lo[0], j + lo[1], k + lo[2])] = Cell{c.digest, c.count, 0};
        }
  } else {
    for (const Point& p : points) {
      if (!finite(p)) continue;
      Cell& c = cells[pack(cell_index(p.x, inv), cell_index(p.y, inv), cell_index(p.z, inv))];
      c.digest += point_hash(p);
      ++c.count;
    }
  }
  const bool same_grid = prev && prev->cell_m_ == cell_m;
  for (auto& [key, c] : cells) {
    c.version = version;
    if (!same_grid) continue;
    const auto it = prev->cells_.find(key);
    if (it != prev->cells_.end() && it->second.digest == c.digest && it->second.count == c.count) c.version = it->second.version;
  }
  if (same_grid) {
    // A cell that emptied changed now; one that was empty already keeps its version.
    for (const auto& [key, c] : prev->cells_)
      if (!cells.count(key)) cells[key] = Cell{0, 0, c.count == 0 ? c.version : version};
  }
  out->by_version_.reserve(cells.size());
  for (const auto& [key, c] : cells) out->by_version_.emplace_back(c.version, key);
  std::sort(out->by_version_.begin(), out->by_version_.end(), std::greater<>());
  return out;
}

std::size_t CellVersions::changed_cells() const {
  std::size_t n = 0;
  while (n < by_version_.size() && by_version_[n].first == version_) ++n;
  return n;
}

bool CellVersions::changed_within(std::uint64_t since, const GazeRay& ray, double inner_deg, double outer_deg) const {
  const double dn = ray.direction.norm();
  if (!(dn > 0)) return !by_version_.empty() && by_version_.front().first > since;
  const Eigen::Vector3d dir = ray.direction / dn;
  const double radius = 0.5 * std::sqrt(3.0) * cell_m_;
  constexpr double kRadToDeg = 180.0 / std::numbers::pi;
  for (const auto& [v, key] : by_version_) {
    if (v <= since) break;
    const Eigen::Vector3d center((unpack(key, 0) + 0.5) * cell_m_, (unpack(key, 21) + 0.5) * cell_m_,
                                 (unpack(key, 42) + 0.5) * cell_m_);
    const Eigen::Vector3d to = center - ray.eye;
    const double dist = to.norm();
    if (dist <= radius) return true;  // the eye is in the cell: it spans every angle
    const double theta = std::atan2(to.cross(dir).norm(), to.dot(dir)) * kRadToDeg;
    const double alpha = std::asin(radius / dist) * kRadToDeg;
    if (theta + alpha >= inner_deg && theta - alpha <= outer_deg) return true;
  }
  return false;
}

}  // namespace fovea::rate
