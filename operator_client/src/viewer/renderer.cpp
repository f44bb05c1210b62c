#include "fovea/client/viewer/renderer.hpp"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/gl.h>
#include <GL/glext.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "font5x7.hpp"

namespace fovea::client::viewer {

namespace {

constexpr float kBackground[3] = {0.06f, 0.06f, 0.08f};
constexpr double kFoveaHalfAngleDeg = 5.0;  // Table II: the fovea is 0–5°
constexpr int kTextScale = 2;
constexpr int kCellW = (font::kGlyphW + 1) * kTextScale, kCellH = (font::kGlyphH + 3) * kTextScale;

const char* kPointsVs = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec4 a_rgba;
uniform mat4 u_view;
uniform mat4 u_proj;
uniform float u_splat_m;
uniform float u_focal_px;
uniform float u_min_px;
uniform float u_max_px;
uniform int u_use_region_color;
uniform vec3 u_region_color;
out vec3 v_color;
void main() {
  vec4 e = u_view * vec4(a_pos, 1.0);
  gl_Position = u_proj * e;
  float d = max(-e.z, 1e-3);
  gl_PointSize = clamp(u_splat_m * u_focal_px / d, u_min_px, u_max_px);
  v_color = u_use_region_color != 0 ? u_region_color : a_rgba.rgb;
}
)";

const char* kColorFs = R"(#version 330 core
in vec3 v_color;
out vec4 o_color;
void main() { o_color = vec4(v_color, 1.0); }
)";

const char* kLineVs = R"(#version 330 core
layout(location = 0) in vec3 a_pos;
uniform mat4 u_mvp;
uniform vec3 u_color;
uniform float u_point_px;
out vec3 v_color;
void main() {
  gl_Position = u_mvp * vec4(a_pos, 1.0);
  gl_PointSize = u_point_px;
  v_color = u_color;
}
)";

const char* k2dVs = R"(#version 330 core
layout(location = 0) in vec2 a_px;
layout(location = 1) in vec2 a_uv;
uniform vec2 u_size;
out vec2 v_uv;
void main() {
  v_uv = a_uv;
  gl_Position = vec4(a_px.x / u_size.x * 2.0 - 1.0, 1.0 - a_px.y / u_size.y * 2.0, 0.0, 1.0);
}
)";

const char* k2dFs = R"(#version 330 core
in vec2 v_uv;
uniform sampler2D u_font;
uniform int u_textured;
uniform vec4 u_color;
out vec4 o_color;
void main() {
  if (u_textured != 0 && texture(u_font, v_uv).r < 0.5) discard;
  o_color = u_color;
}
)";

GLuint compile(GLenum type, const char* src) {
  const GLuint s = glCreateShader(type);
  glShaderSource(s, 1, &src, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetShaderInfoLog(s, sizeof log, nullptr, log);
    glDeleteShader(s);
    throw std::runtime_error(std::string("viewer: shader compilation failed: ") + log);
  }
  return s;
}

GLuint program(const char* vs, const char* fs) {
  const GLuint v = compile(GL_VERTEX_SHADER, vs), f = compile(GL_FRAGMENT_SHADER, fs);
  const GLuint p = glCreateProgram();
  glAttachShader(p, v);
  glAttachShader(p, f);
  glLinkProgram(p);
  glDeleteShader(v);
  glDeleteShader(f);
  GLint ok = 0;
  glGetProgramiv(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetProgramInfoLog(p, sizeof log, nullptr, log);
    glDeleteProgram(p);
    throw std::runtime_error(std::string("viewer: shader link failed: ") + log);
  }
  return p;
}

}  // namespace

struct Renderer::Impl {
  struct Draw {
    GLint first;
    GLsizei count;
    float splat_m;
    std::size_t region;
  };
  GLuint points_prog = 0, line_prog = 0, ui_prog = 0;
  GLuint points_vao = 0, points_vbo = 0, robot_vao = 0, robot_vbo = 0, ui_vao = 0, ui_vbo = 0, font_tex = 0;
  std::size_t points_capacity = 0;
  std::vector<Draw> draws;
  GLsizei robot_vertices = 0;
  float max_point_px = 64;

