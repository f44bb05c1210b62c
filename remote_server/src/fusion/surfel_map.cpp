// ElasticFusion-style surfel fusion on the CPU (see surfel_map.hpp for the algorithm).
#include "fovea/server/fusion/surfel_map.hpp"

#include <spdlog/spdlog.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <thread>

#include "fovea/common/cloud_io.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/yaml_config.hpp"

namespace fovea::server::fusion {
namespace {

constexpr double kPi = 3.14159265358979323846;

/// Runs fn(begin, end) over [0, n) split into `threads` contiguous chunks (the caller's thread
/// takes the first chunk).
template <typename Fn>
void parallel_for(int threads, std::size_t n, Fn&& fn) {
  if (threads <= 1 || n < 1024) {
    fn(std::size_t{0}, n);
    return;
  }
  std::vector<std::thread> workers;
  const std::size_t t = static_cast<std::size_t>(threads);
  const std::size_t chunk = (n + t - 1) / t;
  for (std::size_t i = 1; i < t; ++i) {
    const std::size_t b = std::min(n, i * chunk), e = std::min(n, (i + 1) * chunk);
    if (b < e) workers.emplace_back([&fn, b, e] { fn(b, e); });
  }
  fn(std::size_t{0}, std::min(n, chunk));
  for (auto& w : workers) w.join();
}

struct Measurement {
  Eigen::Vector3f v_w;  ///< vertex, W
  Eigen::Vector3f n_w;  ///< normal, W (facing the camera)
  float z = 0;          ///< depth, metres (0 = none)
  float radius = 0;
  float alpha = 0;      ///< measurement confidence
};

}  // namespace

FusionConfig parse_fusion_config(const YAML::Node& node, const std::string& where) {
  FusionConfig c;
  YamlSection s(node, where, "fusion.");
  std::uint64_t max_surfels = c.max_surfels;
  s.get("max_surfels", max_surfels);
  if (max_surfels < 1 || max_surfels > 100'000'000) s.fail("max_surfels", "must be in 1..100000000");
  c.max_surfels = static_cast<std::size_t>(max_surfels);
  s.get("threads", c.threads);
  if (c.threads < 1 || c.threads > 64) s.fail("threads", "must be in 1..64");
  s.get("min_depth_m", c.min_depth_m);
  s.get("max_depth_m", c.max_depth_m);
  if (!(c.min_depth_m >= 0 && c.max_depth_m > c.min_depth_m)) s.fail("max_depth_m", "need 0 <= min_depth_m < max_depth_m");
  auto positive = [&](const char* key, double& v) {
    s.get(key, v);
    if (!(v > 0 && std::isfinite(v))) s.fail(key, "must be a finite number > 0");
  };
  positive("association_distance_m", c.association_distance_m);
  positive("association_normal_deg", c.association_normal_deg);
  positive("max_radius_m", c.max_radius_m);
  positive("confidence_threshold", c.confidence_threshold);
  positive("unstable_window_s", c.unstable_window_s);
  positive("merge_distance_factor", c.merge_distance_factor);
  positive("merge_normal_deg", c.merge_normal_deg);
  positive("free_space_margin_m", c.free_space_margin_m);
  positive("free_space_penalty", c.free_space_penalty);
  positive("depth_edge_jump_m", c.depth_edge_jump_m);
  s.get("normal_radius_px", c.normal_radius_px);
  if (c.normal_radius_px < 1 || c.normal_radius_px > 8) s.fail("normal_radius_px", "must be in 1..8");
  if (c.association_normal_deg >= 90) s.fail("association_normal_deg", "must be < 90");
  s.get("track", c.track);
  if (c.track != "gt" && c.track != "icp") s.fail("track", "must be gt or icp");
  // Obsolete: the gaze ray caster follows every fused frame (LiveRaycaster). Still accepted so that
  // existing configuration files load; a wrong type is still an error.
  if (s.raw("raycaster_rate_hz")) {
    double ignored = 0;
    s.get("raycaster_rate_hz", ignored);
    spdlog::warn("{}: key 'fusion.raycaster_rate_hz' is obsolete and ignored (the gaze ray caster follows every fused frame)",
                 where);
  }
  s.get("on_loss", c.on_loss);
  if (c.on_loss != "relocalize" && c.on_loss != "reset") s.fail("on_loss", "must be relocalize or reset");
  if (c.merge_normal_deg >= 90) s.fail("merge_normal_deg", "must be < 90");
  s.finish();
  return c;
}

FusionConfig load_fusion_config(const std::string& path) {
  const YAML::Node root = load_yaml_file(path);
  return parse_fusion_config(root["fusion"], path);
}

SurfelMap::SurfelMap(FusionConfig config) : config_(config) {
  if (config_.threads < 1) throw std::invalid_argument("SurfelMap: threads must be >= 1");
  if (config_.max_surfels < 1) throw std::invalid_argument("SurfelMap: max_surfels must be >= 1");
  feed_cos_normal_ = static_cast<float>(std::cos(kFeedNormalDeg * kPi / 180.0));
}

void SurfelMap::add_surfel(const Surfel& s) {
  surfels_.push_back(s);
  surfels_.back().key = next_key_++;
  reported_.emplace_back();
}

void SurfelMap::feed_check(std::size_t i) {
  const Surfel& s = surfels_[i];
  Reported& r = reported_[i];
  if (!stable(s)) {
    feed_leave(i);
    return;
  }
  if (r.in_set) {
    const float lim = kFeedMoveFraction * std::min(s.radius_m, r.disc.radius_m);
    const bool changed = (s.position - r.disc.center).squaredNorm() > lim * lim ||
                         s.normal.dot(r.disc.normal) < feed_cos_normal_ ||
                         std::abs(s.radius_m - r.disc.radius_m) > kFeedRadiusFraction * r.disc.radius_m;
    if (!changed) return;
  }
  r.in_set = true;
  r.disc = Disc{s.position, s.normal, s.radius_m};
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

void SurfelMap::compact(const std::vector<std::uint8_t>& dead) {
  std::size_t out = 0;
  for (std::size_t i = 0; i < surfels_.size(); ++i) {
    if (dead[i]) {
      feed_leave(i);
      if (reported_[i].slot >= 0) pending_[static_cast<std::size_t>(reported_[i].slot)].index = -1;
      continue;
    }
    if (out != i) {
      surfels_[out] = surfels_[i];
      feed_moved(i, out);
    }
    ++out;
  }
  surfels_.resize(out);
  reported_.resize(out);
}

void SurfelMap::clear() { compact(std::vector<std::uint8_t>(surfels_.size(), 1)); }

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

void SurfelMap::project(const capture::Intrinsics& k, const Eigen::Isometry3d& T_world_camera, bool stable_only,
                        std::vector<std::int32_t>& index, std::vector<float>& zbuf) const {
  const int W = k.width, H = k.height;
  const std::size_t P = static_cast<std::size_t>(W) * static_cast<std::size_t>(H);
  const Eigen::Isometry3f T_cw = T_world_camera.inverse().cast<float>();
  const Eigen::Matrix3f R = T_cw.linear();
  const Eigen::Vector3f t = T_cw.translation();
  const float fx = static_cast<float>(k.fx), fy = static_cast<float>(k.fy);
  const float cx = static_cast<float>(k.cx), cy = static_cast<float>(k.cy);
  // One z-buffer per thread over a share of the surfels, then a per-pixel merge.
  const std::size_t n = surfels_.size();
  const int T = n < 4096 ? 1 : config_.threads;
  std::vector<std::vector<std::int32_t>> idx(static_cast<std::size_t>(T));
  std::vector<std::vector<float>> zb(static_cast<std::size_t>(T));
  const std::size_t chunk = (n + static_cast<std::size_t>(T) - 1) / static_cast<std::size_t>(T);
  auto work = [&](int ti) {
    auto& ix = idx[static_cast<std::size_t>(ti)];
    auto& z = zb[static_cast<std::size_t>(ti)];
    ix.assign(P, -1);
    z.assign(P, std::numeric_limits<float>::infinity());
    const std::size_t b = std::min(n, static_cast<std::size_t>(ti) * chunk), e = std::min(n, b + chunk);
    for (std::size_t i = b; i < e; ++i) {
      const Surfel& s = surfels_[i];
      if (stable_only && s.confidence < config_.confidence_threshold) continue;
      const Eigen::Vector3f p = R * s.position + t;
      if (p.z() <= 0.05f) continue;
      if ((R * s.normal).dot(p) > 0) continue;  // back-facing
      const float inv = 1.f / p.z();
      const int u = static_cast<int>(std::lround(fx * p.x() * inv + cx));
      const int v = static_cast<int>(std::lround(fy * p.y() * inv + cy));
      if (u < 0 || v < 0 || u >= W || v >= H) continue;
      const std::size_t pix = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
      if (p.z() < z[pix]) {
        z[pix] = p.z();
        ix[pix] = static_cast<std::int32_t>(i);
      }
    }
  };
  {
    std::vector<std::thread> workers;
    for (int ti = 1; ti < T; ++ti) workers.emplace_back(work, ti);
    work(0);
    for (auto& w : workers) w.join();
  }
  index = std::move(idx[0]);
  zbuf = std::move(zb[0]);
  parallel_for(T, P, [&](std::size_t b, std::size_t e) {
    for (std::size_t pix = b; pix < e; ++pix)
      for (int ti = 1; ti < T; ++ti)
        if (zb[static_cast<std::size_t>(ti)][pix] < zbuf[pix]) {
          zbuf[pix] = zb[static_cast<std::size_t>(ti)][pix];
          index[pix] = idx[static_cast<std::size_t>(ti)][pix];
        }
  });
}

Prediction SurfelMap::predict(const capture::Intrinsics& k, const Eigen::Isometry3d& T_world_camera,
                              bool stable_only) const {
  Prediction p;
  p.width = k.width;
  p.height = k.height;
  std::vector<float> z;
  project(k, T_world_camera, stable_only, p.index, z);
  return p;
}

FuseStats SurfelMap::fuse(const capture::Frame& frame, const Eigen::Isometry3d& T_world_camera) {
  using Clock = std::chrono::steady_clock;
  auto ms_since = [](Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); };
  FuseStats st;
  const capture::Intrinsics& k = frame.intrinsics;
  const int W = k.width, H = k.height;
  const std::size_t P = frame.pixels();
  if (W <= 0 || H <= 0 || frame.depth_m.size() != P || frame.rgb.size() != 3 * P)
    throw std::invalid_argument("SurfelMap::fuse: frame buffers do not match the intrinsics");
  const std::int64_t now = frame.timestamp_ns;
  const Eigen::Isometry3f T_wc = T_world_camera.cast<float>();
  const Eigen::Matrix3f R_wc = T_wc.linear();
  const float fx = static_cast<float>(k.fx), fy = static_cast<float>(k.fy);
  const float cx = static_cast<float>(k.cx), cy = static_cast<float>(k.cy);
  const float zmin = static_cast<float>(config_.min_depth_m), zmax = static_cast<float>(config_.max_depth_m);
  const float jump = static_cast<float>(config_.depth_edge_jump_m);
  const float max_r = static_cast<float>(config_.max_radius_m);
  const float gamma_norm = 1.f / std::sqrt(cx * cx + cy * cy);
  const int T = config_.threads;
  const int kR = config_.normal_radius_px;

  // 1. Measurements.
  auto t0 = Clock::now();
  std::vector<Measurement> meas(P);
  auto depth_at = [&](int u, int v) -> float {
    const float d = frame.depth_m[static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u)];
    return (d >= zmin && d <= zmax && std::isfinite(d)) ? d : 0.f;
  };
  auto vertex = [&](int u, int v, float d) {
    return Eigen::Vector3f((static_cast<float>(u) - cx) * d / fx, (static_cast<float>(v) - cy) * d / fy, d);
  };
  parallel_for(T, static_cast<std::size_t>(H), [&](std::size_t vb, std::size_t ve) {
    for (int v = static_cast<int>(vb); v < static_cast<int>(ve); ++v)
      for (int u = 0; u < W; ++u) {
        Measurement& m = meas[static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u)];
        if (u < kR || v < kR || u >= W - kR || v >= H - kR) continue;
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
        m.z = d;
        m.v_w = T_wc * c;
        m.n_w = R_wc * n;
        m.radius = std::min(max_r, 1.41421356f * d / fx / std::max(cos_view, 0.26f));
        const float gx = (static_cast<float>(u) - cx) * gamma_norm, gy = (static_cast<float>(v) - cy) * gamma_norm;
        m.alpha = std::exp(-(gx * gx + gy * gy) / (2.f * 0.36f));
      }
  });
  st.measure_ms = ms_since(t0);

  // 2. Index map of all surfels in the current view.
  t0 = Clock::now();
  std::vector<std::int32_t> index;
  std::vector<float> zbuf;
  project(k, T_world_camera, false, index, zbuf);
  st.index_ms = ms_since(t0);

  // 3. Association (read-only, parallel).
  t0 = Clock::now();
  const float cos_assoc = static_cast<float>(std::cos(config_.association_normal_deg * kPi / 180.0));
  const float assoc_d = static_cast<float>(config_.association_distance_m);
  const float conf_thr = static_cast<float>(config_.confidence_threshold);
  std::vector<std::int32_t> match(P, -1);
  parallel_for(T, static_cast<std::size_t>(H), [&](std::size_t vb, std::size_t ve) {
    for (int v = static_cast<int>(vb); v < static_cast<int>(ve); ++v)
      for (int u = 0; u < W; ++u) {
        const std::size_t pix = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
        const Measurement& m = meas[pix];
        if (m.z == 0) continue;
        std::int32_t best = -1;
        float best_conf = -1, best_dist = std::numeric_limits<float>::infinity();
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du) {
            const int uu = u + du, vv = v + dv;
            if (uu < 0 || vv < 0 || uu >= W || vv >= H) continue;
            const std::int32_t id = index[static_cast<std::size_t>(vv) * static_cast<std::size_t>(W) + static_cast<std::size_t>(uu)];
            if (id < 0) continue;
            const Surfel& s = surfels_[static_cast<std::size_t>(id)];
            const Eigen::Vector3f d = m.v_w - s.position;
            const float along = std::abs(d.dot(s.normal));
            if (along > assoc_d * (1.f + m.z * m.z)) continue;
            const float across2 = d.squaredNorm() - along * along;
            const float reach = 2.f * std::max(s.radius_m, m.radius);
            if (across2 > reach * reach) continue;
            if (s.normal.dot(m.n_w) < cos_assoc) continue;
            const float conf = s.confidence;
            const float dist = across2;
            if (dist < best_dist || (dist == best_dist && conf > best_conf)) {
              best = id, best_conf = conf, best_dist = dist;
            }
          }
        match[pix] = best;
      }
  });
  st.associate_ms = ms_since(t0);

  // 4./5. Update the matched surfels (once each) and add the unmatched measurements.
  t0 = Clock::now();
  std::vector<std::uint8_t> updated(surfels_.size(), 0);
  std::vector<std::uint32_t> touched;  // for the change feed (duplicates are harmless)
  const std::size_t before = surfels_.size();
  for (std::size_t pix = 0; pix < P; ++pix) {
    const Measurement& m = meas[pix];
    if (m.z == 0) continue;
    ++st.measurements;
    const std::uint8_t* rgb = &frame.rgb[3 * pix];
    const Eigen::Vector3f col(rgb[0], rgb[1], rgb[2]);
    const std::int32_t id = match[pix];
    if (id >= 0) {
      Surfel& s = surfels_[static_cast<std::size_t>(id)];
      if (updated[static_cast<std::size_t>(id)]) {
        ++st.redundant;
        continue;
      }
      updated[static_cast<std::size_t>(id)] = 1;
      const float c = s.confidence, a = m.alpha, w = c + a;
      s.position = (c * s.position + a * m.v_w) / w;
      Eigen::Vector3f n = c * s.normal + a * m.n_w;
      if (n.squaredNorm() > 0) s.normal = n.normalized();
      s.colour = (c * s.colour + a * col) / w;
      s.radius_m = (c * s.radius_m + a * m.radius) / w;
      s.confidence = w;
      s.update_time_ns = now;
      touched.push_back(static_cast<std::uint32_t>(id));
      ++st.associated;
      continue;
    }
    Surfel s;
    s.position = m.v_w;
    s.normal = m.n_w;
    s.colour = col;
    s.confidence = m.alpha;
    s.radius_m = m.radius;
    s.init_time_ns = s.update_time_ns = now;
    touched.push_back(static_cast<std::uint32_t>(surfels_.size()));
    add_surfel(s);
    ++st.added;
  }
  st.update_ms = ms_since(t0);

  // 6. Cleaning.
  t0 = Clock::now();
  std::vector<std::uint8_t> dead(surfels_.size(), 0);
  // Merging of redundant neighbours in the index map (surfels from before this frame).
  const float cos_merge = static_cast<float>(std::cos(config_.merge_normal_deg * kPi / 180.0));
  const float merge_f = static_cast<float>(config_.merge_distance_factor);
  for (int v = 0; v + 1 < H; ++v)
    for (int u = 0; u + 1 < W; ++u) {
      const std::size_t pix = static_cast<std::size_t>(v) * static_cast<std::size_t>(W) + static_cast<std::size_t>(u);
      const std::int32_t a = index[pix];
      if (a < 0 || dead[static_cast<std::size_t>(a)]) continue;
      for (const std::size_t q : {pix + 1, pix + static_cast<std::size_t>(W)}) {
        const std::int32_t b = index[q];
        if (b < 0 || b == a || dead[static_cast<std::size_t>(b)]) continue;
        Surfel& sa = surfels_[static_cast<std::size_t>(a)];
        Surfel& sb = surfels_[static_cast<std::size_t>(b)];
        const float lim = merge_f * std::min(sa.radius_m, sb.radius_m);
        if ((sa.position - sb.position).squaredNorm() > lim * lim) continue;
        if (sa.normal.dot(sb.normal) < cos_merge) continue;
        Surfel& keep = sa.confidence >= sb.confidence ? sa : sb;
        Surfel& drop = sa.confidence >= sb.confidence ? sb : sa;
        const float w = keep.confidence + drop.confidence;
        keep.position = (keep.confidence * keep.position + drop.confidence * drop.position) / w;
        keep.normal = (keep.confidence * keep.normal + drop.confidence * drop.normal).normalized();
        keep.colour = (keep.confidence * keep.colour + drop.confidence * drop.colour) / w;
        keep.radius_m = std::max(keep.radius_m, drop.radius_m);
        keep.confidence = w;
        keep.init_time_ns = std::min(keep.init_time_ns, drop.init_time_ns);
        keep.update_time_ns = std::max(keep.update_time_ns, drop.update_time_ns);
        dead[static_cast<std::size_t>(&drop - surfels_.data())] = 1;
        touched.push_back(static_cast<std::uint32_t>(&keep - surfels_.data()));
        ++st.merged;
        if (&drop == &sa) break;
      }
    }
  // Free-space violations: a surfel of the view well in front of what the camera measures there.
  const float margin = static_cast<float>(config_.free_space_margin_m);
  const float penalty = static_cast<float>(config_.free_space_penalty);
  for (std::size_t pix = 0; pix < P; ++pix) {
    const std::int32_t id = index[pix];
    if (id < 0 || dead[static_cast<std::size_t>(id)]) continue;
    const float d = frame.depth_m[pix];
    if (!(d >= zmin && d <= zmax)) continue;
    if (zbuf[pix] < d - margin * (1.f + d)) {
      // Unstable ones go at once; stable ones lose confidence (and go once it is used up).
      Surfel& s = surfels_[static_cast<std::size_t>(id)];
      const bool was_stable = s.confidence >= conf_thr;
      s.confidence -= penalty;
      touched.push_back(static_cast<std::uint32_t>(id));
      if (!was_stable || s.confidence <= 0) {
        dead[static_cast<std::size_t>(id)] = 1;
        ++st.removed_free_space;
      }
    }
  }
  // Unstable and not updated within the time window.
  const auto window_ns = static_cast<std::int64_t>(config_.unstable_window_s * 1e9);
  for (std::size_t i = 0; i < before; ++i) {
    const Surfel& s = surfels_[i];
    if (!dead[i] && s.confidence < conf_thr && now - s.update_time_ns > window_ns) {
      dead[i] = 1;
      ++st.removed_unstable;
    }
  }
  for (const std::uint32_t i : touched)
    if (!dead[i]) feed_check(i);
  compact(dead);
  evict_to_cap(st);
  st.clean_ms = ms_since(t0);
  return st;
}

void SurfelMap::evict_to_cap(FuseStats& stats) {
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
  std::vector<std::uint8_t> dead(surfels_.size(), 0);
  for (std::size_t i = 0; i < excess; ++i) dead[order[i]] = 1;
  compact(dead);
  stats.evicted += excess;
}

Cloud SurfelMap::to_cloud(bool stable_only) const {
  Cloud c;
  c.reserve(surfels_.size());
  for (const Surfel& s : surfels_) {
    if (stable_only && !stable(s)) continue;
    Point p;
    p.x = s.position.x(), p.y = s.position.y(), p.z = s.position.z();
    auto q = [](float v) { return static_cast<std::uint8_t>(std::clamp(std::lround(v), 0L, 255L)); };
    p.r = q(s.colour.x()), p.g = q(s.colour.y()), p.b = q(s.colour.z());
    c.push_back(p);
  }
  return c;
}

std::vector<Disc> SurfelMap::to_discs(bool stable_only) const {
  std::vector<Disc> d;
  d.reserve(surfels_.size());
  for (const Surfel& s : surfels_) {
    if (stable_only && !stable(s)) continue;
    d.push_back(Disc{s.position, s.normal, s.radius_m});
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
