// Renderer of the synthetic scenes (see synthetic.hpp). Primary visibility by scan conversion
// (synthetic_raster.hpp) for pinhole intrinsics, else by Embree: boxes are quad meshes (6 quads
// each), spheres Embree sphere points; moving primitives live in their own geometries whose buffers
// are rewritten and recommitted before each frame. Primary rays have the camera-frame direction
// (x, y, 1), so the hit distance t is the depth z directly.
//
// Rendering is two passes over row bands shared by `threads` workers: (1) visibility and shading;
// (2) depth noise and colour (noise, sRGB), which needs the exact depth of the 4-neighbours (edge
// dropouts). Every random number is a hash of (seed, frame, pixel, purpose), so results do not depend
// on the thread count.
#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <numbers>
#include <thread>

#include "fovea/server/capture/synthetic.hpp"
#include "synthetic_noise.hpp"
#include "synthetic_raster.hpp"
#include "synthetic_textures.hpp"

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define FOVEA_RENDER_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FOVEA_RENDER_CLONES
#endif

namespace fovea::server::capture::synth {

namespace {

constexpr double kPi = std::numbers::pi;

thread_local std::string embree_error;
void on_embree_error(void*, RTCError, const char* str) { embree_error = str ? str : "unknown"; }

void check(RTCDevice d, const char* what) {
  if (rtcGetDeviceError(d) != RTC_ERROR_NONE)
    throw std::runtime_error(std::string("Embree ") + what + " failed: " + embree_error);
}

/// Persistent workers running one job at a time over [0, n) in chunks.
class Pool {
 public:
  explicit Pool(int threads) {
    for (int i = 1; i < threads; ++i) workers_.emplace_back([this] { loop(); });
  }
  ~Pool() {
    {
      std::lock_guard<std::mutex> lk(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : workers_) t.join();
  }
  /// Runs f(begin, end) over [0, n) in chunks of `chunk`; returns when all are done.
  void run(int n, int chunk, const std::function<void(int, int)>& f) {
    if (workers_.empty()) {
      f(0, n);
      return;
    }
    {
      std::lock_guard<std::mutex> lk(mu_);
      job_ = &f;
      n_ = n;
      chunk_ = chunk;
      next_.store(0);
      active_ = static_cast<int>(workers_.size());
      ++generation_;
    }
    cv_.notify_all();
    work();
    std::unique_lock<std::mutex> lk(mu_);
    done_cv_.wait(lk, [this] { return active_ == 0; });
    job_ = nullptr;
  }

 private:
  void work() {
    for (;;) {
      const int b = next_.fetch_add(chunk_);
      if (b >= n_) break;
      (*job_)(b, std::min(n_, b + chunk_));
    }
  }
  void loop() {
    std::uint64_t seen = 0;
    for (;;) {
      {
        std::unique_lock<std::mutex> lk(mu_);
        cv_.wait(lk, [&] { return stop_ || generation_ != seen; });
        if (stop_) return;
        seen = generation_;
      }
      work();
      {
        std::lock_guard<std::mutex> lk(mu_);
        if (--active_ == 0) done_cv_.notify_all();
      }
    }
  }
  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable cv_, done_cv_;
  const std::function<void(int, int)>* job_ = nullptr;
  int n_ = 0, chunk_ = 1, active_ = 0;
  std::atomic<int> next_{0};
  std::uint64_t generation_ = 0;
  bool stop_ = false;
};

/// The 8 corners and 6 quads of a box.
void box_quads(const Box& b, float* vtx /*8×3 floats, stride 4*/, unsigned* idx /*6×4*/, unsigned base) {
  const Eigen::Matrix3d R = Eigen::AngleAxisd(b.yaw_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
  for (int i = 0; i < 8; ++i) {
    const Eigen::Vector3d local((i & 1 ? 1 : -1) * b.half_extent_m.x(), (i & 2 ? 1 : -1) * b.half_extent_m.y(),
                                (i & 4 ? 1 : -1) * b.half_extent_m.z());
    const Eigen::Vector3d p = b.center_m + R * local;
    vtx[4 * i] = static_cast<float>(p.x());
    vtx[4 * i + 1] = static_cast<float>(p.y());
    vtx[4 * i + 2] = static_cast<float>(p.z());
    vtx[4 * i + 3] = 0.f;
  }
  // Corner i has x, y, z from bits 0, 1, 2; each face is a cycle of its four corners.
  static const unsigned faces[6][4] = {{0, 2, 6, 4}, {1, 5, 7, 3}, {0, 4, 5, 1},
                                       {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 6, 7, 5}};
  if (!idx) return;
  for (int f = 0; f < 6; ++f)
    for (int k = 0; k < 4; ++k) idx[4 * f + k] = base + faces[f][k];
}

/// acos on [0, 1] with |error| <= 2e-8 rad (Abramowitz & Stegun 4.4.46), cheaper than libm's.
inline float fast_acos01(float x) {
  x = std::clamp(x, 0.f, 1.f);
  const float p =
      1.5707963050f +
      x * (-0.2145988016f +
           x * (0.0889789874f +
                x * (-0.0501743046f +
                     x * (0.0308918810f + x * (-0.0170881256f + x * (0.0066700901f - 0.0012624911f * x))))));
  return std::sqrt(1.f - x) * p;
}

struct GeometrySet {
  bool is_boxes = true;
  std::vector<int> prim;  ///< Embree primID → index into the snapshot's boxes/spheres
  RTCGeometry geom = nullptr;
};

}  // namespace

struct SyntheticSource::Impl {
  SyntheticOptions opt;
  Scene scene;                               ///< at t = 0 (the model)
  Scene snapshot;                            ///< at the current frame's time
  std::vector<Eigen::Vector2d> box_cos_sin;  ///< cos, sin of each box's yaw
  RTCDevice device = nullptr;
  RTCScene rtc = nullptr;
  std::vector<GeometrySet> geoms;  ///< indexed by geomID
  std::unique_ptr<SceneRaster> raster;  ///< set: scan conversion instead of Embree
  std::vector<float> inv_z;             ///< raster: z-buffer (1/z, 0 = nothing)
  std::vector<std::int32_t> prim_id;    ///< raster: nearest primitive per pixel, −1 = nothing
  std::vector<Eigen::Vector3f> rays_C;
  std::vector<float> ray_inv_norm;  ///< 1/|rays_C[i]|
  Eigen::Vector3f light = Eigen::Vector3f::Zero();
  std::vector<Eigen::Vector3f> lin_colour;  ///< pass 1 output before noise (linear, lit)
  RenderAux aux;
  std::uint64_t cursor = 0;
  std::unique_ptr<Pool> pool;
  std::uint8_t srgb_lut[4096];
  std::vector<float> depth_of_disparity;  ///< b·f/d for d = 0 … (d = 0: 0), the depths of quantized disparities

