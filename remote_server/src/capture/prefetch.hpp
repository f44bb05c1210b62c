#pragma once
// Read-ahead for the dataset readers: decodes the next frames on worker threads (image decoding is
// what limits a reader) and hands them out in order. Internal to fovea_server_core.
#include <algorithm>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include "fovea/server/capture/frame.hpp"

namespace fovea::server::capture::detail {

class Prefetcher {
 public:
  /// Loads frame `pos` into `out`; called from several threads at once, may throw.
  using Load = std::function<void(std::size_t pos, Frame& out)>;

  /// `count` frames; `threads` ≤ 1 loads on the caller's thread inside next() (no workers).
  Prefetcher(std::size_t count, int threads, Load load) : count_(count), load_(std::move(load)) {
    if (threads > 1) {
      slots_.resize(static_cast<std::size_t>(threads) * 2);
      for (int i = 0; i < threads; ++i) workers_.emplace_back([this] { work(); });
    }
  }
  ~Prefetcher() { stop(); }
  Prefetcher(const Prefetcher&) = delete;
  Prefetcher& operator=(const Prefetcher&) = delete;

  /// The next frame in order; false at the end. A load's exception is rethrown for its frame, and
  /// the frame after it comes next.
  bool next(Frame& out) {
    if (workers_.empty()) {
      if (cursor_ >= count_) return false;
      load_(cursor_++, out);
      return true;
    }
    std::unique_lock<std::mutex> lk(mu_);
    if (cursor_ >= count_) return false;
    const std::size_t pos = cursor_++;
    Slot& s = slots_[pos % slots_.size()];
    cv_.notify_all();
    done_cv_.wait(lk, [&] { return s.state == Slot::kReady && s.pos == pos; });
    std::swap(out, s.frame);
    std::exception_ptr e = s.error;
    s.error = nullptr;
    s.state = Slot::kFree;
    lk.unlock();
    cv_.notify_all();
    if (e) std::rethrow_exception(e);
    return true;
  }

  /// Passes over the next `n` frames (fewer at the end); returns how many. Frames not loaded yet
  /// are never loaded, loaded ones are dropped, one being loaded is dropped when it is done.
  std::size_t skip(std::size_t n) {
    std::unique_lock<std::mutex> lk(mu_, std::defer_lock);
    if (!workers_.empty()) lk.lock();
    const std::size_t k = std::min(n, count_ - std::min(count_, cursor_));
    cursor_ += k;
    if (workers_.empty()) return k;
    // Nobody waits in next() (one caller): every frame before the old cursor has been handed out.
    skip_end_ = cursor_;
    next_to_load_ = std::max(next_to_load_, cursor_);
    for (Slot& s : slots_)
      if (s.state == Slot::kReady && s.pos < cursor_) {
        s.state = Slot::kFree;
        s.error = nullptr;
      }
    lk.unlock();
    cv_.notify_all();
    return k;
  }

  /// Back to frame 0.
  void rewind() {
    if (workers_.empty()) {
      cursor_ = 0;
      return;
    }
    std::unique_lock<std::mutex> lk(mu_);
    ++generation_;
    done_cv_.wait(lk, [&] { return busy_ == 0; });
    for (Slot& s : slots_) {
      s.state = Slot::kFree;
      s.error = nullptr;
    }
    cursor_ = 0;
    next_to_load_ = 0;
    skip_end_ = 0;
    lk.unlock();
    cv_.notify_all();
  }

 private:
  struct Slot {
    enum State { kFree, kLoading, kReady } state = kFree;
    std::size_t pos = 0;
    Frame frame;
    std::exception_ptr error;
  };

  void work() {
    std::unique_lock<std::mutex> lk(mu_);
    for (;;) {
      cv_.wait(lk, [&] {
        return stop_ || (next_to_load_ < count_ && next_to_load_ < cursor_ + slots_.size() &&
                         slots_[next_to_load_ % slots_.size()].state == Slot::kFree);
      });
      if (stop_) return;
      const std::size_t pos = next_to_load_++;
      const std::uint64_t gen = generation_;
      Slot& s = slots_[pos % slots_.size()];
      s.state = Slot::kLoading;
      s.pos = pos;
      ++busy_;
      lk.unlock();
      std::exception_ptr e;
      try {
        load_(pos, s.frame);
      } catch (...) {
        e = std::current_exception();
      }
      lk.lock();
      --busy_;
      if (gen == generation_ && pos >= skip_end_) {
        s.error = e;
        s.state = Slot::kReady;
      } else {
        s.state = Slot::kFree;  // loaded before a rewind or passed over by skip(): dropped
        cv_.notify_all();
      }
      done_cv_.notify_all();
    }
  }

  void stop() {
    {
      std::lock_guard<std::mutex> lk(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : workers_) t.join();
    workers_.clear();
  }

  std::size_t count_;
  Load load_;
  std::vector<Slot> slots_;
  std::vector<std::thread> workers_;
  std::mutex mu_;
  std::condition_variable cv_, done_cv_;
  std::size_t cursor_ = 0, next_to_load_ = 0;
  std::size_t skip_end_ = 0;  ///< frames before it that are still loading were passed over by skip()
  std::uint64_t generation_ = 0;
  int busy_ = 0;
  bool stop_ = false;
};

}  // namespace fovea::server::capture::detail
