// The injected executors of fovea/common/parallel.hpp: every task runs once, on several threads
// when a pool has them, the caller's exception comes back, nested loops and a pool whose threads
// are all blocked finish (the caller does the work), and an asio-like post() executor.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

#include "fovea/common/parallel.hpp"

namespace fovea {
namespace {

void expect_each_once(const ParallelFor& parallel, std::size_t n) {
  std::vector<std::atomic<int>> hits(n);
  parallel(n, [&](std::size_t i) { hits[i].fetch_add(1); });
  for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(hits[i].load(), 1) << "task " << i << " of " << n;
}

TEST(Parallel, EveryTaskRunsExactlyOnce) {
  WorkerPool pool(3);
  for (const ParallelFor& p : {serial_for(), pool.executor(), shared_pool().executor()})
    for (std::size_t n : {0u, 1u, 2u, 5u, 1000u}) expect_each_once(p, n);
}

TEST(Parallel, APoolRunsTasksOnSeveralThreads) {
  WorkerPool pool(2);
  std::mutex m;
  std::set<std::thread::id> ids;
  std::atomic<int> waiting{0};
  pool.parallel_for(3, [&](std::size_t) {
    // Each task waits (bounded) until all three are running at once: three threads took part.
    waiting.fetch_add(1);
    for (int k = 0; k < 2000 && waiting.load() < 3; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    std::lock_guard lk(m);
    ids.insert(std::this_thread::get_id());
  });
  EXPECT_EQ(ids.size(), 3u);
  EXPECT_TRUE(ids.count(std::this_thread::get_id())) << "the caller works too";
}

TEST(Parallel, SerialRunsOnTheCaller) {
  std::set<std::thread::id> ids;
  serial_for()(10, [&](std::size_t) { ids.insert(std::this_thread::get_id()); });
  EXPECT_EQ(ids, std::set<std::thread::id>{std::this_thread::get_id()});
}

TEST(Parallel, TheFirstExceptionReachesTheCallerAfterTheOthersFinish) {
  WorkerPool pool(2);
  std::atomic<int> done{0};
  EXPECT_THROW(pool.parallel_for(50,
                                 [&](std::size_t i) {
                                   if (i == 7) throw std::runtime_error("task 7");
                                   std::this_thread::sleep_for(std::chrono::microseconds(200));
                                   done.fetch_add(1);
                                 }),
               std::runtime_error);
  const int after = done.load();
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(done.load(), after) << "no task of the loop runs after it returned";
  expect_each_once(pool.executor(), 100);  // the pool still works
}

TEST(Parallel, NestedLoopsAndABusyPoolFinish) {
  WorkerPool pool(2);
  std::atomic<int> inner{0};
  pool.parallel_for(4, [&](std::size_t) { pool.parallel_for(8, [&](std::size_t) { inner.fetch_add(1); }); });
  EXPECT_EQ(inner.load(), 32);
  // Both workers blocked until the loop below is over: the caller runs all of its tasks itself.
  std::promise<void> release;
  std::shared_future<void> gate = release.get_future().share();
  std::thread blockers([&] { pool.parallel_for(3, [&](std::size_t i) { if (i) gate.wait(); }); });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  expect_each_once(pool.executor(), 16);
  release.set_value();
  blockers.join();
}

TEST(Parallel, OnAnyExecutorThatPosts) {
  // A stand-in for asio::post(pool, task): tasks queued, run by one thread of the "pool".
  std::mutex m;
  std::vector<std::function<void()>> queue;
  std::atomic<int> posted{0};
  const ParallelFor p = parallel_for_on(
      [&](std::function<void()> task) {
        posted.fetch_add(1);
        std::lock_guard lk(m);
        queue.push_back(std::move(task));
      },
      3);
  expect_each_once(p, 100);
  EXPECT_EQ(posted.load(), 3) << "at most `helpers` tasks a loop";
  // Helpers that run after the loop returned find nothing left and return.
  for (auto& t : queue) t();
  expect_each_once(p, 1);  // one task: run inline, nothing posted
  EXPECT_EQ(posted.load(), 3);
}

}  // namespace
}  // namespace fovea
