#pragma once
// Frame dumps (output.dump_pcd_dir): every dump_every-th released frame written as PCD (XYZRGB) or
// PLY (XYZRGB + region index), on a writer thread of its own so that the disk never stalls the
// io thread. The frame is kept by its shared regions (no copy of the points). Bounded: while
// kMaxQueued dumps wait, further ones are skipped (counted, reported at exit).
// Thread-safe: offer() from the io thread, writing on the dump thread; the destructor writes what
// is queued, then joins.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <mutex>
#include <string>
#include <thread>

#include "fovea/client/sync_buffer.hpp"

namespace fovea::client::net {

class FrameDumper {
 public:
  static constexpr std::size_t kMaxQueued = 4;
  /// Creates `dir` (throws InputError naming `where` when it cannot).
  FrameDumper(std::string dir, std::string format, unsigned every, const std::string& where);
  ~FrameDumper();
  FrameDumper(const FrameDumper&) = delete;
  FrameDumper& operator=(const FrameDumper&) = delete;

  /// A released frame; queued for writing when it is an every-th one.
  void offer(const AssembledFrame& f);
  std::uint64_t written() const;
  std::uint64_t skipped() const;

 private:
  void run();
  void write(const AssembledFrame& f);

  std::string dir_, format_;
  unsigned every_;
  std::uint64_t offered_ = 0;
  mutable std::mutex m_;
  std::condition_variable cv_;
  std::deque<AssembledFrame> queue_;
  bool stop_ = false;
  std::uint64_t written_ = 0, skipped_ = 0;
  std::thread thread_;
};

}  // namespace fovea::client::net
