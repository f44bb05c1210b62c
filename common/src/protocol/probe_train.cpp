#include "fovea/common/protocol/probe_train.hpp"

namespace fovea::protocol {

void ProbeTrain::start(std::uint64_t total_bytes) {
  *this = ProbeTrain(cfg_);
  total_ = total_bytes;
}

void ProbeTrain::on_read(std::uint64_t bytes_so_far, std::int64_t ts_ns) {
  if (from_set_ && ts_ns < last_ns_) went_back_ = true;
  last_bytes_ = bytes_so_far;
  last_ns_ = ts_ns;
  if (!from_set_ && static_cast<double>(bytes_so_far) >= cfg_.skip_share * static_cast<double>(total_)) {
    from_set_ = true;
    from_bytes_ = bytes_so_far;
    from_ns_ = ts_ns;
  }
}

std::optional<ProbeMeasure> ProbeTrain::result() const {
  if (!from_set_ || went_back_ || last_bytes_ < total_) return std::nullopt;
  const ProbeMeasure m{last_bytes_ - from_bytes_, last_ns_ - from_ns_};
  if (m.bytes < cfg_.min_bytes || m.span_ns < cfg_.min_span_ns) return std::nullopt;
  return m;
}

}  // namespace fovea::protocol