  GLint u(GLuint prog, const char* name) const { return glGetUniformLocation(prog, name); }

  void draw_2d(const std::vector<float>& xyuv, GLenum mode, bool textured, const float rgba[4], int w, int h) {
    if (xyuv.empty()) return;
    glUseProgram(ui_prog);
    glUniform2f(u(ui_prog, "u_size"), float(w), float(h));
    glUniform1i(u(ui_prog, "u_textured"), textured ? 1 : 0);
    glUniform4fv(u(ui_prog, "u_color"), 1, rgba);
    glUniform1i(u(ui_prog, "u_font"), 0);
    glActiveTexture(GL_TEXTURE0);
    glBindTexture(GL_TEXTURE_2D, font_tex);
    glBindVertexArray(ui_vao);
    glBindBuffer(GL_ARRAY_BUFFER, ui_vbo);
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(xyuv.size() * sizeof(float)), xyuv.data(), GL_STREAM_DRAW);
    glDrawArrays(mode, 0, static_cast<GLsizei>(xyuv.size() / 4));
  }

  /// Text lines starting at pixel row y0, on a translucent band.
  void draw_text(const std::vector<std::string>& lines, int y0, int w, int h) {
    if (lines.empty()) return;
    std::vector<float> band, glyphs;
    auto quad = [](std::vector<float>& v, float x0, float y0, float x1, float y1, float u0, float v0, float u1,
                   float v1) {
      const float q[] = {x0, y0, u0, v0, x1, y0, u1, v0, x1, y1, u1, v1,
                         x0, y0, u0, v0, x1, y1, u1, v1, x0, y1, u0, v1};
      v.insert(v.end(), std::begin(q), std::end(q));
    };
    const float atlas_w = float(font::kGlyphCount * (font::kGlyphW + 1));
    for (std::size_t l = 0; l < lines.size(); ++l) {
      const float top = float(y0 + int(l) * kCellH);
      quad(band, 0, top, float(std::min<std::size_t>(w, lines[l].size() * kCellW + 12)), top + kCellH, 0, 0, 0, 0);
      float x = 6;
      for (const char ch : lines[l]) {
        const int g = font::glyph_index(ch);
        const float u0 = g * (font::kGlyphW + 1) / atlas_w, u1 = (g * (font::kGlyphW + 1) + font::kGlyphW) / atlas_w;
        const float gy = top + kTextScale;
        quad(glyphs, x, gy, x + font::kGlyphW * kTextScale, gy + font::kGlyphH * kTextScale, u0, 0, u1, 1);
        x += kCellW;
      }
    }
    glEnable(GL_BLEND);
    glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
    const float shade[4] = {0, 0, 0, 0.6f}, ink[4] = {0.95f, 0.95f, 0.9f, 1};
    draw_2d(band, GL_TRIANGLES, false, shade, w, h);
    glDisable(GL_BLEND);
    draw_2d(glyphs, GL_TRIANGLES, true, ink, w, h);
  }
};

