#pragma once
// Percentiles of a series of samples (milliseconds, bytes, ...). Keeps every sample: a run at
// 30 frames/s for an hour is ~100k doubles.
#include <algorithm>
#include <cmath>
#include <vector>

namespace fovea::client {

class Samples {
 public:
  void add(double v) {
    if (std::isfinite(v)) v_.push_back(v);
  }
  std::size_t size() const { return v_.size(); }
  bool empty() const { return v_.empty(); }
  void clear() { v_.clear(); }
  /// Nearest-rank percentile, p in [0, 100]; NaN when empty.
  double percentile(double p) const {
    if (v_.empty()) return std::nan("");
    std::vector<double> s = v_;
    const auto rank = static_cast<std::size_t>(std::ceil(p / 100.0 * static_cast<double>(s.size())));
    const std::size_t i = std::clamp<std::size_t>(rank, 1, s.size()) - 1;
    std::nth_element(s.begin(), s.begin() + static_cast<long>(i), s.end());
    return s[i];
  }
  double mean() const {
    if (v_.empty()) return std::nan("");
    double sum = 0;
    for (double x : v_) sum += x;
    return sum / static_cast<double>(v_.size());
  }
  const std::vector<double>& values() const { return v_; }

 private:
  std::vector<double> v_;
};

}  // namespace fovea::client
