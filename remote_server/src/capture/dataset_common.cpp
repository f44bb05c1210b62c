#include "dataset_common.hpp"

#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "fovea/common/error.hpp"
#include "fovea/server/capture/datasets.hpp"

namespace fovea::server::capture {

namespace detail {

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw_input_error(path, "cannot read file");
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw_input_error(path, "cannot read file");
  return ss.str();
}

std::vector<std::string_view> split_ws(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    const std::size_t start = i;
    while (i < line.size() && !std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    if (i > start) out.push_back(line.substr(start, i - start));
  }
  return out;
}

bool parse_double(std::string_view token, double& out) {
  if (token.empty()) return false;
  const char* first = token.data();
  const char* last = token.data() + token.size();
  if (*first == '+') ++first;
  const auto r = std::from_chars(first, last, out);
  return r.ec == std::errc() && r.ptr == last && std::isfinite(out);
}

bool parse_timestamp_ns(std::string_view t, std::int64_t& ns) {
  if (t.empty()) return false;
  bool plain = true;
  for (char c : t)
    if (!(std::isdigit(static_cast<unsigned char>(c)) || c == '.')) plain = false;
  if (!plain) {
    double s = 0;
    if (!parse_double(t, s) || s < 0 || s > 9.2e9) return false;
    ns = static_cast<std::int64_t>(std::llround(s * 1e9));
    return true;
  }
  const std::size_t dot = t.find('.');
  const std::string_view whole = t.substr(0, dot);
  const std::string_view frac = dot == std::string_view::npos ? std::string_view() : t.substr(dot + 1);
  if (frac.find('.') != std::string_view::npos || (whole.empty() && frac.empty())) return false;
  if (whole.size() > 10) return false;
  std::int64_t s = 0;
  for (char c : whole) s = s * 10 + (c - '0');
  std::int64_t f = 0;
  int digits = 0;
  for (char c : frac) {
    if (digits == 9) break;
    f = f * 10 + (c - '0');
    ++digits;
  }
  for (; digits < 9; ++digits) f *= 10;
  if (frac.size() > 9 && frac[9] >= '5') ++f;  // round the tenth decimal
  ns = s * 1000000000LL + f;
  return true;
}

std::string format_timestamp_us(std::int64_t ns) {
  const std::int64_t us = round_to_us(ns) / 1000;
  char buf[40];
  std::snprintf(buf, sizeof buf, "%lld.%06lld", static_cast<long long>(us / 1000000),
                static_cast<long long>(us % 1000000));
  return buf;
}

}  // namespace detail

Eigen::Isometry3d up_axis_rotation(const std::string& axis, const std::string& where) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (axis == "y") return T;
  if (axis == "-y") {
    T.linear() = Eigen::Vector3d(1, -1, -1).asDiagonal();  // 180° about x
    return T;
  }
  if (axis == "z") {
    Eigen::Matrix3d R;
    R << 1, 0, 0,  //
        0, 0, 1,   // new y = old z (up)
        0, -1, 0;  // new z = −old y
    T.linear() = R;
    return T;
  }
  throw_input_error(where, "up axis '" + axis + "' is not one of y, -y, z");
}

}  // namespace fovea::server::capture