Renderer::Renderer() : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.points_prog = program(kPointsVs, kColorFs);
  m.line_prog = program(kLineVs, kColorFs);
  m.ui_prog = program(k2dVs, k2dFs);

  glGenVertexArrays(1, &m.points_vao);
  glGenBuffers(1, &m.points_vbo);
  glBindVertexArray(m.points_vao);
  glBindBuffer(GL_ARRAY_BUFFER, m.points_vbo);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, sizeof(Point), reinterpret_cast<void*>(0));
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 4, GL_UNSIGNED_BYTE, GL_TRUE, sizeof(Point), reinterpret_cast<void*>(12));

  glGenVertexArrays(1, &m.robot_vao);
  glGenBuffers(1, &m.robot_vbo);
  glBindVertexArray(m.robot_vao);
  glBindBuffer(GL_ARRAY_BUFFER, m.robot_vbo);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 3 * sizeof(float), reinterpret_cast<void*>(0));

  glGenVertexArrays(1, &m.ui_vao);
  glGenBuffers(1, &m.ui_vbo);
  glBindVertexArray(m.ui_vao);
  glBindBuffer(GL_ARRAY_BUFFER, m.ui_vbo);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 4 * sizeof(float), reinterpret_cast<void*>(0));
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 2, GL_FLOAT, GL_FALSE, 4 * sizeof(float), reinterpret_cast<void*>(2 * sizeof(float)));

  // Font atlas: one R8 row of glyph cells, (5 + 1) × 7 texels each.
  const int aw = font::kGlyphCount * (font::kGlyphW + 1), ah = font::kGlyphH;
  std::vector<std::uint8_t> atlas(static_cast<std::size_t>(aw * ah), 0);
  for (int g = 0; g < font::kGlyphCount; ++g)
    for (int y = 0; y < font::kGlyphH; ++y)
      for (int x = 0; x < font::kGlyphW; ++x)
        if (font::kGlyphs[g].rows[y][x] == '#') atlas[y * aw + g * (font::kGlyphW + 1) + x] = 255;
  glGenTextures(1, &m.font_tex);
  glBindTexture(GL_TEXTURE_2D, m.font_tex);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_R8, aw, ah, 0, GL_RED, GL_UNSIGNED_BYTE, atlas.data());
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);

  GLfloat range[2] = {1, 64};
  glGetFloatv(GL_ALIASED_POINT_SIZE_RANGE, range);
  m.max_point_px = range[1];
  glBindVertexArray(0);
}

Renderer::~Renderer() {
  Impl& m = *impl_;
  const GLuint buffers[] = {m.points_vbo, m.robot_vbo, m.ui_vbo};
  glDeleteBuffers(3, buffers);
  const GLuint vaos[] = {m.points_vao, m.robot_vao, m.ui_vao};
  glDeleteVertexArrays(3, vaos);
  glDeleteTextures(1, &m.font_tex);
  glDeleteProgram(m.points_prog);
  glDeleteProgram(m.line_prog);
  glDeleteProgram(m.ui_prog);
}

void Renderer::upload(const ViewFrame& f) {
  Impl& m = *impl_;
  std::size_t total = 0;
  for (const auto& r : f.frame.regions)
    if (r) total += r->points.size();
  glBindVertexArray(m.points_vao);
  glBindBuffer(GL_ARRAY_BUFFER, m.points_vbo);
  if (total > m.points_capacity) {
    m.points_capacity = std::max<std::size_t>(total + total / 2, 1024);
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(m.points_capacity * sizeof(Point)), nullptr, GL_DYNAMIC_DRAW);
  }
  m.draws.clear();
  std::size_t at = 0;
  for (std::size_t k = 0; k < f.frame.regions.size(); ++k) {
    const auto& r = f.frame.regions[k];
    if (!r || r->points.empty()) continue;
    glBufferSubData(GL_ARRAY_BUFFER, static_cast<GLintptr>(at * sizeof(Point)),
                    static_cast<GLsizeiptr>(r->points.size() * sizeof(Point)), r->points.data());
    m.draws.push_back({static_cast<GLint>(at), static_cast<GLsizei>(r->points.size()), r->voxel_size_m, k});
    at += r->points.size();
  }
  m.robot_vertices = 0;
  if (f.robot) {
    const auto pts = robot_polyline_O(*f.robot);
    glBindVertexArray(m.robot_vao);
    glBindBuffer(GL_ARRAY_BUFFER, m.robot_vbo);
    glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(pts.size() * sizeof(Eigen::Vector3f)), pts.data(),
                 GL_DYNAMIC_DRAW);
    m.robot_vertices = static_cast<GLsizei>(pts.size());
  }
  glBindVertexArray(0);
}

