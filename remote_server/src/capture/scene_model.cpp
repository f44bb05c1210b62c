// Procedural indoor scenes for the synthetic source: geometry (boxes, spheres), materials with
// procedural textures, motions and camera paths. Pure data and arithmetic, no Embree.
#include <algorithm>
#include <cmath>
#include <numbers>

#include "fovea/common/error.hpp"
#include "fovea/server/capture/synthetic.hpp"
#include "synthetic_textures.hpp"

namespace fovea::server::capture::synth {

namespace {

constexpr double kPi = std::numbers::pi;

Eigen::Matrix3d yaw_matrix(double yaw) { return Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix(); }

Material mat(Eigen::Vector3f base, Eigen::Vector3f accent, Pattern p, float scale, float emission = 0.f) {
  Material m;
  m.base = base;
  m.accent = accent;
  m.pattern = p;
  m.scale_m = scale;
  m.emission = emission;
  return m;
}

Eigen::Vector3f rgb(int r, int g, int b) {
  // sRGB-ish 8-bit values to linear albedo (gamma 2.2).
  auto lin = [](int v) { return std::pow(static_cast<float>(v) / 255.f, 2.2f); };
  return {lin(r), lin(g), lin(b)};
}

/// Scene construction: furniture is placed with a local origin on the floor and a yaw.
class Builder {
 public:
  Builder(std::string name, std::uint64_t seed) : rng_(mix64(seed ^ 0x5eedULL)) { s_.name = std::move(name); }

  int material(const Material& m) {
    s_.materials.push_back(m);
    return static_cast<int>(s_.materials.size() - 1);
  }
  double uniform(double lo, double hi) {
    rng_ = mix64(rng_);
    return lo + (hi - lo) * static_cast<double>(rng_ >> 11) * (1.0 / 9007199254740992.0);
  }

  void box(const Eigen::Vector3d& center, const Eigen::Vector3d& half, int m, double yaw = 0.0, int motion = -1) {
    s_.boxes.push_back({center, half, yaw, m, motion});
  }
  void box_minmax(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, int m) { box((lo + hi) / 2, (hi - lo) / 2, m); }
  void sphere(const Eigen::Vector3d& c, double r, int m, int motion = -1) { s_.spheres.push_back({c, r, m, motion}); }

  /// Part of a piece of furniture: `c` and `half` in the piece's frame (origin on the floor).
  void part(const Eigen::Vector3d& origin, double yaw, const Eigen::Vector3d& c, const Eigen::Vector3d& half, int m) {
    box(origin + yaw_matrix(yaw) * c, half, m, yaw);
  }

  /// Walls, floor and ceiling as slabs around the interior [lo, hi], plus skirting boards.
  void room(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, int floor_m, int ceiling_m, int wall_xn, int wall_xp,
            int wall_zn, int wall_zp, int skirting_m) {
    const double t = 0.15;
    box_minmax({lo.x() - t, lo.y() - t, lo.z() - t}, {hi.x() + t, lo.y(), hi.z() + t}, floor_m);
    box_minmax({lo.x() - t, hi.y(), lo.z() - t}, {hi.x() + t, hi.y() + t, hi.z() + t}, ceiling_m);
    box_minmax({lo.x() - t, lo.y(), lo.z() - t}, {lo.x(), hi.y(), hi.z() + t}, wall_xn);
    box_minmax({hi.x(), lo.y(), lo.z() - t}, {hi.x() + t, hi.y(), hi.z() + t}, wall_xp);
    box_minmax({lo.x(), lo.y(), lo.z() - t}, {hi.x(), hi.y(), lo.z()}, wall_zn);
    box_minmax({lo.x(), lo.y(), hi.z()}, {hi.x(), hi.y(), hi.z() + t}, wall_zp);
    const double sk = 0.012, sh = 0.09;
    box_minmax({lo.x(), lo.y(), lo.z()}, {lo.x() + sk, lo.y() + sh, hi.z()}, skirting_m);
    box_minmax({hi.x() - sk, lo.y(), lo.z()}, {hi.x(), lo.y() + sh, hi.z()}, skirting_m);
    box_minmax({lo.x() + sk, lo.y(), lo.z()}, {hi.x() - sk, lo.y() + sh, lo.z() + sk}, skirting_m);
    box_minmax({lo.x() + sk, lo.y(), hi.z() - sk}, {hi.x() - sk, lo.y() + sh, hi.z()}, skirting_m);
    s_.interior = Eigen::AlignedBox3d(lo, hi);
  }

