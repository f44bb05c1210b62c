#pragma once
// Splitting per-pixel and per-surfel loops of the live map into a few contiguous chunks (fusion/
// only), run on the process-wide worker pool (fovea/common/parallel.hpp): no threads are started per
// loop, and the caller works on its own chunks too.
#include <algorithm>
#include <cstddef>

#include "fovea/common/parallel.hpp"

namespace fovea::server::fusion::detail {

/// Runs fn(chunk, begin, end) over [0, n) split into `threads` contiguous chunks, chunk in
/// [0, threads), each exactly once (possibly on the same thread one after the other, so per-chunk
/// scratch indexed by `chunk` is safe; chunks must not wait for each other); one chunk when
/// n < min_n. fn must not throw.
template <typename Fn>
void parallel_chunks(int threads, std::size_t n, Fn&& fn, std::size_t min_n = 16) {
  if (threads <= 1 || n < min_n) {
    fn(0, std::size_t{0}, n);
    return;
  }
  const std::size_t t = static_cast<std::size_t>(threads);
  const std::size_t chunk = (n + t - 1) / t;
  shared_pool().parallel_for(t, [&](std::size_t i) {
    const std::size_t b = std::min(n, i * chunk), e = std::min(n, (i + 1) * chunk);
    if (b < e) fn(static_cast<int>(i), b, e);
  });
}

/// parallel_chunks without the chunk number: fn(begin, end).
template <typename Fn>
void parallel_for(int threads, std::size_t n, Fn&& fn, std::size_t min_n = 16) {
  parallel_chunks(threads, n, [&fn](int, std::size_t b, std::size_t e) { fn(b, e); }, min_n);
}

}  // namespace fovea::server::fusion::detail
