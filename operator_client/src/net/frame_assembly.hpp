#pragma once
// Frame assembly of the operator client: region chunks in (from every region stream), whole frames
// out. The one place that decides what a frame is: chunks are decoded in parallel on the decoder
// pool, the decoded regions go through the SyncBuffer (sync_buffer.hpp: by frame id, released when
// complete or at the deadline, a late region filled with its previous version), and every released
// frame is handed to `on_frame` on the io thread. A region record that repeats an earlier one
// (rate control's "unchanged since frame N") belongs here too.
// Bounded: beyond kMaxDecoding chunks at the decoders a chunk is dropped (counted), so a stream that
// outruns the decoders cannot queue without bound. A new session (reconnect) forgets the frames in
// assembly; chunks of the previous session still at the decoders are discarded when they come back.
// Threads: add_chunk / poll / new_session on the io thread; decoding on the pool; callbacks on the
// io thread.
#include <utility>  // Boost 1.74's awaitable.hpp uses std::exchange without including it
#include <boost/asio/io_context.hpp>
#include <boost/asio/thread_pool.hpp>
#include <atomic>
#include <functional>
#include <memory>
#include <set>
#include <vector>

#include "fovea/client/sync_buffer.hpp"
#include "fovea/common/protocol/messages.hpp"

namespace fovea::client::net {

class FrameAssembly {
 public:
  static constexpr int kMaxDecoding = 64;

  FrameAssembly(boost::asio::io_context& ioc, unsigned decode_threads, SyncConfig sync);
  ~FrameAssembly();

  /// A frame released by the sync buffer (io thread).
  std::function<void(const AssembledFrame&)> on_frame;
  /// A region decoded and accepted (io thread), before its frame is released: for statistics.
  std::function<void(const DecodedRegion&)> on_region;

  /// One chunk read from a region stream (`wire_bytes` with its header), io thread.
  void add_chunk(protocol::RegionChunk&& chunk, std::size_t wire_bytes);
  /// A region record "unchanged since frame N" (rate control), io thread: the region decoded at
  /// frame N stands for this frame. If frame N's chunk of that region is still at the decoders, the
  /// record waits for it.
  void add_unchanged(const protocol::RegionUnchanged& u);
  /// Releases the frames whose deadline passed.
  void poll(std::int64_t now_ns);
  /// A new session: frame ids restart, the frames in assembly and the regions at the decoders are
  /// the previous session's.
  void new_session();

  const SyncCounters& counters() const { return sync_.counters(); }
  std::uint64_t decode_dropped() const { return decode_dropped_.load(); }
  /// Waits for the decoders to finish what they have (after the io thread stopped).
  void wait() { decoders_.wait(); }
  void join() { decoders_.join(); }

 private:
  void on_decoded(std::shared_ptr<const DecodedRegion> r, std::uint64_t session);
  /// A chunk left the decoders (decoded or not): records waiting for it go on.
  void decode_done(std::uint8_t index, std::uint64_t frame_id);
  void resolve(const UnchangedRegion& u);

  boost::asio::io_context& ioc_;
  boost::asio::thread_pool decoders_;
  SyncBuffer sync_;
  std::uint64_t session_ = 0;  // io thread
  std::multiset<std::pair<std::uint8_t, std::uint64_t>> at_decoders_;  // (region, frame), io thread
  std::vector<UnchangedRegion> waiting_;  // records whose chunk is at the decoders, io thread
  std::atomic<int> decoding_{0};
  std::atomic<std::uint64_t> decode_dropped_{0};
};

}  // namespace fovea::client::net