  /// Table: top of size sx × sz at height h, four legs.
  void table(const Eigen::Vector3d& o, double yaw, double sx, double sz, double h, int top_m, int leg_m) {
    const double th = 0.03, leg = 0.025;
    part(o, yaw, {0, h - th / 2, 0}, {sx / 2, th / 2, sz / 2}, top_m);
    for (int ix : {-1, 1})
      for (int iz : {-1, 1})
        part(o, yaw, {ix * (sx / 2 - 0.06), (h - th) / 2, iz * (sz / 2 - 0.06)}, {leg, (h - th) / 2, leg}, leg_m);
  }

  /// Open shelf unit (width w along local x, depth d, height h, n shelves) facing local +z, with
  /// books (random widths, heights, colours) on each shelf.
  void bookshelf(const Eigen::Vector3d& o, double yaw, double w, double d, double h, int n, int wood_m,
                 const std::vector<int>& book_ms, double fill = 0.8) {
    const double t = 0.02;
    part(o, yaw, {-w / 2 + t / 2, h / 2, 0}, {t / 2, h / 2, d / 2}, wood_m);
    part(o, yaw, {w / 2 - t / 2, h / 2, 0}, {t / 2, h / 2, d / 2}, wood_m);
    part(o, yaw, {0, h / 2, -d / 2 + 0.005}, {w / 2 - t, h / 2, 0.005}, wood_m);  // back panel
    const double gap = (h - t) / n;
    for (int k = 0; k <= n; ++k) {
      const double y = t / 2 + k * gap;
      part(o, yaw, {0, y, 0}, {w / 2 - t, t / 2, d / 2}, wood_m);
      if (k == n) break;
      double x = -w / 2 + t + 0.01;
      while (x < w / 2 - t - 0.06) {
        const double bw = uniform(0.018, 0.05);
        if (uniform(0, 1) > fill) {
          x += uniform(0.03, 0.12);
          continue;
        }
        const double bh = std::min(gap - t - 0.02, uniform(0.15, 0.29));
        const double bd = uniform(0.15, std::max(0.16, d - 0.05));
        const int m = book_ms[static_cast<std::size_t>(uniform(0, static_cast<double>(book_ms.size()) - 1e-9))];
        part(o, yaw, {x + bw / 2, y + t / 2 + bh / 2, -d / 2 + 0.01 + bd / 2}, {bw / 2 - 0.001, bh / 2, bd / 2}, m);
        x += bw + uniform(0.0, 0.006);
      }
    }
  }

  /// Sofa of width w facing local +z.
  void sofa(const Eigen::Vector3d& o, double yaw, double w, int fabric_m, int cushion_m) {
    const double d = 0.9, seat = 0.42, arm = 0.18;
    part(o, yaw, {0, 0.2, 0}, {w / 2 - arm, 0.2, d / 2 - 0.02}, fabric_m);        // base
    part(o, yaw, {0, 0.55, -d / 2 + 0.11}, {w / 2 - arm, 0.3, 0.11}, fabric_m);   // back
    part(o, yaw, {-w / 2 + arm / 2, 0.32, 0}, {arm / 2, 0.32, d / 2}, fabric_m);  // arms
    part(o, yaw, {w / 2 - arm / 2, 0.32, 0}, {arm / 2, 0.32, d / 2}, fabric_m);
    const int n = 3;
    const double cw = (w - 2 * arm) / n;
    for (int i = 0; i < n; ++i)
      part(o, yaw, {-w / 2 + arm + cw * (i + 0.5), seat + 0.05, 0.08}, {cw / 2 - 0.01, 0.07, d / 2 - 0.15}, cushion_m);
  }

  void armchair(const Eigen::Vector3d& o, double yaw, int fabric_m, int cushion_m) {
    part(o, yaw, {0, 0.2, 0}, {0.3, 0.2, 0.4}, fabric_m);
    part(o, yaw, {0, 0.6, -0.33}, {0.3, 0.25, 0.08}, fabric_m);
    part(o, yaw, {-0.38, 0.3, 0}, {0.08, 0.3, 0.4}, fabric_m);
    part(o, yaw, {0.38, 0.3, 0}, {0.08, 0.3, 0.4}, fabric_m);
    part(o, yaw, {0, 0.45, 0.03}, {0.28, 0.05, 0.33}, cushion_m);
  }