  ~Impl() {
    if (rtc) rtcReleaseScene(rtc);
    for (auto& g : geoms)
      if (g.geom) rtcReleaseGeometry(g.geom);
    if (device) rtcReleaseDevice(device);
  }

  void add_boxes(const std::vector<int>& which) {
    if (which.empty()) return;
    GeometrySet gs;
    gs.is_boxes = true;
    gs.geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_QUAD);
    check(device, "rtcNewGeometry");
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(gs.geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                          4 * sizeof(float), 8 * which.size()));
    auto* ix = static_cast<unsigned*>(rtcSetNewGeometryBuffer(gs.geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT4,
                                                              4 * sizeof(unsigned), 6 * which.size()));
    check(device, "rtcSetNewGeometryBuffer");
    for (std::size_t i = 0; i < which.size(); ++i) {
      box_quads(scene.boxes[static_cast<std::size_t>(which[i])], v + 32 * i, ix + 24 * i, static_cast<unsigned>(8 * i));
      for (int k = 0; k < 6; ++k) gs.prim.push_back(which[i]);
    }
    rtcCommitGeometry(gs.geom);
    attach(std::move(gs));
  }

  void add_spheres(const std::vector<int>& which) {
    if (which.empty()) return;
    GeometrySet gs;
    gs.is_boxes = false;
    gs.geom = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_SPHERE_POINT);
    check(device, "rtcNewGeometry(sphere)");
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(gs.geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4,
                                                          4 * sizeof(float), which.size()));
    check(device, "rtcSetNewGeometryBuffer(sphere)");
    for (std::size_t i = 0; i < which.size(); ++i) {
      const Sphere& s = scene.spheres[static_cast<std::size_t>(which[i])];
      v[4 * i] = static_cast<float>(s.center_m.x());
      v[4 * i + 1] = static_cast<float>(s.center_m.y());
      v[4 * i + 2] = static_cast<float>(s.center_m.z());
      v[4 * i + 3] = static_cast<float>(s.radius_m);
      gs.prim.push_back(which[i]);
    }
    rtcCommitGeometry(gs.geom);
    attach(std::move(gs));
  }

  void attach(GeometrySet gs) {
    const unsigned id = rtcAttachGeometry(rtc, gs.geom);
    check(device, "rtcAttachGeometry");
    if (geoms.size() <= id) geoms.resize(id + 1);
    geoms[id] = std::move(gs);
  }

  void build() {
    snapshot = scene;
    light = scene.light_m.cast<float>();
    for (const Box& b : scene.boxes) box_cos_sin.emplace_back(std::cos(b.yaw_rad), std::sin(b.yaw_rad));
    if (opt.renderer == Renderer::kRaster && SceneRaster::is_pinhole(opt.intrinsics)) {
      raster = std::make_unique<SceneRaster>(opt.intrinsics);
      const std::size_t px = static_cast<std::size_t>(opt.intrinsics.width) * opt.intrinsics.height;
      inv_z.resize(px);
      prim_id.resize(px);
      return;
    }
    device = rtcNewDevice("threads=1");
    if (!device) throw std::runtime_error("Embree rtcNewDevice failed");
    rtcSetDeviceErrorFunction(device, on_embree_error, nullptr);
    if (rtcGetDeviceProperty(device, RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED)) {
      packet_width = 16;
    } else if (rtcGetDeviceProperty(device, RTC_DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED)) {
      packet_width = 8;
    }
    rtc = rtcNewScene(device);
    check(device, "rtcNewScene");
    // A static room is built once: spend the build time on a better tree. A dynamic one is rebuilt
    // per frame (its few thousand primitives take well under a millisecond).
    rtcSetSceneBuildQuality(rtc, scene.dynamic() ? RTC_BUILD_QUALITY_MEDIUM : RTC_BUILD_QUALITY_HIGH);
    std::vector<int> static_boxes, static_spheres;
    std::vector<std::vector<int>> moving_boxes(scene.motions.size()), moving_spheres(scene.motions.size());
    for (std::size_t i = 0; i < scene.boxes.size(); ++i) {
      const int m = scene.boxes[i].motion;
      (m < 0 ? static_boxes : moving_boxes[static_cast<std::size_t>(m)]).push_back(static_cast<int>(i));
    }
    for (std::size_t i = 0; i < scene.spheres.size(); ++i) {
      const int m = scene.spheres[i].motion;
      (m < 0 ? static_spheres : moving_spheres[static_cast<std::size_t>(m)]).push_back(static_cast<int>(i));
    }
    add_boxes(static_boxes);
    add_spheres(static_spheres);
    for (std::size_t m = 0; m < scene.motions.size(); ++m) {
      add_boxes(moving_boxes[m]);
      add_spheres(moving_spheres[m]);
    }
    rtcCommitScene(rtc);
    check(device, "rtcCommitScene");
  }

  /// Moves the dynamic primitives to time t and recommits.
  void update(double t) {
    if (!scene.dynamic()) return;
    snapshot = scene.at(t);
    if (raster) return;
    for (auto& gs : geoms) {
      if (!gs.geom || gs.prim.empty()) continue;
      const bool moving = gs.is_boxes ? snapshot.boxes[static_cast<std::size_t>(gs.prim[0])].motion >= 0
                                      : snapshot.spheres[static_cast<std::size_t>(gs.prim[0])].motion >= 0;
      if (!moving) continue;
      auto* v = static_cast<float*>(rtcGetGeometryBufferData(gs.geom, RTC_BUFFER_TYPE_VERTEX, 0));
      if (gs.is_boxes) {
        for (std::size_t i = 0; i < gs.prim.size() / 6; ++i)
          box_quads(snapshot.boxes[static_cast<std::size_t>(gs.prim[6 * i])], v + 32 * i, nullptr, 0);
      } else {
        for (std::size_t i = 0; i < gs.prim.size(); ++i) {
          const Sphere& s = snapshot.spheres[static_cast<std::size_t>(gs.prim[i])];
          v[4 * i] = static_cast<float>(s.center_m.x());
          v[4 * i + 1] = static_cast<float>(s.center_m.y());
          v[4 * i + 2] = static_cast<float>(s.center_m.z());
          v[4 * i + 3] = static_cast<float>(s.radius_m);
        }
      }
      rtcUpdateGeometryBuffer(gs.geom, RTC_BUFFER_TYPE_VERTEX, 0);
      rtcCommitGeometry(gs.geom);
    }
    rtcCommitScene(rtc);
    check(device, "rtcCommitScene(update)");
  }

  std::int64_t stamp(std::uint64_t i) const {
    const auto ns = static_cast<std::int64_t>(std::llround(static_cast<double>(i) * 1e9 / opt.rate_hz));
    return (ns + 500) / 1000 * 1000;
  }

  void render(std::uint64_t index, Frame& out);
  int packet_width = 1;  ///< 16 or 8 when the device traces such packets natively, else single rays
  void shade_pixel(std::size_t i, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float z,
                   const Eigen::Vector3f& ng, unsigned geom_id, unsigned prim_id);
  void miss(std::size_t i);
  void shade(std::size_t i, const Eigen::Vector3f& p, const Eigen::Vector3f& n, float c, float z, const Material& m,
             float tu, float tv);
  void resolve_rows(int v0, int v1, const Eigen::Isometry3d& T);
  void shade_rows(int v0, int v1, const Eigen::Isometry3d& T);
  template <int N, typename RayHitN, typename Intersect>
  void trace_packets(int v0, int v1, const Eigen::Matrix3f& R, const Eigen::Vector3f& o, RTCIntersectContext& ctx,
                     Intersect&& intersect);
  void noise_rows(int v0, int v1, std::uint64_t frame_key, Frame& out);
};

