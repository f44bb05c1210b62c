#pragma once
// Splitting per-pixel and per-surfel loops of the live map into a few contiguous chunks (fusion/
// only), run on the process-wide worker pool (fovea/common/parallel.hpp): no threads are started per
// loop, and the caller works on its own chunks too.
#include <algorithm>
#include <cstddef>
#include <utility>
#include <vector>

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

/// Runs fn(slot, row) once for every row in [0, rows) on `threads` bands of contiguous rows, for work
/// where row v reads and writes the data of rows v − a … v + b, with gap = a + b. Each band but the
/// last leaves out its last `gap` rows, so no two bands touch the same rows' data; those rows run
/// afterwards on the calling thread in band order with slot == threads (a band's own rows have slot
/// = its number). So the result does not depend on which thread runs first. fn must not throw.
template <typename Fn>
void parallel_bands(int threads, std::size_t rows, std::size_t gap, Fn&& fn) {
  const std::size_t t = static_cast<std::size_t>(std::max(threads, 1));
  std::vector<std::pair<std::size_t, std::size_t>> left(t, {0, 0});  // per band: its left-out rows
  parallel_chunks(threads, rows, [&](int ti, std::size_t b, std::size_t e) {
    const std::size_t end = e == rows ? e : std::max(b, e - std::min(e, gap));
    for (std::size_t v = b; v < end; ++v) fn(ti, v);
    left[static_cast<std::size_t>(ti)] = {end, e};
  });
  for (const auto& [b, e] : left)
    for (std::size_t v = b; v < e; ++v) fn(static_cast<int>(t), v);
}

/// Two passes over [0, rows) in one sweep: first(row) is row-local (reads and writes only its row's
/// data), second(slot, row) reads first's results on rows v − 1 … v + 1 and reads and writes the data
/// of those rows (parallel_bands with gap 2). Each band runs first on rows [b − 1, e − 1) (the first
/// band from 0, the last to `rows`) just ahead of second on its own rows, so what second needs is
/// still in cache; the rows second leaves out run afterwards as in parallel_bands. The same result
/// as first on every row, then parallel_bands(threads, rows, 2, second). fn must not throw.
template <typename First, typename Second>
void parallel_bands_after(int threads, std::size_t rows, First&& first, Second&& second) {
  constexpr std::size_t gap = 2;
  const std::size_t t = static_cast<std::size_t>(std::max(threads, 1));
  std::vector<std::pair<std::size_t, std::size_t>> left(t, {0, 0});
  parallel_chunks(threads, rows, [&](int ti, std::size_t b, std::size_t e) {
    const std::size_t first_end = e == rows ? e : e - 1;
    std::size_t f = b == 0 ? 0 : b - 1;
    const std::size_t end = e == rows ? e : std::max(b, e - std::min(e, gap));
    for (std::size_t v = b; v < end; ++v) {
      for (; f < std::min(v + 2, first_end); ++f) first(f);
      second(ti, v);
    }
    for (; f < first_end; ++f) first(f);
    left[static_cast<std::size_t>(ti)] = {end, e};
  });
  for (const auto& [b, e] : left)
    for (std::size_t v = b; v < e; ++v) second(static_cast<int>(t), v);
}

/// parallel_chunks without the chunk number: fn(begin, end).
template <typename Fn>
void parallel_for(int threads, std::size_t n, Fn&& fn, std::size_t min_n = 16) {
  parallel_chunks(threads, n, [&fn](int, std::size_t b, std::size_t e) { fn(b, e); }, min_n);
}

}  // namespace fovea::server::fusion::detail
