#include <cmath>
#include <fstream>
#include <sstream>
#include <vector>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/common/error.hpp"

namespace fovea::client {

namespace {

struct Row {
  double t;
  Gaze g;
};

class TraceGaze final : public GazeSource {
 public:
  TraceGaze(std::vector<Row> rows, bool loop, std::string path) : rows_(std::move(rows)), loop_(loop), path_(std::move(path)) {}

  std::optional<Gaze> at(double t) override {
    const double t0 = rows_.front().t, span = rows_.back().t - t0;
    if (loop_ && span > 0) t = t0 + std::fmod(t, span);
    else t += t0;
    if (t > rows_.back().t) return loop_ ? std::optional<Gaze>(rows_.back().g) : std::nullopt;
    while (i_ + 1 < rows_.size() && rows_[i_ + 1].t <= t) ++i_;
    while (i_ > 0 && rows_[i_].t > t) --i_;
    if (i_ + 1 >= rows_.size()) return rows_.back().g;
    const Row &a = rows_[i_], &b = rows_[i_ + 1];
    const double w = b.t > a.t ? (t - a.t) / (b.t - a.t) : 0.0;
    Gaze g;
    g.head_position_cm = (1 - w) * a.g.head_position_cm + w * b.g.head_position_cm;
    g.head_orientation = a.g.head_orientation.slerp(w, b.g.head_orientation);
    g.direction = ((1 - w) * a.g.direction + w * b.g.direction).normalized();
    if (!g.direction.allFinite()) g.direction = a.g.direction;
    return g;
  }
  double rate_hz() const override { return 120.0; }
  std::string describe() const override { return "trace(" + path_ + ", " + std::to_string(rows_.size()) + " samples)"; }

 private:
  std::vector<Row> rows_;
  bool loop_;
  std::string path_;
  std::size_t i_ = 0;
};

}  // namespace

std::unique_ptr<GazeSource> make_trace_gaze(const std::string& path, bool loop) {
  std::ifstream in(path);
  if (!in) throw_input_error(path, "cannot open gaze trace");
  std::string line;
  std::vector<Row> rows;
  std::size_t n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#' || line.rfind("t_s", 0) == 0) continue;
    std::stringstream ss(line);
    std::vector<double> v;
    for (std::string cell; std::getline(ss, cell, ',');) {
      try {
        std::size_t used = 0;
        v.push_back(std::stod(cell, &used));
      } catch (const std::exception&) {
        throw_input_error(path + ":" + std::to_string(n), "'" + cell + "' is not a number");
      }
    }
    const std::string where = path + ":" + std::to_string(n);
    if (v.size() != 11) throw_input_error(where, "expected 11 columns, got " + std::to_string(v.size()));
    for (double x : v)
      if (!std::isfinite(x)) throw_input_error(where, "value is not finite");
    Row r;
    r.t = v[0];
    r.g.head_position_cm = {v[1], v[2], v[3]};
    r.g.head_orientation = Eigen::Quaterniond(v[7], v[4], v[5], v[6]);
    if (r.g.head_orientation.norm() < 1e-9) throw_input_error(where, "head quaternion is zero");
    r.g.head_orientation.normalize();
    r.g.direction = {v[8], v[9], v[10]};
    if (r.g.direction.norm() < 1e-12) throw_input_error(where, "gaze direction is the zero vector");
    r.g.direction.normalize();
    if (!rows.empty() && r.t < rows.back().t) throw_input_error(where, "time goes backwards");
    rows.push_back(r);
  }
  if (rows.empty()) throw_input_error(path, "gaze trace has no samples");
  return std::make_unique<TraceGaze>(std::move(rows), loop, path);
}

}  // namespace fovea::client