inline void SyntheticSource::Impl::miss(std::size_t i) {
  float* nw = &aux.normal_world[3 * i];
  aux.exact_depth_m[i] = 0.f;
  aux.incidence_rad[i] = 0.f;
  nw[0] = nw[1] = nw[2] = 0.f;
  lin_colour[i].setZero();
}

/// Pixel i sees world point p of a surface with unit normal n (facing the camera) at depth z, with
/// c = cos(incidence), material m at texture coordinates (tu, tv): the by-products and the lit colour.
[[gnu::always_inline]] inline void SyntheticSource::Impl::shade(std::size_t i, const Eigen::Vector3f& p,
                                                               const Eigen::Vector3f& n, float c, float z,
                                                               const Material& m, float tu, float tv) {
  float* nw = &aux.normal_world[3 * i];
  aux.exact_depth_m[i] = z;
  aux.incidence_rad[i] = fast_acos01(c);
  nw[0] = n.x(), nw[1] = n.y(), nw[2] = n.z();
  const Eigen::Vector3f a = tex::albedo_uv(m, tu, tv);
  const Eigen::Vector3f l = light - p;  // Lambert with a 1/(1 + 0.06 d²) fall-off
  const float dist2 = l.squaredNorm();
  const float diffuse = std::max(0.f, n.dot(l)) * 1.1f / (std::sqrt(dist2) * (1.f + 0.06f * dist2));
  // A dim headlight keeps surfaces facing away from the lamp readable.
  const float head = 0.12f * c;
  lin_colour[i] = a * (0.28f + diffuse + head + m.emission);
}

