// The operator's dispersion measure of the path (dispersion.hpp).
#include "fovea/common/protocol/dispersion.hpp"

#include <algorithm>

namespace fovea::protocol {

DispersionMeter::Open* DispersionMeter::open(std::uint64_t frame_id, std::int64_t now_ns, bool* created) {
  *created = false;
  const auto by_id = [](const Open& o, std::uint64_t id) { return o.frame_id < id; };
  auto it = std::lower_bound(open_.begin(), open_.end(), frame_id, by_id);
  if (it != open_.end() && it->frame_id == frame_id) return &*it;
  if (open_.size() >= cfg_.max_open_frames) {
    if (it == open_.begin()) return nullptr;  // older than every frame still measured
    close_oldest();
    it = std::lower_bound(open_.begin(), open_.end(), frame_id, by_id);
  }
  *created = true;
  return &*open_.insert(it, Open{frame_id, now_ns, now_ns, 0});
}

void DispersionMeter::close_oldest() {
  const Open& f = open_.front();
  const std::int64_t span = f.last_ns - f.first_ns;
  if (f.bytes >= cfg_.min_bytes && span >= cfg_.min_span_ns)
    samples_.push_back(static_cast<double>(f.bytes) / (static_cast<double>(span) * 1e-9));
  closed_up_to_ = std::max(closed_up_to_, f.frame_id);
  open_.erase(open_.begin());
}

void DispersionMeter::on_manifest(std::uint64_t frame_id, std::int64_t now_ns) {
  if (frame_id <= closed_up_to_) return;
  bool created;
  open(frame_id, now_ns, &created);  // a manifest after the frame's first message does not move the start
}

void DispersionMeter::on_message(std::uint64_t frame_id, std::uint64_t bytes, std::int64_t now_ns) {
  if (frame_id <= closed_up_to_) return;
  bool created;
  Open* f = open(frame_id, now_ns, &created);
  if (!f || created) return;  // the first arrival only starts the clock: its bytes came before it
  f->bytes += bytes;
  f->last_ns = std::max(f->last_ns, now_ns);
}

double DispersionMeter::take_Bps() {
  while (open_.size() > 1) close_oldest();
  if (samples_.empty()) return 0;
  auto mid = samples_.begin() + static_cast<std::ptrdiff_t>(samples_.size() / 2);
  std::nth_element(samples_.begin(), mid, samples_.end());
  const double median = *mid;
  samples_.clear();
  return median;
}

void DispersionMeter::reset() {
  open_.clear();
  samples_.clear();
  closed_up_to_ = 0;
}

}  // namespace fovea::protocol