  /// Office chair facing local +z.
  void office_chair(const Eigen::Vector3d& o, double yaw, int seat_m, int metal_m) {
    part(o, yaw, {0, 0.47, 0}, {0.25, 0.04, 0.24}, seat_m);
    part(o, yaw, {0, 0.8, -0.23}, {0.23, 0.26, 0.03}, seat_m);
    part(o, yaw, {0, 0.25, 0}, {0.025, 0.2, 0.025}, metal_m);
    part(o, yaw, {0, 0.04, 0}, {0.3, 0.02, 0.03}, metal_m);
    part(o, yaw, {0, 0.04, 0}, {0.03, 0.02, 0.3}, metal_m);
  }

  void plant(const Eigen::Vector3d& o, int pot_m, int leaf_m, double scale = 1.0) {
    box(o + Eigen::Vector3d(0, 0.17 * scale, 0), Eigen::Vector3d(0.15, 0.17, 0.15) * scale, pot_m);
    sphere(o + Eigen::Vector3d(0, 0.55, 0) * scale, 0.24 * scale, leaf_m);
    sphere(o + Eigen::Vector3d(0.12, 0.75, 0.05) * scale, 0.18 * scale, leaf_m);
    sphere(o + Eigen::Vector3d(-0.1, 0.82, -0.06) * scale, 0.16 * scale, leaf_m);
  }

  int motion(const Motion& m) {
    s_.motions.push_back(m);
    return static_cast<int>(s_.motions.size() - 1);
  }
  Scene& scene() { return s_; }

