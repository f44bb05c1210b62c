#pragma once
// Parallel loops whose threads belong to the caller: the injected executor of the CPU-heavy stages
// (the `fovea` codec's sort, chunk coding and decoding). A stage says how many independent tasks it
// has; the ParallelFor it was given decides where they run, so a server that already encodes N
// regions on its own pool does not start more threads inside each encode.
//
// Owns: the ParallelFor contract, the serial executor, WorkerPool (a small pool whose callers work
// too) and parallel_for_on() (the same over any executor that can post a task, e.g. an
// asio::thread_pool).
// Contract: parallel(n, body) calls body(i) exactly once for every i in [0, n), possibly
// concurrently and in any order, and returns when every call has returned. If a body throws, the
// first exception is rethrown in the caller once no call is running (tasks not yet started may then
// be skipped). Bodies must not wait for each other (an executor may run them one after the other on
// the calling thread).
// Thread-safety: every function here may be called from any thread, concurrently and nested; the
// caller always takes part in its own loop, so a loop never waits for a task queued behind it (no
// deadlock when the pool's threads are all busy, or are themselves the callers).
#include <cstddef>
#include <functional>
#include <memory>

namespace fovea {

using ParallelBody = std::function<void(std::size_t)>;
using ParallelFor = std::function<void(std::size_t n, const ParallelBody& body)>;

/// Runs the tasks one after the other on the calling thread.
ParallelFor serial_for();

/// `threads` worker threads (0: none, every loop serial) sharing the tasks with the calling thread.
class WorkerPool {
 public:
  explicit WorkerPool(unsigned threads);
  ~WorkerPool();  ///< finishes the queued helpers and joins the workers
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  unsigned threads() const;
  void parallel_for(std::size_t n, const ParallelBody& body);
  /// A ParallelFor running on this pool (which must outlive it).
  ParallelFor executor();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The process-wide pool: hardware_concurrency() - 1 workers (at least 1), started on first use.
/// Callers add themselves, so at most hardware_concurrency() + (concurrent callers - 1) threads run.
WorkerPool& shared_pool();

/// A ParallelFor over any executor: `post(task)` queues task() to run later on some thread; up to
/// `helpers` tasks are posted a loop, the caller runs its share (and the tasks no helper took).
ParallelFor parallel_for_on(std::function<void(std::function<void()>)> post, unsigned helpers);

/// `parallel` if it is set, else the shared pool.
inline const ParallelFor& or_shared_pool(const ParallelFor& parallel) {
  static const ParallelFor shared = shared_pool().executor();
  return parallel ? parallel : shared;
}

}  // namespace fovea
