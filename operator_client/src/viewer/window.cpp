#include "fovea/client/viewer/window.hpp"

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#define GL_GLEXT_PROTOTYPES 1
#include <GL/gl.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>

#include "fovea/client/viewer/renderer.hpp"
#include "fovea/common/frames.hpp"

namespace fovea::client::viewer {

namespace {

struct State {
  const ViewerConfig* cfg = nullptr;
  ViewCamera camera, home;
  ViewerGaze* gaze = nullptr;
  const std::function<void(const std::string&)>* request_profile = nullptr;
  const std::function<std::vector<std::string>()>* profiles = nullptr;
  bool color_regions = false, show_robot = true, show_gaze = true;
  bool dirty = true, screenshot = false, quit = false;
  bool orbiting = false;
  double last_x = 0, last_y = 0;
  double window_w = 1, window_h = 1;  // window coordinates (the pointer's); the camera is in framebuffer pixels
  std::string notice;
  int screenshots = 0;

  /// Pointer position → framebuffer pixel; the configured gaze point when the pointer is outside.
  Eigen::Vector2d gaze_pixel(GLFWwindow* w) const {
    double x = 0, y = 0;
    glfwGetCursorPos(w, &x, &y);
    const bool inside = glfwGetWindowAttrib(w, GLFW_HOVERED) || (x >= 0 && y >= 0 && x < window_w && y < window_h);
    if (!inside) return {cfg->gaze_point[0] * camera.width_px, cfg->gaze_point[1] * camera.height_px};
    return {x * camera.width_px / window_w, y * camera.height_px / window_h};
  }
};

State* state_of(GLFWwindow* w) { return static_cast<State*>(glfwGetWindowUserPointer(w)); }

void on_key(GLFWwindow* w, int key, int, int action, int) {
  if (action != GLFW_PRESS) return;
  State& s = *state_of(w);
  const std::vector<std::string> profiles = (*s.profiles)();  // the server's, from its Welcome
  int p = -1;
  if (key >= GLFW_KEY_0 && key <= GLFW_KEY_9) p = key - GLFW_KEY_0;
  if (key >= GLFW_KEY_KP_0 && key <= GLFW_KEY_KP_9) p = key - GLFW_KEY_KP_0;
  if (p >= static_cast<int>(profiles.size())) p = -1;
  if (p >= 0) {
    (*s.request_profile)(profiles[p]);
    s.notice = std::string("requested ") + profiles[p];
    spdlog::info("viewer: profile {} requested", profiles[p]);
  }
  switch (key) {
    case GLFW_KEY_R:
      s.color_regions = !s.color_regions;
      break;
    case GLFW_KEY_B:
      s.show_robot = !s.show_robot;
      break;
    case GLFW_KEY_G:
      s.show_gaze = !s.show_gaze;
      break;
    case GLFW_KEY_H:
      s.camera.eye_m = s.home.eye_m, s.camera.target_m = s.home.target_m, s.camera.up = s.home.up;
      break;
    case GLFW_KEY_P:
      s.screenshot = true;
      break;
    case GLFW_KEY_ESCAPE:
    case GLFW_KEY_Q:
      s.quit = true;
      break;
    default:
      break;
  }
  s.dirty = true;
}

void on_mouse_button(GLFWwindow* w, int button, int action, int) {
  State& s = *state_of(w);
  if (button == GLFW_MOUSE_BUTTON_RIGHT) {
    s.orbiting = action == GLFW_PRESS;
    glfwGetCursorPos(w, &s.last_x, &s.last_y);
  }
}

void on_cursor(GLFWwindow* w, double x, double y) {
  State& s = *state_of(w);
  if (s.orbiting) {
    s.camera.orbit(-(x - s.last_x) * 0.005, (y - s.last_y) * 0.005);
    s.last_x = x;
    s.last_y = y;
  }
  s.dirty = true;
}

void on_scroll(GLFWwindow* w, double, double dy) {
  State& s = *state_of(w);
  s.camera.dolly(std::pow(0.9, dy));
  s.dirty = true;
}

void on_framebuffer(GLFWwindow* w, int width, int height) {
  State& s = *state_of(w);
  if (width > 0 && height > 0) {
    s.camera.width_px = width;
    s.camera.height_px = height;
  }
  int ww = 1, wh = 1;
  glfwGetWindowSize(w, &ww, &wh);
  s.window_w = std::max(ww, 1);
  s.window_h = std::max(wh, 1);
  s.dirty = true;
}

struct GlfwSession {
  GlfwSession() {
    glfwSetErrorCallback([](int code, const char* what) { spdlog::warn("viewer: GLFW error {}: {}", code, what); });
    if (!glfwInit())
      throw std::runtime_error("viewer: cannot initialise GLFW (no display? use --snapshot for headless use)");
  }
  ~GlfwSession() { glfwTerminate(); }
};

}  // namespace

std::string key_help(const std::vector<std::string>& profiles) {
  std::string keys;
  const std::size_t n = std::min<std::size_t>(profiles.size(), 10);
  if (n) keys = (n == 1 ? "0" : "0-" + std::to_string(n - 1));
  for (std::size_t i = 0; i < n; ++i) keys += " " + profiles[i];
  return keys + (keys.empty() ? "" : " | ") + "R regions | B robot | G gaze | right-drag orbit | wheel zoom | H home | P png | Esc";
}

WindowResult run_window(const ViewerConfig& cfg, FrameStore& store, ViewerGaze* gaze,
                        const std::function<void(const std::string&)>& request_profile,
                        const std::function<std::vector<std::string>()>& profiles, const std::atomic<bool>& done) {
  GlfwSession session;
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
  glfwWindowHint(GLFW_DEPTH_BITS, 24);
  std::unique_ptr<GLFWwindow, void (*)(GLFWwindow*)> window(
      glfwCreateWindow(static_cast<int>(cfg.width_px), static_cast<int>(cfg.height_px), "Fovea operator", nullptr,
                       nullptr),
      &glfwDestroyWindow);
  if (!window) throw std::runtime_error("viewer: cannot open a window with an OpenGL 3.3 core context");
  GLFWwindow* w = window.get();
  glfwMakeContextCurrent(w);
  glfwSwapInterval(0);  // paced by glfwWaitEventsTimeout below

  State s;
  s.cfg = &cfg;
  s.camera = s.home = camera_from_config(cfg);
  s.gaze = gaze;
  s.request_profile = &request_profile;
  s.profiles = &profiles;
  s.color_regions = cfg.color_regions;
  s.show_robot = cfg.show_robot;
  s.show_gaze = cfg.show_gaze;
  glfwSetWindowUserPointer(w, &s);
  glfwSetKeyCallback(w, on_key);
  glfwSetMouseButtonCallback(w, on_mouse_button);
  glfwSetCursorPosCallback(w, on_cursor);
  glfwSetScrollCallback(w, on_scroll);
  glfwSetFramebufferSizeCallback(w, on_framebuffer);
  {
    int fw = 0, fh = 0;
    glfwGetFramebufferSize(w, &fw, &fh);
    on_framebuffer(w, fw, fh);
  }
  spdlog::info("viewer: {} ({})", reinterpret_cast<const char*>(glGetString(GL_RENDERER)),
               reinterpret_cast<const char*>(glGetString(GL_VERSION)));

  WindowResult res;
  {
    Renderer renderer;
    std::uint64_t seen = 0;
    ViewFrame shown;
    auto last_stats = std::chrono::steady_clock::now();
    while (!glfwWindowShouldClose(w) && !s.quit && !done.load()) {
      glfwWaitEventsTimeout(1.0 / 60);
      const Eigen::Vector2d px = s.gaze_pixel(w);
      if (gaze) gaze->set(s.camera.gaze_through(px.x(), px.y()));
      if (auto f = store.newer_than(seen)) {
        seen = f->serial;
        shown = std::move(*f);
        renderer.upload(shown);
        s.dirty = true;
      }
      if (std::chrono::steady_clock::now() - last_stats > std::chrono::milliseconds(500)) {
        last_stats = std::chrono::steady_clock::now();
        s.dirty = true;  // refresh the statistics line
      }
      if (!s.dirty) continue;
      s.dirty = false;
      RenderOptions opt;
      opt.color_regions = s.color_regions;
      opt.show_robot = s.show_robot;
      opt.splat_scale = cfg.splat_scale;
      opt.min_splat_px = cfg.min_splat_px;
      opt.max_splat_px = cfg.max_splat_px;
      if (s.show_gaze) {
        if (gaze) {
          opt.gaze_px = px;
        } else if (shown.gaze) {  // another gaze source: mark where the frame's gaze looks
          const Eigen::Vector3d head = frames::point_O_from_U(shown.gaze->head_position_cm);
          opt.gaze_px = s.camera.project(head + 3.0 * frames::dir_O_from_U(shown.gaze->direction));
        }
      }
      std::string top = format_stats(store.stats());
      if (s.color_regions) top += "  regions";
      if (!s.notice.empty()) top += "  (" + s.notice + ")";
      opt.top_lines = {top};
      opt.bottom_lines = {key_help(profiles())};
      renderer.draw(s.camera, opt);
      ++res.frames_drawn;
      if (s.screenshot) {
        s.screenshot = false;
        const std::string path = "fovea_view_" + std::to_string(++s.screenshots) + ".png";
        write_png(path, s.camera.width_px, s.camera.height_px,
                  renderer.read_rgba(s.camera.width_px, s.camera.height_px));
        s.notice = "saved " + path;
        spdlog::info("viewer: screenshot {}", path);
      }
      glfwSwapBuffers(w);
    }
  }
  res.camera = s.camera;
  res.color_regions = s.color_regions;
  res.closed_by_user = glfwWindowShouldClose(w) || s.quit;
  return res;
}

}  // namespace fovea::client::viewer
