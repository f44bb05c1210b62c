#include "fovea/client/teleop/controller.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "fovea/common/error.hpp"

namespace fovea::client::teleop {
namespace {

constexpr std::size_t kMaxFileBytes = 64u << 20;  // a trace is text; refuse anything absurd before reading it

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_input_error(path, "cannot open");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw_input_error(path, "cannot read");
  if (static_cast<std::size_t>(size) > kMaxFileBytes) throw_input_error(path, "larger than 64 MiB");
  in.seekg(0);
  std::string text(static_cast<std::size_t>(size), '\0');
  in.read(text.data(), size);
  if (!in) throw_input_error(path, "cannot read");
  return text;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream is(line);
  while (std::getline(is, cell, ',')) out.push_back(trim(cell));
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

struct LineReader {
  const std::string& where;
  int line_no = 0;
  [[noreturn]] void fail(const std::string& what) const {
    throw_input_error(where + ":" + std::to_string(line_no), what);
  }
  double number(const std::string& cell, const char* column) const {
    if (cell.empty()) fail(std::string("empty ") + column);
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(cell.c_str(), &end);
    if (end != cell.c_str() + cell.size() || errno == ERANGE || !std::isfinite(v)) {
      fail(std::string(column) + " is not a finite number: '" + cell + "'");
    }
    return v;
  }
  bool flag(const std::string& cell, const char* column) const {
    if (cell == "0") return false;
    if (cell == "1") return true;
    fail(std::string(column) + " must be 0 or 1, got '" + cell + "'");
  }
};

// Calls row(cells, reader) for every data line after checking the header.
template <typename Row>
void for_each_row(const std::string& text, const std::string& where, const std::vector<std::string>& header, Row row) {
  LineReader r{where};
  bool have_header = false;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    ++r.line_no;
    const std::string t = trim(line);
    if (t.empty() || t.front() == '#') continue;
    const std::vector<std::string> cells = split_csv(t);
    if (!have_header) {
      if (cells != header) {
        std::string expected;
        for (const auto& h : header) expected += (expected.empty() ? "" : ",") + h;
        r.fail("header must be '" + expected + "', got '" + t + "'");
      }
      have_header = true;
      continue;
    }
    if (cells.size() != header.size()) {
      r.fail("expected " + std::to_string(header.size()) + " columns, got " + std::to_string(cells.size()));
    }
    row(cells, r);
  }
  if (!have_header) throw_input_error(where, "no header line");
}

}  // namespace

Eigen::Isometry3d ControllerSample::pose_U() const {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = orientation_U.normalized().toRotationMatrix();
  T.translation() = position_U_cm;
  return T;
}

ControllerSample ControllerTrace::at(double t) const {
  const auto& s = samples;
  if (t <= s.front().time_s) return s.front();
  if (t >= s.back().time_s) return s.back();
  const auto hi =
      std::upper_bound(s.begin(), s.end(), t, [](double v, const ControllerSample& x) { return v < x.time_s; });
  const ControllerSample& b = *hi;
  const ControllerSample& a = *(hi - 1);
  const double u = (t - a.time_s) / (b.time_s - a.time_s);
  ControllerSample out = a;  // buttons are held from the earlier sample
  out.time_s = t;
  out.position_U_cm = (1.0 - u) * a.position_U_cm + u * b.position_U_cm;
  out.orientation_U = a.orientation_U.slerp(u, b.orientation_U);
  return out;
}

ControllerTrace parse_controller_trace(const std::string& text, const std::string& where) {
  ControllerTrace trace;
  const std::vector<std::string> header{"time_s", "x_cm", "y_cm", "z_cm", "qx", "qy", "qz", "qw", "engage", "gripper"};
  for_each_row(text, where, header, [&](const std::vector<std::string>& c, const LineReader& r) {
    ControllerSample s;
    s.time_s = r.number(c[0], "time_s");
    if (s.time_s < 0) r.fail("time_s must be >= 0");
    if (!trace.samples.empty() && s.time_s <= trace.samples.back().time_s) r.fail("time_s must increase strictly");
    s.position_U_cm = {r.number(c[1], "x_cm"), r.number(c[2], "y_cm"), r.number(c[3], "z_cm")};
    const Eigen::Quaterniond q(r.number(c[7], "qw"), r.number(c[4], "qx"), r.number(c[5], "qy"), r.number(c[6], "qz"));
    if (q.norm() < 1e-6) r.fail("quaternion (qx, qy, qz, qw) is zero");
    s.orientation_U = q.normalized();
    s.engage = r.flag(c[8], "engage");
    s.gripper = r.flag(c[9], "gripper");
    trace.samples.push_back(s);
  });
  if (trace.samples.empty()) throw_input_error(where, "no samples");
  return trace;
}

ControllerTrace load_controller_trace(const std::string& path) {
  return parse_controller_trace(read_text_file(path), path);
}

TraceControllerSource::TraceControllerSource(ControllerTrace trace, std::int64_t start_ns)
    : trace_(std::move(trace)), start_ns_(start_ns) {
  if (trace_.samples.empty()) throw_input_error("TraceControllerSource", "empty trace");
}

std::optional<ControllerSample> TraceControllerSource::poll(std::int64_t now_ns) {
  ControllerSample s = trace_.at(static_cast<double>(now_ns - start_ns_) * 1e-9);
  s.received_ns = now_ns;
  return s;
}

bool TraceControllerSource::finished(std::int64_t now_ns) const {
  return static_cast<double>(now_ns - start_ns_) * 1e-9 > trace_.duration_s();
}

std::vector<TaskTarget> parse_task_targets(const std::string& text, const std::string& where) {
  std::vector<TaskTarget> targets;
  const std::vector<std::string> header{"name", "time_s", "x_m", "y_m", "z_m"};
  for_each_row(text, where, header, [&](const std::vector<std::string>& c, const LineReader& r) {
    TaskTarget t;
    t.name = c[0];
    if (t.name.empty()) r.fail("empty name");
    t.time_s = r.number(c[1], "time_s");
    if (t.time_s < 0) r.fail("time_s must be >= 0");
    t.position_base_m = {r.number(c[2], "x_m"), r.number(c[3], "y_m"), r.number(c[4], "z_m")};
    targets.push_back(t);
  });
  if (targets.empty()) throw_input_error(where, "no targets");
  return targets;
}

std::vector<TaskTarget> load_task_targets(const std::string& path) {
  return parse_task_targets(read_text_file(path), path);
}

}  // namespace fovea::client::teleop
