#pragma once
// Splitting per-pixel and per-surfel loops of the live map over a few threads (fusion/ only).
#include <algorithm>
#include <cstddef>
#include <thread>
#include <vector>

namespace fovea::server::fusion::detail {

/// Runs fn(begin, end) over [0, n) split into `threads` contiguous chunks (the caller's thread
/// takes the first chunk); one chunk when n < min_n. fn must not throw.
template <typename Fn>
void parallel_for(int threads, std::size_t n, Fn&& fn, std::size_t min_n = 16) {
  if (threads <= 1 || n < min_n) {
    fn(std::size_t{0}, n);
    return;
  }
  std::vector<std::thread> workers;
  const std::size_t t = static_cast<std::size_t>(threads);
  const std::size_t chunk = (n + t - 1) / t;
  for (std::size_t i = 1; i < t; ++i) {
    const std::size_t b = std::min(n, i * chunk), e = std::min(n, (i + 1) * chunk);
    if (b < e) workers.emplace_back([&fn, b, e] { fn(b, e); });
  }
  fn(std::size_t{0}, std::min(n, chunk));
  for (auto& w : workers) w.join();
}

/// parallel_for with the thread's number: fn(thread, begin, end), thread in [0, threads).
template <typename Fn>
void parallel_chunks(int threads, std::size_t n, Fn&& fn, std::size_t min_n = 16) {
  if (threads <= 1 || n < min_n) {
    fn(0, std::size_t{0}, n);
    return;
  }
  std::vector<std::thread> workers;
  const std::size_t t = static_cast<std::size_t>(threads);
  const std::size_t chunk = (n + t - 1) / t;
  for (std::size_t i = 1; i < t; ++i) {
    const std::size_t b = std::min(n, i * chunk), e = std::min(n, (i + 1) * chunk);
    if (b < e) workers.emplace_back([&fn, i, b, e] { fn(static_cast<int>(i), b, e); });
  }
  fn(0, std::size_t{0}, std::min(n, chunk));
  for (auto& w : workers) w.join();
}

}  // namespace fovea::server::fusion::detail