void SyntheticSource::Impl::shade_pixel(std::size_t i, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float z,
                                        const Eigen::Vector3f& ng, unsigned geom_id, unsigned prim_id) {
  if (geom_id == RTC_INVALID_GEOMETRY_ID) {
    miss(i);
    return;
  }
  Eigen::Vector3f n = ng.normalized();
  float c = n.dot(d) / d.norm();
  if (c > 0) {
    n = -n;
  } else {
    c = -c;
  }
  const Eigen::Vector3f p = o + z * d;
  const GeometrySet& gs = geoms[geom_id];
  const int prim = gs.prim[prim_id];
  Eigen::Vector3f pl, nl;
  int mat_index;
  if (gs.is_boxes) {
    const Box& b = snapshot.boxes[static_cast<std::size_t>(prim)];
    const auto cy = static_cast<float>(box_cos_sin[static_cast<std::size_t>(prim)].x()),
               sy = static_cast<float>(box_cos_sin[static_cast<std::size_t>(prim)].y());
    const Eigen::Vector3f q = p - b.center_m.cast<float>();
    // Ry(−yaw)·q
    pl = {cy * q.x() - sy * q.z(), q.y(), sy * q.x() + cy * q.z()};
    nl = {cy * n.x() - sy * n.z(), n.y(), sy * n.x() + cy * n.z()};
    mat_index = b.material;
  } else {
    const Sphere& s = snapshot.spheres[static_cast<std::size_t>(prim)];
    pl = p - s.center_m.cast<float>();
    nl = n;
    mat_index = s.material;
  }
  float tu, tv;
  tex::tex_uv(tex::dominant_axis(std::abs(nl.x()), std::abs(nl.y()), std::abs(nl.z())), pl.x(), pl.y(), pl.z(), tu, tv);
  shade(i, p, n, c, z, snapshot.materials[static_cast<std::size_t>(mat_index)], tu, tv);
}

