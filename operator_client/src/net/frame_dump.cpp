// Frame dumps on their own thread. See frame_dump.hpp.
#include "frame_dump.hpp"

#include <spdlog/spdlog.h>

#include <filesystem>

#include "fovea/client/handoff/frame_export.hpp"
#include "fovea/common/cloud_io.hpp"
#include "fovea/common/error.hpp"

namespace fovea::client::net {

FrameDumper::FrameDumper(std::string dir, std::string format, unsigned every, const std::string& where)
    : dir_(std::move(dir)), format_(std::move(format)), every_(std::max(every, 1u)) {
  std::error_code ec;
  std::filesystem::create_directories(dir_, ec);
  if (ec || !std::filesystem::is_directory(dir_)) throw_input_error(where, "cannot create dump directory '" + dir_ + "'");
  thread_ = std::thread([this] { run(); });
}

FrameDumper::~FrameDumper() {
  {
    std::lock_guard lk(m_);
    stop_ = true;
  }
  cv_.notify_one();
  thread_.join();
  if (skipped_) spdlog::warn("frame dumps: {} skipped (the disk was slower than the stream)", skipped_);
}

void FrameDumper::offer(const AssembledFrame& f) {
  if (offered_++ % every_ != 0) return;
  {
    std::lock_guard lk(m_);
    if (queue_.size() >= kMaxQueued) {
      ++skipped_;
      return;
    }
    queue_.push_back(f);
  }
  cv_.notify_one();
}

std::uint64_t FrameDumper::written() const {
  std::lock_guard lk(m_);
  return written_;
}
std::uint64_t FrameDumper::skipped() const {
  std::lock_guard lk(m_);
  return skipped_;
}

void FrameDumper::run() {
  std::unique_lock lk(m_);
  for (;;) {
    cv_.wait(lk, [this] { return stop_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stopping, everything written
    AssembledFrame f = std::move(queue_.front());
    queue_.pop_front();
    lk.unlock();
    try {
      write(f);
    } catch (const std::exception& e) {  // a full disk ends the dumps' usefulness, not the stream
      spdlog::warn("frame dump of frame {}: {}", f.frame_id, e.what());
    }
    lk.lock();
    ++written_;
  }
}

void FrameDumper::write(const AssembledFrame& f) {
  const std::string stem = dir_ + "/frame_" + std::to_string(f.frame_id);
  if (format_ == "ply") {
    handoff::write_frame_ply(stem + ".ply", f);
    return;
  }
  Cloud all;
  for (const auto& reg : f.regions)
    if (reg) all.insert(all.end(), reg->points.begin(), reg->points.end());
  save_pcd(stem + ".pcd", all);
}

}  // namespace fovea::client::net
