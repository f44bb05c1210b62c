// Scan conversion of the synthetic scenes (see synthetic_raster.hpp).
#include "synthetic_raster.hpp"

#include <algorithm>
#include <cmath>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define FOVEA_RASTER_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FOVEA_RASTER_CLONES
#endif

namespace fovea::server::capture::synth {

namespace {

constexpr double kNear = 1e-3;  // as the ray caster's tnear: nothing nearer than 1 mm is seen

/// One row of a plane's 1/z into the z-buffer: the nearest primitive wins (ties: the earlier one).
FOVEA_RASTER_CLONES
void fill_span(float* zb, std::int32_t* id, int lo, int hi, float a, float base, std::int32_t prim) {
  for (int u = lo; u <= hi; ++u) {
    const float z = a * static_cast<float>(u) + base;
    const bool nearer = z > zb[u];
    zb[u] = nearer ? z : zb[u];
    id[u] = nearer ? prim : id[u];
  }
}

int clamp_floor(double x, int lo, int hi) {
  if (!(x > lo)) return lo;
  if (!(x < hi)) return hi;
  return static_cast<int>(std::floor(x));
}
int clamp_ceil(double x, int lo, int hi) {
  if (!(x > lo)) return lo;
  if (!(x < hi)) return hi;
  return static_cast<int>(std::ceil(x));
}

}  // namespace

void SceneRaster::setup(const Scene& s, const Eigen::Isometry3d& T) {
  prims_.clear();
  polys_.clear();
  discs_.clear();
  const Eigen::Matrix3d R = T.linear(), Rt = R.transpose();
  const Eigen::Vector3d o = T.translation();
  for (const Box& b : s.boxes) {
    const Eigen::Matrix3d Rb = Eigen::AngleAxisd(b.yaw_rad, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const Eigen::Vector3d q0 = Rb.transpose() * (o - b.center_m);  // the eye in the box's frame
    const Eigen::Matrix3f M = (Rb.transpose() * R).cast<float>();
    for (int a = 0; a < 3; ++a) {
      for (int sgn = -1; sgn <= 1; sgn += 2) {
        // Camera-facing faces only: the eye is outside every box.
        if (sgn * q0[a] <= b.half_extent_m[a]) continue;
        const int a1 = (a + 1) % 3, a2 = (a + 2) % 3;
        static const int cyc[4][2] = {{-1, -1}, {1, -1}, {1, 1}, {-1, 1}};
        Eigen::Vector3d corners[4];
        for (int k = 0; k < 4; ++k) {
          Eigen::Vector3d l;
          l[a] = sgn * b.half_extent_m[a];
          l[a1] = cyc[k][0] * b.half_extent_m[a1];
          l[a2] = cyc[k][1] * b.half_extent_m[a2];
          corners[k] = Rt * (b.center_m + Rb * l - o);
        }
        RasterPrim p;
        p.material = b.material;
        p.tex_axis = a;
        const Eigen::Vector3d nw = sgn * Rb.col(a), nc = Rt * nw;
        p.n_world = nw.cast<float>();
        p.n_cam = nc.cast<float>();
        p.plane_d = static_cast<float>(nc.dot(corners[0]));
        p.q0_local = q0.cast<float>();
        p.M_local = M;
        add_face(corners, p);
      }
    }
  }
  for (const Sphere& sp : s.spheres) {
    RasterPrim p;
    p.sphere = true;
    p.material = sp.material;
    p.c_cam = Rt * (sp.center_m - o);
    p.c_world = sp.center_m.cast<float>();
    p.radius = sp.radius_m;
    add_sphere(p);
  }
}

void SceneRaster::add_face(const Eigen::Vector3d (&in)[4], RasterPrim prim) {
  // Clip the quad to z ≥ kNear (Sutherland–Hodgman: at most 5 corners remain).
  Eigen::Vector3d P[8];
  int n = 0;
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector3d &A = in[k], &B = in[(k + 1) % 4];
    const bool a_in = A.z() >= kNear, b_in = B.z() >= kNear;
    if (a_in) P[n++] = A;
    if (a_in != b_in) P[n++] = A + (B - A) * ((kNear - A.z()) / (B.z() - A.z()));
  }
  if (n < 3) return;
  const int W = k_.width, H = k_.height;
  double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (int k = 0; k < n; ++k) {
    const double u = k_.fx * P[k].x() / P[k].z() + k_.cx, v = k_.fy * P[k].y() / P[k].z() + k_.cy;
    umin = std::min(umin, u), umax = std::max(umax, u), vmin = std::min(vmin, v), vmax = std::max(vmax, v);
    centroid += P[k];
  }
  centroid /= n;
  Poly poly;
  poly.u_lo = clamp_floor(umin - 1, 0, W - 1), poly.u_hi = clamp_ceil(umax + 1, 0, W - 1);
  poly.v_lo = clamp_floor(vmin - 1, 0, H - 1), poly.v_hi = clamp_ceil(vmax + 1, 0, H - 1);
  if (umax < -1 || umin > W || vmax < -1 || vmin > H) return;
  // Edge planes through the eye, oriented so that the polygon's inside is positive; on the pixel
  // ray r = ((u − cx)/fx, (v − cy)/fy, 1) each is affine in (u, v).
  poly.n_edges = 0;
  for (int k = 0; k < n; ++k) {
    Eigen::Vector3d N = P[k].cross(P[(k + 1) % n]);
    if (N.dot(centroid) < 0) N = -N;
    const double a = N.x() / k_.fx, b = N.y() / k_.fy, c = N.z() - a * k_.cx - b * k_.cy;
    const double scale = std::max(std::abs(a), std::abs(b));
    if (!(scale > 1e-300)) {
      if (c < 0) return;  // the polygon is edge-on: nothing to draw
      continue;
    }
    poly.ea[poly.n_edges] = a / scale, poly.eb[poly.n_edges] = b / scale, poly.ec[poly.n_edges] = c / scale;
    ++poly.n_edges;
  }
  const double d = prim.plane_d, nx = prim.n_cam.x(), ny = prim.n_cam.y(), nz = prim.n_cam.z();
  poly.iza = static_cast<float>(nx / (k_.fx * d));
  poly.izb = ny / (k_.fy * d);
  poly.izc = (nz - nx * k_.cx / k_.fx - ny * k_.cy / k_.fy) / d;
  poly.prim = static_cast<int>(prims_.size());
  prims_.push_back(prim);
  polys_.push_back(poly);
}

void SceneRaster::add_sphere(RasterPrim prim) {
  const Eigen::Vector3d& c = prim.c_cam;
  const double r = prim.radius;
  if (c.z() + r <= kNear) return;  // behind the camera
  const int W = k_.width, H = k_.height;
  Disc disc{0, H - 1, 0, W - 1, static_cast<int>(prims_.size())};
  if (c.z() - r > kNear) {
    // Tangents from the eye to the sphere's outline in the xz and yz planes: exact bounds of x/z, y/z.
    auto bounds = [&](double x, double f, double cc, int size, int& lo, int& hi) {
      const double den = c.z() * c.z() - r * r, root = std::sqrt(std::max(0.0, x * x + den));
      const double m0 = (x * c.z() - r * root) / den, m1 = (x * c.z() + r * root) / den;
      const double p0 = f * m0 + cc, p1 = f * m1 + cc;
      if (p1 < -1 || p0 > size) return false;
      lo = clamp_floor(p0 - 1, 0, size - 1), hi = clamp_ceil(p1 + 1, 0, size - 1);
      return true;
    };
    if (!bounds(c.x(), k_.fx, k_.cx, W, disc.u_lo, disc.u_hi)) return;
    if (!bounds(c.y(), k_.fy, k_.cy, H, disc.v_lo, disc.v_hi)) return;
  }
  prims_.push_back(prim);
  discs_.push_back(disc);
}

float SceneRaster::depth(const RasterPrim& p, const Eigen::Vector3f& r) {
  if (!p.sphere) {
    const float nr = p.n_cam.dot(r);
    return nr < 0 ? p.plane_d / nr : 0.f;
  }
  // |t·r − c|² = R²: a t² − 2 b t + (c·c − R²) = 0, the nearer root beyond kNear.
  const Eigen::Vector3d rd = r.cast<double>();
  const double a = rd.squaredNorm(), b = rd.dot(p.c_cam), cc = p.c_cam.squaredNorm() - p.radius * p.radius;
  const double disc = b * b - a * cc;
  if (disc < 0) return 0.f;
  const double root = std::sqrt(disc);
  double t = (b - root) / a;
  if (t <= kNear) t = (b + root) / a;
  return t > kNear ? static_cast<float>(t) : 0.f;
}

void SceneRaster::raster_rows(int v0, int v1, float* inv_z, std::int32_t* id) const {
  const int W = k_.width;
  std::fill(inv_z + static_cast<std::size_t>(v0) * W, inv_z + static_cast<std::size_t>(v1) * W, 0.f);
  std::fill(id + static_cast<std::size_t>(v0) * W, id + static_cast<std::size_t>(v1) * W, -1);
  for (const Poly& p : polys_) {
    const int va = std::max(v0, p.v_lo), vb = std::min(v1 - 1, p.v_hi);
    for (int v = va; v <= vb; ++v) {
      // The row's span: the intersection of the edges' half-lines.
      double lo = p.u_lo, hi = p.u_hi;
      for (int e = 0; e < p.n_edges; ++e) {
        const double rest = p.eb[e] * v + p.ec[e];
        if (p.ea[e] > 0) {
          lo = std::max(lo, -rest / p.ea[e]);
        } else if (p.ea[e] < 0) {
          hi = std::min(hi, -rest / p.ea[e]);
        } else if (rest < 0) {
          hi = -1;
        }
      }
      if (!(lo <= hi)) continue;
      const int ulo = clamp_ceil(lo, p.u_lo, p.u_hi), uhi = clamp_floor(hi, p.u_lo, p.u_hi);
      if (ulo > uhi) continue;
      const std::size_t row = static_cast<std::size_t>(v) * W;
      fill_span(inv_z + row, id + row, ulo, uhi, p.iza, static_cast<float>(p.izb * v + p.izc), p.prim);
    }
  }
  for (const Disc& d : discs_) {
    const RasterPrim& s = prims_[static_cast<std::size_t>(d.prim)];
    const int va = std::max(v0, d.v_lo), vb = std::min(v1 - 1, d.v_hi);
    for (int v = va; v <= vb; ++v) {
      const std::size_t row = static_cast<std::size_t>(v) * W;
      const float y = static_cast<float>((v - k_.cy) / k_.fy);
      for (int u = d.u_lo; u <= d.u_hi; ++u) {
        const float t = depth(s, {static_cast<float>((u - k_.cx) / k_.fx), y, 1.f});
        if (!(t > 0)) continue;
        const float iz = 1.f / t;
        if (iz > inv_z[row + u]) {
          inv_z[row + u] = iz;
          id[row + u] = d.prim;
        }
      }
    }
  }
}

}  // namespace fovea::server::capture::synth