void Renderer::draw(const ViewCamera& cam, const RenderOptions& opt) {
  Impl& m = *impl_;
  const int w = cam.width_px, h = cam.height_px;
  glViewport(0, 0, w, h);
  glClearColor(kBackground[0], kBackground[1], kBackground[2], 1);
  glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  glEnable(GL_PROGRAM_POINT_SIZE);
  glDisable(GL_BLEND);

  const Eigen::Matrix4f view = cam.view(), proj = cam.projection();
  glUseProgram(m.points_prog);
  glUniformMatrix4fv(m.u(m.points_prog, "u_view"), 1, GL_FALSE, view.data());
  glUniformMatrix4fv(m.u(m.points_prog, "u_proj"), 1, GL_FALSE, proj.data());
  glUniform1f(m.u(m.points_prog, "u_focal_px"), float(cam.focal_px()));
  glUniform1f(m.u(m.points_prog, "u_min_px"), float(opt.min_splat_px));
  glUniform1f(m.u(m.points_prog, "u_max_px"), float(std::min<double>(opt.max_splat_px, m.max_point_px)));
  glUniform1i(m.u(m.points_prog, "u_use_region_color"), opt.color_regions ? 1 : 0);
  glBindVertexArray(m.points_vao);
  for (const auto& d : m.draws) {
    glUniform1f(m.u(m.points_prog, "u_splat_m"),
                float(opt.splat_scale) * std::max<float>(d.splat_m, float(opt.min_splat_m)));
    const Eigen::Vector3f c = region_color(d.region);
    glUniform3f(m.u(m.points_prog, "u_region_color"), c.x(), c.y(), c.z());
    glDrawArrays(GL_POINTS, d.first, d.count);
  }

  if (opt.show_robot && m.robot_vertices > 1) {
    const Eigen::Matrix4f mvp = proj * view;
    glUseProgram(m.line_prog);
    glUniformMatrix4fv(m.u(m.line_prog, "u_mvp"), 1, GL_FALSE, mvp.data());
    glBindVertexArray(m.robot_vao);
    glDisable(GL_DEPTH_TEST);  // the robot stays visible through the cloud
    glUniform3f(m.u(m.line_prog, "u_color"), 1.0f, 0.85f, 0.1f);
    glUniform1f(m.u(m.line_prog, "u_point_px"), 1);
    glDrawArrays(GL_LINE_STRIP, 0, m.robot_vertices);
    glUniform3f(m.u(m.line_prog, "u_color"), 1.0f, 1.0f, 1.0f);
    glUniform1f(m.u(m.line_prog, "u_point_px"), 7);
    glDrawArrays(GL_POINTS, 0, m.robot_vertices);
  }

  glDisable(GL_DEPTH_TEST);
  if (opt.gaze_px) {
    // The 5° fovea cone around the gaze ray, as a circle on screen.
    const double r = cam.focal_px() * std::tan(kFoveaHalfAngleDeg * std::numbers::pi / 180);
    std::vector<float> ring;
    for (int i = 0; i < 64; ++i) {
      const double a = 2 * std::numbers::pi * i / 64;
      ring.insert(ring.end(),
                  {float(opt.gaze_px->x() + r * std::cos(a)), float(opt.gaze_px->y() + r * std::sin(a)), 0, 0});
    }
    const float white[4] = {1, 1, 1, 1};
    m.draw_2d(ring, GL_LINE_LOOP, false, white, w, h);
  }
  m.draw_text(opt.top_lines, 0, w, h);
  m.draw_text(opt.bottom_lines, h - int(opt.bottom_lines.size()) * kCellH, w, h);
  glBindVertexArray(0);
}

std::vector<std::uint8_t> Renderer::read_rgba(int width, int height) const {
  std::vector<std::uint8_t> px(static_cast<std::size_t>(width) * height * 4), out(px.size());
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, width, height, GL_RGBA, GL_UNSIGNED_BYTE, px.data());
  const std::size_t row = static_cast<std::size_t>(width) * 4;
  for (int y = 0; y < height; ++y) std::copy_n(px.data() + (height - 1 - y) * row, row, out.data() + y * row);
  return out;
}

}  // namespace fovea::client::viewer