FOVEA_RENDER_CLONES
void SyntheticSource::Impl::resolve_rows(int v0, int v1, const Eigen::Isometry3d& T) {
  const int W = opt.intrinsics.width;
  const Eigen::Matrix3f R = T.linear().cast<float>();
  const Eigen::Vector3f o = T.translation().cast<float>();
  const std::vector<RasterPrim>& prims = raster->prims();
  for (std::size_t i = static_cast<std::size_t>(v0) * W, end = static_cast<std::size_t>(v1) * W; i < end; ++i) {
    const std::int32_t id = prim_id[i];
    const Eigen::Vector3f& r = rays_C[i];
    if (id < 0) {
      miss(i);
      continue;
    }
    const RasterPrim& q = prims[static_cast<std::size_t>(id)];
    const float nr = q.n_cam.dot(r);
    const float z = q.sphere ? SceneRaster::depth(q, r) : nr < 0 ? q.plane_d / nr : 0.f;
    if (!(z > 0)) {
      miss(i);
      continue;
    }
    const Eigen::Vector3f d = R * r, p = o + z * d;
    Eigen::Vector3f n, pl;
    int axis;
    if (!q.sphere) {
      n = q.n_world;
      pl = q.q0_local + z * (q.M_local * r);
      axis = q.tex_axis;
    } else {
      pl = p - q.c_world;
      n = pl.normalized();
      axis = tex::dominant_axis(std::abs(n.x()), std::abs(n.y()), std::abs(n.z()));
    }
    float c = n.dot(d) * ray_inv_norm[i];  // |d| = |r|
    if (c > 0) {
      n = -n;
    } else {
      c = -c;
    }
    float tu, tv;
    tex::tex_uv(axis, pl.x(), pl.y(), pl.z(), tu, tv);
    shade(i, p, n, c, z, snapshot.materials[static_cast<std::size_t>(q.material)], tu, tv);
  }
}

