#include "fovea/client/sync_buffer.hpp"

namespace fovea::client {

std::vector<AssembledFrame> SyncBuffer::add(std::shared_ptr<const DecodedRegion> r, std::int64_t now_ns) {
  std::vector<AssembledFrame> out;
  auto& newest = newest_on_region_[r->index];
  if (r->frame_id < newest) ++c_.out_of_order_chunks;
  newest = std::max(newest, r->frame_id);

  const auto key = std::make_pair(r->count, r->index);
  auto& prev = previous_[key];
  if (!prev || prev->frame_id < r->frame_id) prev = r;

  Pending* p = slot(r->frame_id, r->index, r->count, now_ns);
  if (!p) return out;
  if (!p->stamped) {
    p->capture_time_ns = r->capture_time_ns;
    p->gaze_sequence = r->gaze_sequence;
    p->stamped = true;
  }
  if (!p->regions[r->index]) ++p->have;
  p->regions[r->index] = r;
  complete_or_bound(r->frame_id, *p, out);
  return out;
}

std::vector<AssembledFrame> SyncBuffer::add_unchanged(const UnchangedRegion& u, std::int64_t now_ns) {
  std::vector<AssembledFrame> out;
  auto& newest = newest_on_region_[u.index];
  if (u.frame_id < newest) ++c_.out_of_order_chunks;
  newest = std::max(newest, u.frame_id);
  Pending* p = slot(u.frame_id, u.index, u.count, now_ns);
  if (!p) return out;
  p->capture_time_ns = u.capture_time_ns;
  p->gaze_sequence = u.gaze_sequence;
  p->stamped = true;
  if (p->regions[u.index]) return out;  // a region already there (a repeated record): keep it
  const auto it = previous_.find({u.count, u.index});
  ++p->have;
  if (it != previous_.end() && it->second->frame_id == u.since_frame_id) {
    p->regions[u.index] = it->second;
    ++p->reused;
  } else {
    ++p->unresolved;  // shown from the newest copy (if any) at release, and not complete
    ++c_.reuse_misses;
  }
  complete_or_bound(u.frame_id, *p, out);
  return out;
}

SyncBuffer::Pending* SyncBuffer::slot(std::uint64_t frame_id, std::uint8_t index, std::uint8_t count, std::int64_t now_ns) {
  if (frame_id <= last_released_) {
    ++c_.late_chunks;
    return nullptr;
  }
  Pending& p = pending_[frame_id];
  if (p.regions.empty()) {
    p.regions.resize(count);
    p.first_arrival_ns = now_ns;
  }
  if (index >= p.regions.size()) return nullptr;  // inconsistent region count for this frame: ignore
  return &p;
}

void SyncBuffer::complete_or_bound(std::uint64_t frame_id, Pending& p, std::vector<AssembledFrame>& out) {
  if (p.have == p.regions.size()) {
    release_through(frame_id, p.unresolved == 0, out);
  } else if (pending_.size() > cfg_.max_pending) {
    release_through(pending_.begin()->first, false, out);
  }
}

void SyncBuffer::reset_session() {
  pending_.clear();
  last_released_ = 0;
  newest_on_region_.clear();
  previous_.clear();
}

std::vector<AssembledFrame> SyncBuffer::poll(std::int64_t now_ns) {
  std::vector<AssembledFrame> out;
  const auto deadline = static_cast<std::int64_t>(cfg_.deadline_ms * 1e6);
  // The newest frame past its deadline is shown; older pending ones are superseded by it.
  std::uint64_t due = 0;
  for (const auto& [id, p] : pending_)
    if (now_ns - p.first_arrival_ns >= deadline) due = id;
  if (due) release_through(due, false, out);
  return out;
}

void SyncBuffer::release_through(std::uint64_t id, bool complete_last, std::vector<AssembledFrame>& out) {
  // Frames older than the one released are never shown: latest wins.
  while (!pending_.empty() && pending_.begin()->first < id) pending_.erase(pending_.begin());
  auto it = pending_.find(id);
  if (it == pending_.end()) return;
  out.push_back(release(id, it->second, complete_last));
  pending_.erase(it);
}

AssembledFrame SyncBuffer::release(std::uint64_t id, Pending& p, bool complete) {
  AssembledFrame f;
  f.frame_id = id;
  f.complete = complete;
  f.first_arrival_ns = p.first_arrival_ns;
  f.regions = p.regions;
  f.reused = p.reused;
  for (std::size_t k = 0; k < f.regions.size(); ++k) {
    if (f.regions[k]) continue;
    const auto it = previous_.find({static_cast<std::uint8_t>(f.regions.size()), static_cast<std::uint8_t>(k)});
    if (it != previous_.end() && it->second->frame_id < id) {
      f.regions[k] = it->second;
      ++f.filled_from_previous;
    } else {
      ++f.missing;
    }
  }
  f.capture_time_ns = p.capture_time_ns;
  f.gaze_sequence = p.gaze_sequence;
  // Every frame id between two released frames is a frame never shown: superseded in assembly, or
  // dropped whole by the server's latest-wins streams.
  if (last_released_ && id > last_released_ + 1) c_.dropped_frames += id - last_released_ - 1;
  last_released_ = id;
  ++c_.frames_released;
  if (complete) ++c_.frames_complete;
  c_.filled_regions += f.filled_from_previous;
  c_.reused_regions += f.reused;
  return f;
}

}  // namespace fovea::client
