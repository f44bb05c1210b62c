// Parallel loops on the caller's executor; see fovea/common/parallel.hpp for the contract.
// A loop is a Batch: tasks are claimed from an atomic counter by the caller and by the helpers it
// posted; a helper that starts after every task was claimed returns at once, so the caller waits
// only for tasks that are running, never for a helper still queued behind other work.
#include "fovea/common/parallel.hpp"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <deque>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace fovea {

namespace {

using Post = std::function<void(std::function<void()>)>;

struct Batch {
  Batch(const ParallelBody& b, std::size_t count) : body(&b), n(count) {}
  const ParallelBody* body;  ///< valid while a task is unfinished (the caller waits for them)
  const std::size_t n;
  std::atomic<std::size_t> next{0}, done{0};
  std::mutex mutex;
  std::condition_variable finished;
  std::exception_ptr error;  ///< the first exception, under mutex

  void work() {
    for (std::size_t i; (i = next.fetch_add(1, std::memory_order_relaxed)) < n;) {
      try {
        (*body)(i);
      } catch (...) {
        std::lock_guard lk(mutex);
        if (!error) error = std::current_exception();
      }
      if (done.fetch_add(1, std::memory_order_acq_rel) + 1 == n) {
        std::lock_guard lk(mutex);
        finished.notify_all();
      }
    }
  }
  void wait() {
    std::unique_lock lk(mutex);
    finished.wait(lk, [this] { return done.load(std::memory_order_acquire) == n; });
    if (error) std::rethrow_exception(error);
  }
};

void run_loop(std::size_t n, const ParallelBody& body, unsigned helpers, const Post& post) {
  if (n == 0) return;
  if (n == 1 || helpers == 0) {
    for (std::size_t i = 0; i < n; ++i) body(i);
    return;
  }
  auto batch = std::make_shared<Batch>(body, n);
  const std::size_t posted = std::min<std::size_t>(helpers, n - 1);
  for (std::size_t k = 0; k < posted; ++k) post([batch] { batch->work(); });
  batch->work();
  batch->wait();
}

}  // namespace

ParallelFor serial_for() {
  return [](std::size_t n, const ParallelBody& body) {
    for (std::size_t i = 0; i < n; ++i) body(i);
  };
}

struct WorkerPool::Impl {
  std::mutex mutex;
  std::condition_variable ready;
  std::deque<std::function<void()>> queue;
  bool stop = false;
  std::vector<std::thread> workers;
  Post post;

  explicit Impl(unsigned threads) {
    post = [this](std::function<void()> task) {
      {
        std::lock_guard lk(mutex);
        queue.push_back(std::move(task));
      }
      ready.notify_one();
    };
    workers.reserve(threads);
    for (unsigned t = 0; t < threads; ++t) workers.emplace_back([this] { run(); });
  }
  ~Impl() {
    {
      std::lock_guard lk(mutex);
      stop = true;
    }
    ready.notify_all();
    for (auto& w : workers) w.join();
  }
  void run() {
    for (;;) {
      std::function<void()> task;
      {
        std::unique_lock lk(mutex);
        ready.wait(lk, [this] { return stop || !queue.empty(); });
        if (queue.empty()) return;  // stopping, and nothing left
        task = std::move(queue.front());
        queue.pop_front();
      }
      task();  // a Batch helper: it never throws (bodies' exceptions go to the caller)
    }
  }
};

WorkerPool::WorkerPool(unsigned threads) : impl_(std::make_unique<Impl>(threads)) {}
WorkerPool::~WorkerPool() = default;

unsigned WorkerPool::threads() const { return static_cast<unsigned>(impl_->workers.size()); }

void WorkerPool::parallel_for(std::size_t n, const ParallelBody& body) { run_loop(n, body, threads(), impl_->post); }

ParallelFor WorkerPool::executor() {
  return [this](std::size_t n, const ParallelBody& body) { parallel_for(n, body); };
}

WorkerPool& shared_pool() {
  static WorkerPool pool(std::max(1u, std::thread::hardware_concurrency()) > 1 ? std::thread::hardware_concurrency() - 1 : 1);
  return pool;
}

ParallelFor parallel_for_on(std::function<void(std::function<void()>)> post, unsigned helpers) {
  return [post = std::move(post), helpers](std::size_t n, const ParallelBody& body) { run_loop(n, body, helpers, post); };
}

}  // namespace fovea