void SyntheticSource::Impl::shade_rows(int v0, int v1, const Eigen::Isometry3d& T) {
  const int W = opt.intrinsics.width;
  const Eigen::Matrix3f R = T.linear().cast<float>();
  const Eigen::Vector3f o = T.translation().cast<float>();
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  if (packet_width == 1) {
    for (int v = v0; v < v1; ++v) {
      for (int u = 0; u < W; ++u) {
        const std::size_t i = static_cast<std::size_t>(v) * W + u;
        const Eigen::Vector3f d = R * rays_C[i];
        RTCRayHit rh;
        rh.ray.org_x = o.x(), rh.ray.org_y = o.y(), rh.ray.org_z = o.z();
        rh.ray.dir_x = d.x(), rh.ray.dir_y = d.y(), rh.ray.dir_z = d.z();
        rh.ray.tnear = 1e-3f;
        rh.ray.tfar = 1e30f;
        rh.ray.time = 0.f;
        rh.ray.mask = 0xffffffffu;
        rh.ray.id = 0;
        rh.ray.flags = 0;
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
        rtcIntersect1(rtc, &ctx, &rh);
        shade_pixel(i, o, d, rh.ray.tfar, {rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z}, rh.hit.geomID, rh.hit.primID);
      }
    }
    return;
  }
  if (packet_width == 16)
    trace_packets<16, RTCRayHit16>(
        v0, v1, R, o, ctx,
        [this](const int* valid, RTCIntersectContext* c, RTCRayHit16* rh) { rtcIntersect16(valid, rtc, c, rh); });
  else
    trace_packets<8, RTCRayHit8>(v0, v1, R, o, ctx, [this](const int* valid, RTCIntersectContext* c, RTCRayHit8* rh) {
      rtcIntersect8(valid, rtc, c, rh);
    });
}

template <int N, typename RayHitN, typename Intersect>
void SyntheticSource::Impl::trace_packets(int v0, int v1, const Eigen::Matrix3f& R, const Eigen::Vector3f& o,
                                          RTCIntersectContext& ctx, Intersect&& intersect) {
  // Coherent primary rays in 4×(N/4) pixel packets.
  ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  constexpr int kRows = N / 4;
  const int W = opt.intrinsics.width, H = opt.intrinsics.height;
  for (int v = v0; v < v1; v += kRows) {
    for (int u = 0; u < W; u += 4) {
      alignas(64) int valid[N];
      alignas(64) RayHitN rh;
      std::size_t idx[N];
      Eigen::Vector3f dirs[N];
      for (int k = 0; k < N; ++k) {
        const int uu = u + (k & 3), vv = v + (k >> 2);
        valid[k] = (uu < W && vv < v1 && vv < H) ? -1 : 0;
        const std::size_t i = valid[k] ? static_cast<std::size_t>(vv) * W + uu : 0;
        idx[k] = i;
        dirs[k] = R * rays_C[i];
        rh.ray.org_x[k] = o.x(), rh.ray.org_y[k] = o.y(), rh.ray.org_z[k] = o.z();
        rh.ray.dir_x[k] = dirs[k].x(), rh.ray.dir_y[k] = dirs[k].y(), rh.ray.dir_z[k] = dirs[k].z();
        rh.ray.tnear[k] = 1e-3f;
        rh.ray.tfar[k] = 1e30f;
        rh.ray.time[k] = 0.f;
        rh.ray.mask[k] = 0xffffffffu;
        rh.ray.id[k] = static_cast<unsigned>(k);
        rh.ray.flags[k] = 0;
        rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
      }
      intersect(valid, &ctx, &rh);
      for (int k = 0; k < N; ++k)
        if (valid[k])
          shade_pixel(idx[k], o, dirs[k], rh.ray.tfar[k], {rh.hit.Ng_x[k], rh.hit.Ng_y[k], rh.hit.Ng_z[k]},
                      rh.hit.geomID[k], rh.hit.primID[k]);
    }
  }
}