 private:
  Scene s_;
  std::uint64_t rng_;
};

std::vector<int> book_materials(Builder& b) {
  const Eigen::Vector3f cols[] = {rgb(150, 30, 30),  rgb(30, 60, 130),   rgb(40, 110, 60), rgb(200, 170, 60),
                                  rgb(90, 40, 100),  rgb(210, 200, 180), rgb(30, 30, 35),  rgb(180, 90, 40),
                                  rgb(70, 130, 150), rgb(160, 130, 110)};
  std::vector<int> out;
  for (const auto& c : cols) out.push_back(b.material(mat(c, c * 0.7f, Pattern::kSolid, 0.05f)));
  return out;
}

Scene living_room(std::uint64_t seed) {
  Builder b("living_room", seed);
  const int floor = b.material(mat(rgb(120, 82, 50), rgb(160, 115, 75), Pattern::kPlanks, 0.16f));
  const int wallpaper = b.material(mat(rgb(222, 212, 188), rgb(200, 186, 160), Pattern::kStripes, 0.12f));
  const int sage = b.material(mat(rgb(150, 170, 140), rgb(135, 155, 128), Pattern::kSolid, 0.4f));
  const int ceiling = b.material(mat(rgb(240, 238, 232), rgb(225, 222, 215), Pattern::kSolid, 0.6f));
  const int white = b.material(mat(rgb(235, 235, 230), rgb(220, 220, 215), Pattern::kSolid, 0.3f));
  const int sofa_fabric = b.material(mat(rgb(70, 85, 110), rgb(55, 65, 90), Pattern::kFabric, 0.03f));
  const int cushion = b.material(mat(rgb(95, 110, 140), rgb(70, 80, 110), Pattern::kFabric, 0.02f));
  const int rug = b.material(mat(rgb(150, 45, 40), rgb(220, 200, 160), Pattern::kChecker, 0.2f));
  const int oak = b.material(mat(rgb(150, 105, 60), rgb(110, 72, 40), Pattern::kGrain, 0.05f));
  const int walnut = b.material(mat(rgb(80, 52, 34), rgb(55, 35, 22), Pattern::kGrain, 0.04f));
  const int screen = b.material(mat(rgb(12, 12, 16), rgb(40, 60, 90), Pattern::kScreen, 0.4f));
  const int black = b.material(mat(rgb(25, 25, 28), rgb(15, 15, 18), Pattern::kSolid, 0.2f));
  const int armchair_fabric = b.material(mat(rgb(150, 110, 60), rgb(120, 85, 45), Pattern::kFabric, 0.025f));
  const int lamp_shade = b.material(mat(rgb(245, 225, 180), rgb(230, 205, 160), Pattern::kFabric, 0.05f, 0.5f));
  const int metal = b.material(mat(rgb(160, 160, 165), rgb(120, 120, 125), Pattern::kSolid, 0.1f));
  const int terracotta = b.material(mat(rgb(170, 85, 55), rgb(140, 65, 40), Pattern::kSolid, 0.1f));
  const int leaves = b.material(mat(rgb(50, 110, 45), rgb(25, 70, 25), Pattern::kFabric, 0.04f));
  const int window = b.material(mat(rgb(200, 220, 240), rgb(170, 200, 230), Pattern::kSolid, 0.5f, 0.25f));
  const int picture1 = b.material(mat(rgb(40, 90, 150), rgb(230, 180, 60), Pattern::kFabric, 0.12f));
  const int picture2 = b.material(mat(rgb(200, 80, 60), rgb(240, 230, 200), Pattern::kChecker, 0.08f));
  const int fruit1 = b.material(mat(rgb(200, 40, 30), rgb(150, 25, 20), Pattern::kSolid, 0.02f));
  const int fruit2 = b.material(mat(rgb(230, 170, 30), rgb(190, 130, 20), Pattern::kSolid, 0.02f));
  const int ceramic = b.material(mat(rgb(60, 120, 130), rgb(40, 90, 100), Pattern::kSolid, 0.05f));
  const auto books = book_materials(b);

  const Eigen::Vector3d lo(-3.0, 0.0, -2.5), hi(3.0, 2.7, 2.5);
  b.room(lo, hi, floor, ceiling, wallpaper, wallpaper, sage, wallpaper, white);

  b.box({0, 0.006, -0.9}, {1.3, 0.006, 0.9}, rug);          // rug
  b.sofa({0.1, 0, -2.02}, 0.0, 2.3, sofa_fabric, cushion);  // sofa at the back wall
  b.sphere({-0.75, 0.68, -2.1}, 0.16, picture2);            // throw pillow
  b.sphere({0.95, 0.68, -2.1}, 0.15, cushion);
  b.table({0.1, 0, -0.85}, b.uniform(-0.05, 0.05), 1.2, 0.6, 0.44, oak, walnut);  // coffee table
  b.sphere({-0.1, 0.48, -0.8}, 0.045, fruit1);
  b.sphere({0.0, 0.485, -0.9}, 0.05, fruit2);
  b.sphere({-0.2, 0.48, -0.92}, 0.042, fruit1);
  b.box({0.45, 0.46, -0.75}, {0.12, 0.02, 0.09}, books[1], 0.3);  // a book
  b.box({0.35, 0.55, -0.95}, {0.04, 0.11, 0.04}, ceramic);        // vase
  // TV unit against the front wall.
  b.part({0.0, 0, 2.3}, kPi, {0, 0.25, 0}, {0.95, 0.25, 0.2}, walnut);
  b.part({0.0, 0, 2.3}, kPi, {0, 0.53, 0}, {0.12, 0.03, 0.08}, black);
  b.part({0.0, 0, 2.3}, kPi, {0, 0.92, 0.02}, {0.62, 0.36, 0.025}, screen);
  // Bookshelf on the left wall, facing +x.
  b.bookshelf({-2.8, 0, -0.2}, kPi / 2, 1.7, 0.36, 2.0, 5, oak, books);
  // Armchair, floor lamp, side table, plant.
  b.armchair({2.1, 0, -1.2}, -0.7 + b.uniform(-0.1, 0.1), armchair_fabric, cushion);
  b.box({2.6, 0.015, -2.1}, {0.15, 0.015, 0.15}, metal);
  b.box({2.6, 0.8, -2.1}, {0.015, 0.78, 0.015}, metal);
  b.sphere({2.6, 1.65, -2.1}, 0.2, lamp_shade);
  b.table({-1.55, 0, -2.1}, 0.0, 0.45, 0.45, 0.55, walnut, walnut);
  b.box({-1.55, 0.65, -2.1}, {0.06, 0.1, 0.06}, ceramic);
  b.plant({-2.55, 0, -2.1}, terracotta, leaves, 1.2);
  b.plant({2.55, 0, 1.9}, terracotta, leaves, 0.9);
  // Window on the right wall with a frame and mullions.
  b.box({2.995, 1.5, 0.3}, {0.01, 0.62, 0.8}, window);
  b.box({2.985, 1.5, 0.3}, {0.02, 0.03, 0.8}, white);
  b.box({2.985, 1.5, 0.3}, {0.02, 0.62, 0.03}, white);
  b.box({2.985, 0.86, 0.3}, {0.03, 0.03, 0.85}, white);
  b.box({2.985, 2.14, 0.3}, {0.03, 0.03, 0.85}, white);
  // Pictures above the sofa and a door in the front wall.
  b.box({-0.5, 1.55, -2.485}, {0.35, 0.25, 0.015}, picture1);
  b.box({0.7, 1.5, -2.485}, {0.25, 0.32, 0.015}, picture2);
  b.box({-2.0, 1.0, 2.49}, {0.45, 1.0, 0.02}, oak);
  b.box({-1.65, 1.0, 2.46}, {0.02, 0.02, 0.03}, metal);
  b.sphere({0, 2.6, 0}, 0.12, lamp_shade);  // ceiling light

  Scene& s = b.scene();
  s.light_m = {0.2, 2.3, 0.0};
  s.trajectory.center_m = {0.2, 1.45, 0.55};
  s.trajectory.radius_m = {1.3, 0.12, 0.55};
  s.trajectory.yaw0_rad = 0.0;
  s.trajectory.yaw_amplitude_rad = 1.45;
  s.trajectory.pitch0_rad = -0.32;
  s.trajectory.pitch_amplitude_rad = 0.1;
  return s;
}

Scene office(std::uint64_t seed) {
  Builder b("office", seed);
  const int carpet = b.material(mat(rgb(85, 95, 110), rgb(60, 66, 78), Pattern::kTiles, 0.5f));
  const int wall = b.material(mat(rgb(215, 215, 208), rgb(200, 200, 192), Pattern::kSolid, 0.5f));
  const int accent_wall = b.material(mat(rgb(120, 150, 180), rgb(105, 135, 165), Pattern::kSolid, 0.5f));
  const int ceiling = b.material(mat(rgb(238, 238, 235), rgb(170, 170, 168), Pattern::kTiles, 0.6f));
  const int skirting = b.material(mat(rgb(60, 60, 64), rgb(50, 50, 54), Pattern::kSolid, 0.2f));
  const int desk = b.material(mat(rgb(205, 180, 140), rgb(175, 150, 110), Pattern::kGrain, 0.06f));
  const int metal = b.material(mat(rgb(150, 152, 158), rgb(120, 122, 128), Pattern::kSolid, 0.1f));
  const int dark = b.material(mat(rgb(30, 30, 34), rgb(20, 20, 24), Pattern::kSolid, 0.1f));
  const int screen = b.material(mat(rgb(15, 18, 25), rgb(60, 90, 140), Pattern::kScreen, 0.25f));
  const int chair = b.material(mat(rgb(40, 45, 60), rgb(28, 30, 42), Pattern::kFabric, 0.02f));
  const int cabinet = b.material(mat(rgb(170, 172, 175), rgb(140, 142, 146), Pattern::kSolid, 0.2f));
  const int whiteboard = b.material(mat(rgb(245, 245, 245), rgb(225, 228, 232), Pattern::kSolid, 0.4f));
  const int panel = b.material(mat(rgb(250, 250, 245), rgb(240, 240, 235), Pattern::kSolid, 0.3f, 0.9f));
  const int terracotta = b.material(mat(rgb(170, 85, 55), rgb(140, 65, 40), Pattern::kSolid, 0.1f));
  const int leaves = b.material(mat(rgb(45, 115, 50), rgb(25, 70, 30), Pattern::kFabric, 0.04f));
  const int mug = b.material(mat(rgb(200, 60, 40), rgb(160, 40, 30), Pattern::kSolid, 0.02f));
  const int paper = b.material(mat(rgb(240, 240, 235), rgb(220, 220, 215), Pattern::kSolid, 0.02f));
  const int door = b.material(mat(rgb(160, 120, 80), rgb(125, 90, 60), Pattern::kGrain, 0.05f));
  const int poster = b.material(mat(rgb(30, 110, 160), rgb(240, 200, 80), Pattern::kStripes, 0.1f));
  const auto binders = book_materials(b);

  const Eigen::Vector3d lo(-2.5, 0.0, -2.0), hi(2.5, 2.8, 2.0);
  b.room(lo, hi, carpet, ceiling, wall, wall, accent_wall, wall, skirting);
  // Two desks against the back wall with monitors, keyboards, mugs, papers.
  for (int i = 0; i < 2; ++i) {
    const double x = -1.15 + 2.1 * i + b.uniform(-0.05, 0.05);
    b.table({x, 0, -1.6}, 0.0, 1.5, 0.75, 0.74, desk, metal);
    b.box({x, 0.755, -1.82}, {0.12, 0.015, 0.09}, dark);         // monitor foot
    b.box({x, 0.86, -1.84}, {0.025, 0.1, 0.02}, dark);           // neck
    b.box({x, 1.13, -1.8}, {0.29, 0.18, 0.02}, screen);          // monitor
    b.box({x, 0.755, -1.45}, {0.22, 0.012, 0.07}, dark);         // keyboard
    b.box({x + 0.33, 0.752, -1.45}, {0.03, 0.012, 0.05}, dark);  // mouse
    b.sphere({x - 0.5, 0.79, -1.4}, 0.045, mug);
    b.box({x + 0.5, 0.745, -1.6}, {0.11, 0.004, 0.15}, paper, b.uniform(-0.4, 0.4));
    b.office_chair({x + b.uniform(-0.1, 0.1), 0, -0.95}, kPi + b.uniform(-0.5, 0.5), chair, metal);
  }
  // Filing cabinets and a tall shelf of binders on the left wall (facing +x).
  for (int i = 0; i < 2; ++i) {
    b.box({-2.2, 0.36, 0.2 + 0.5 * i}, {0.3, 0.36, 0.24}, cabinet);
    for (int k = 0; k < 3; ++k) b.box({-1.895, 0.15 + 0.22 * k, 0.2 + 0.5 * i}, {0.008, 0.012, 0.08}, dark);
  }
  b.bookshelf({-2.28, 0, -1.0}, kPi / 2, 1.2, 0.4, 2.1, 5, desk, binders, 0.9);
  // Whiteboard, poster and door.
  b.box({2.49, 1.45, 0.0}, {0.012, 0.6, 0.95}, whiteboard);
  b.box({2.48, 0.83, 0.0}, {0.03, 0.015, 0.95}, metal);
  b.box({0.2, 1.6, 1.985}, {0.4, 0.3, 0.012}, poster);
  b.box({-1.7, 1.0, 1.99}, {0.45, 1.0, 0.02}, door);
  // Meeting table with two chairs near the front, a plant and a bin.
  b.table({1.0, 0, 1.1}, 0.0, 1.2, 0.8, 0.74, desk, metal);
  b.office_chair({0.55, 0, 1.1}, kPi / 2, chair, metal);
  b.office_chair({1.45, 0, 1.1}, -kPi / 2 + b.uniform(-0.3, 0.3), chair, metal);
  b.plant({2.15, 0, -1.7}, terracotta, leaves);
  b.box({0.0, 0.17, -1.8}, {0.13, 0.17, 0.13}, dark);
  // Ceiling light panels.
  for (int i = -1; i <= 1; i += 2)
    for (int k = -1; k <= 1; k += 2) b.box({1.2 * i, 2.79, 1.0 * k}, {0.3, 0.01, 0.3}, panel);

  Scene& s = b.scene();
  s.light_m = {0.0, 2.5, -0.3};
  s.trajectory.center_m = {0.1, 1.5, 0.35};
  s.trajectory.radius_m = {1.1, 0.1, 0.35};
  s.trajectory.yaw0_rad = 0.1;
  s.trajectory.yaw_amplitude_rad = 1.3;
  s.trajectory.pitch0_rad = -0.38;
  s.trajectory.pitch_amplitude_rad = 0.1;
  return s;
}

/// The dynamic scene (the paper's BAL sequence): a play room with a balloon drifting through it.
Scene balloon(std::uint64_t seed) {
  Builder b("balloon", seed);
  const int floor = b.material(mat(rgb(190, 160, 120), rgb(150, 120, 85), Pattern::kPlanks, 0.14f));
  const int wall = b.material(mat(rgb(230, 220, 235), rgb(205, 195, 220), Pattern::kStripes, 0.2f));
  const int wall2 = b.material(mat(rgb(200, 225, 215), rgb(185, 210, 200), Pattern::kSolid, 0.4f));
  const int ceiling = b.material(mat(rgb(245, 245, 240), rgb(230, 230, 225), Pattern::kSolid, 0.5f));
  const int white = b.material(mat(rgb(240, 240, 240), rgb(225, 225, 225), Pattern::kSolid, 0.2f));
  const int rug = b.material(mat(rgb(60, 120, 170), rgb(240, 230, 200), Pattern::kChecker, 0.25f));
  const int sofa_fabric = b.material(mat(rgb(170, 70, 60), rgb(140, 50, 45), Pattern::kFabric, 0.03f));
  const int cushion = b.material(mat(rgb(230, 190, 90), rgb(200, 160, 60), Pattern::kFabric, 0.02f));
  const int wood = b.material(mat(rgb(170, 125, 80), rgb(130, 90, 55), Pattern::kGrain, 0.05f));
  const int toy_box = b.material(mat(rgb(70, 150, 90), rgb(240, 240, 220), Pattern::kStripes, 0.08f));
  const int ball = b.material(mat(rgb(40, 90, 200), rgb(240, 240, 240), Pattern::kChecker, 0.07f));
  const int balloon_red = b.material(mat(rgb(210, 25, 35), rgb(180, 15, 25), Pattern::kSolid, 0.1f));
  const int balloon_yellow = b.material(mat(rgb(240, 200, 40), rgb(210, 170, 20), Pattern::kSolid, 0.1f));
  const int string_m = b.material(mat(rgb(230, 230, 230), rgb(200, 200, 200), Pattern::kSolid, 0.01f));
  const int window = b.material(mat(rgb(205, 225, 245), rgb(170, 200, 230), Pattern::kSolid, 0.5f, 0.25f));
  const auto books = book_materials(b);

  const Eigen::Vector3d lo(-2.5, 0.0, -2.5), hi(2.5, 2.6, 2.0);
  b.room(lo, hi, floor, ceiling, wall, wall, wall2, wall, white);
  b.box({0, 0.006, -0.6}, {1.2, 0.006, 0.9}, rug);
  b.sofa({0.0, 0, -2.03}, 0.0, 2.0, sofa_fabric, cushion);
  b.bookshelf({-2.3, 0, -0.8}, kPi / 2, 1.2, 0.35, 1.4, 3, wood, books, 0.7);
  b.box({1.9, 0.22, -1.6}, {0.35, 0.22, 0.25}, toy_box, -0.3);
  b.sphere({1.3 + b.uniform(-0.1, 0.1), 0.15, -0.9}, 0.15, ball);
  b.table({-0.2, 0, -0.5}, 0.2, 0.8, 0.5, 0.4, wood, wood);
  b.box({2.495, 1.45, -0.3}, {0.01, 0.55, 0.7}, window);
  b.box({2.485, 1.45, -0.3}, {0.02, 0.55, 0.025}, white);

  // The balloon: a sphere and its string, moving together on a smooth quasi-periodic path.
  Motion m;
  m.amplitude_m[0] = {0.9, 0.25, 0.45};
  m.frequency_hz[0] = {0.071, 0.13, 0.053};
  m.phase_rad[0] = {0.0, 0.7, 1.9};
  m.amplitude_m[1] = {0.25, 0.08, 0.2};
  m.frequency_hz[1] = {0.23, 0.31, 0.19};
  m.phase_rad[1] = {b.uniform(0, 6.28), b.uniform(0, 6.28), b.uniform(0, 6.28)};
  const int mid = b.motion(m);
  const Eigen::Vector3d c(0.0, 1.45, -0.9);
  b.sphere(c, 0.22, balloon_red, mid);
  b.box(c + Eigen::Vector3d(0, -0.22 - 0.35, 0), {0.006, 0.35, 0.006}, string_m, 0.0, mid);
  Motion m2 = m;
  m2.amplitude_m[0] = {0.5, 0.2, 0.3};
  m2.phase_rad[0] = {2.5, 0.1, 0.4};
  const int mid2 = b.motion(m2);
  const Eigen::Vector3d c2(-1.0, 1.9, -1.5);
  b.sphere(c2, 0.17, balloon_yellow, mid2);
  b.box(c2 + Eigen::Vector3d(0, -0.17 - 0.3, 0), {0.005, 0.3, 0.005}, string_m, 0.0, mid2);

  Scene& s = b.scene();
  s.light_m = {0.0, 2.3, -0.5};
  s.trajectory.center_m = {0.0, 1.4, 1.2};
  s.trajectory.radius_m = {0.45, 0.06, 0.2};
  s.trajectory.yaw0_rad = 0.0;
  s.trajectory.yaw_amplitude_rad = 0.4;
  s.trajectory.pitch0_rad = -0.2;
  s.trajectory.pitch_amplitude_rad = 0.06;
  return s;
}

}  // namespace

Eigen::Vector3d Motion::offset_m(double t) const {
  Eigen::Vector3d o = Eigen::Vector3d::Zero();
  for (int k = 0; k < 2; ++k)
    for (int a = 0; a < 3; ++a)
      o[a] += amplitude_m[k][a] * std::sin(2 * kPi * frequency_hz[k][a] * t + phase_rad[k][a]);
  return o;
}

Eigen::Vector3d Trajectory::eye_m(double t) const {
  const double w = 2 * kPi / period_s;
  return center_m + Eigen::Vector3d(radius_m.x() * std::cos(w * t), radius_m.y() * std::sin(2 * w * t),
                                    radius_m.z() * std::sin(w * t));
}

Eigen::Isometry3d Trajectory::T_world_camera(double t) const {
  const double w = 2 * kPi / period_s;
  const double yaw = yaw0_rad + yaw_amplitude_rad * std::sin(w * t + 0.4);
  const double pitch = pitch0_rad + pitch_amplitude_rad * std::sin(2 * w * t + 1.1);
  const Eigen::Vector3d f(-std::sin(yaw) * std::cos(pitch), std::sin(pitch), -std::cos(yaw) * std::cos(pitch));
  const Eigen::Vector3d right = f.cross(Eigen::Vector3d::UnitY()).normalized();
  const Eigen::Vector3d down = f.cross(right);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = right;
  T.linear().col(1) = down;
  T.linear().col(2) = f;
  T.translation() = eye_m(t);
  return T;
}

Scene Scene::at(double t) const {
  Scene s = *this;
  if (motions.empty()) return s;
  std::vector<Eigen::Vector3d> off(motions.size());
  for (std::size_t i = 0; i < motions.size(); ++i) off[i] = motions[i].offset_m(t);
  for (Box& b : s.boxes)
    if (b.motion >= 0) b.center_m += off[static_cast<std::size_t>(b.motion)];
  for (Sphere& p : s.spheres)
    if (p.motion >= 0) p.center_m += off[static_cast<std::size_t>(p.motion)];
  return s;
}

Scene make_scene(const std::string& name, std::uint64_t seed, const std::string& where) {
  if (name == "living_room") return living_room(seed);
  if (name == "office") return office(seed);
  if (name == "balloon") return balloon(seed);
  throw_input_error(where, "unknown synthetic scene '" + name + "' (living_room, office, balloon)");
}

Eigen::Vector3f albedo(const Material& m, const Eigen::Vector3d& p, const Eigen::Vector3d& n) {
  const Eigen::Vector3f pf = p.cast<float>(), an = n.cast<float>().cwiseAbs();
  float u, v;
  tex::tex_uv(tex::dominant_axis(an.x(), an.y(), an.z()), pf.x(), pf.y(), pf.z(), u, v);
  return tex::albedo_uv(m, u, v);
}

double NoiseModel::quantization_step_m(double z) const { return z * z / (baseline_m * disparity_focal_px * subpixel); }

double NoiseModel::max_error_m(double z, double theta) const {
  const double n = 2.0 * std::sqrt(3.0) * sigma_m(z, theta);
  return n + 0.5 * quantization_step_m(z + n) * 1.001 + 1e-6;
}

}  // namespace fovea::server::capture::synth