FOVEA_RENDER_CLONES
void SyntheticSource::Impl::noise_rows(int v0, int v1, std::uint64_t frame_key, Frame& out) {
  const int W = opt.intrinsics.width, H = opt.intrinsics.height;
  const NoiseModel& nm = opt.noise;
  const float* ez = aux.exact_depth_m.data();
  const float* theta_px = aux.incidence_rad.data();
  const Eigen::Vector3f* lin = lin_colour.data();
  std::uint8_t* rgb = out.rgb.data();
  float* depth = out.depth_m.data();
  const float* z_of_d = depth_of_disparity.data();
  const auto d_max = static_cast<double>(depth_of_disparity.size() - 1);
  const double bfs = nm.baseline_m * nm.disparity_focal_px * nm.subpixel;  // b·f in 1/subpixel units
  const double theta_start = nm.grazing_start_deg * kPi / 180.0, theta_full = nm.grazing_full_deg * kPi / 180.0;
  const float colour_sigma = nm.enabled ? static_cast<float>(nm.colour_sigma) : 0.f;
  // The row's draws (noise_row), in one buffer: 5 floats and a double per pixel.
  std::vector<float> draws(5 * static_cast<std::size_t>(W), 0.f);
  std::vector<double> disparity(static_cast<std::size_t>(W), 0.0);
  const NoiseRow row_draws{{draws.data(), draws.data() + W, draws.data() + 2 * W},
                           draws.data() + 3 * W,
                           draws.data() + 4 * W,
                           disparity.data()};
  for (int v = v0; v < v1; ++v) {
    const std::size_t row = static_cast<std::size_t>(v) * W;
    if (nm.enabled) noise_row(nm, frame_key, row, W, ez + row, theta_px + row, row_draws);
    for (int u = 0; u < W; ++u) {
      const std::size_t i = row + u;
      // Colour: sRGB through the table, with per-channel noise.
      const Eigen::Vector3f& c = lin[i];
      for (int k = 0; k < 3; ++k) {
        const float x = std::clamp(c[k], 0.f, 1.f);
        const float s = srgb_lut[static_cast<int>(x * 4095.f + 0.5f)] + colour_sigma * row_draws.colour[k][u];
        rgb[3 * i + k] = static_cast<std::uint8_t>(std::clamp(s + 0.5f, 0.f, 255.f));
      }
      const float z = ez[i];
      if (!nm.enabled || z <= 0.f) {
        depth[i] = z;
        continue;
      }
      if (z < nm.min_depth_m || z > nm.max_depth_m) {
        depth[i] = 0.f;
        continue;
      }
      const double theta = theta_px[i];
      if (theta > theta_start) {
        const double p = std::min(1.0, (theta - theta_start) / std::max(1e-9, theta_full - theta_start));
        if (row_draws.u_grazing[u] < p) {
          depth[i] = 0.f;
          continue;
        }
      }
      const double jump = nm.edge_jump_m + nm.edge_jump_rel * z;
      bool edge = false;
      if (u > 0 && std::abs(ez[i - 1] - z) > jump) edge = true;
      if (u + 1 < W && std::abs(ez[i + 1] - z) > jump) edge = true;
      if (v > 0 && std::abs(ez[i - W] - z) > jump) edge = true;
      if (v + 1 < H && std::abs(ez[i + W] - z) > jump) edge = true;
      if (edge && row_draws.u_edge[u] < nm.edge_dropout) {
        depth[i] = 0.f;
        continue;
      }
      // The quantized disparity back to depth, through the table of b·f/d over the depth range.
      const double dq = disparity[static_cast<std::size_t>(u)];
      depth[i] = dq <= 0 ? 0.f : dq <= d_max ? z_of_d[static_cast<std::size_t>(dq)] : static_cast<float>(bfs / dq);
    }
  }
}

void SyntheticSource::Impl::render(std::uint64_t index, Frame& out) {
  const std::int64_t ts = stamp(index);
  const double t = static_cast<double>(ts) * 1e-9;
  update(t);
  const Eigen::Isometry3d T = scene.trajectory.T_world_camera(t);
  out.index = index;
  out.timestamp_ns = ts;
  out.intrinsics = opt.intrinsics;
  out.resize_buffers();
  out.T_world_camera = T;
  out.origin = "synthetic:" + opt.scene + " frame " + std::to_string(index);
  const int H = opt.intrinsics.height;
  const std::uint64_t key = mix64(mix64(opt.seed) ^ (index * 0xA24BAED4963EE407ULL));
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  if (raster) {
    raster->setup(snapshot, T);
    pool->run(H, 8, [&](int a, int b) {
      raster->raster_rows(a, b, inv_z.data(), prim_id.data());
      resolve_rows(a, b, T);
    });
  } else {
    pool->run(H, 8, [&](int a, int b) { shade_rows(a, b, T); });
  }
  const auto t1 = clock::now();
  pool->run(H, 8, [&](int a, int b) { noise_rows(a, b, key, out); });
  aux.trace_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
  aux.noise_ms = std::chrono::duration<double, std::milli>(clock::now() - t1).count();
}

SyntheticSource::SyntheticSource(const SyntheticOptions& options, const std::string& where)
    : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.opt = options;
  validate_intrinsics(options.intrinsics, where + ".intrinsics");
  if (!(options.rate_hz > 0) || !std::isfinite(options.rate_hz)) throw_input_error(where + ".rate_hz", "must be > 0");
  if (options.threads < 1 || options.threads > 64) throw_input_error(where + ".synthetic.threads", "must be in 1..64");
  if (!(options.trajectory_period_s > 0)) throw_input_error(where + ".synthetic.trajectory_period_s", "must be > 0");
  s.scene = make_scene(options.scene, options.seed, where + ".synthetic.scene");
  s.scene.trajectory.period_s = options.trajectory_period_s;
  const Intrinsics& k = options.intrinsics;
  const std::size_t px = static_cast<std::size_t>(k.width) * k.height;
  s.rays_C.resize(px);
  for (int v = 0; v < k.height; ++v)
    for (int u = 0; u < k.width; ++u) s.rays_C[static_cast<std::size_t>(v) * k.width + u] = k.ray(u, v).cast<float>();
  s.ray_inv_norm.resize(px);
  for (std::size_t i = 0; i < px; ++i) s.ray_inv_norm[i] = 1.f / s.rays_C[i].norm();
  s.lin_colour.resize(px);
  s.aux.exact_depth_m.resize(px);
  s.aux.incidence_rad.resize(px);
  s.aux.normal_world.resize(3 * px);
  for (int i = 0; i < 4096; ++i) {
    const double x = i / 4095.0;
    const double srgb = x <= 0.0031308 ? 12.92 * x : 1.055 * std::pow(x, 1 / 2.4) - 0.055;
    s.srgb_lut[i] = static_cast<std::uint8_t>(std::clamp(srgb * 255.0 + 0.5, 0.0, 255.0));
  }
  {
    const NoiseModel& nm = options.noise;
    const double bfs = nm.baseline_m * nm.disparity_focal_px * nm.subpixel;
    const double d_max = std::clamp(std::ceil(2.0 * bfs / std::max(nm.min_depth_m, 1e-3)), 1.0, 1e6);
    s.depth_of_disparity.resize(static_cast<std::size_t>(d_max) + 1);
    s.depth_of_disparity[0] = 0.f;
    for (std::size_t d = 1; d < s.depth_of_disparity.size(); ++d)
      s.depth_of_disparity[d] = static_cast<float>(bfs / static_cast<double>(d));
  }
  s.build();
  s.pool = std::make_unique<Pool>(options.threads);
}

SyntheticSource::~SyntheticSource() = default;

bool SyntheticSource::read(Frame& out) {
  if (impl_->opt.frames > 0 && impl_->cursor >= impl_->opt.frames) return false;
  impl_->render(impl_->cursor++, out);
  return true;
}

std::uint64_t SyntheticSource::skip(std::uint64_t n) {
  const std::uint64_t left = impl_->opt.frames > 0 ? impl_->opt.frames - std::min(impl_->opt.frames, impl_->cursor) : n;
  const std::uint64_t k = std::min(n, left);
  impl_->cursor += k;  // frames are rendered from their index alone: nothing to do for the ones passed over
  return k;
}

void SyntheticSource::rewind() { impl_->cursor = 0; }

void SyntheticSource::render(std::uint64_t index, Frame& out) { impl_->render(index, out); }

SourceInfo SyntheticSource::info() const {
  SourceInfo i;
  i.type = "synthetic";
  i.description = impl_->opt.scene + " (seed " + std::to_string(impl_->opt.seed) +
                  (impl_->opt.noise.enabled ? ", noise on)" : ", noise off)");
  i.intrinsics = impl_->opt.intrinsics;
  i.rate_hz = impl_->opt.rate_hz;
  i.has_ground_truth = true;
  if (impl_->opt.frames > 0) i.frame_count = impl_->opt.frames;
  return i;
}

const Scene& SyntheticSource::scene() const { return impl_->scene; }
const SyntheticOptions& SyntheticSource::options() const { return impl_->opt; }
const RenderAux& SyntheticSource::last_aux() const { return impl_->aux; }
std::int64_t SyntheticSource::timestamp_ns(std::uint64_t index) const { return impl_->stamp(index); }

}  // namespace fovea::server::capture::synth
