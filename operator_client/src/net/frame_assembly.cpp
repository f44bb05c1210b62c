// Region chunks → decoded regions → assembled frames. See frame_assembly.hpp.
#include "frame_assembly.hpp"

#include <spdlog/spdlog.h>

#include <boost/asio/post.hpp>
#include <chrono>

#include "fovea/common/codec/codec.hpp"

namespace fovea::client::net {

namespace asio = boost::asio;

namespace {
std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}
}  // namespace

FrameAssembly::FrameAssembly(asio::io_context& ioc, unsigned decode_threads, SyncConfig sync)
    : ioc_(ioc), decoders_(decode_threads), sync_(sync) {}

FrameAssembly::~FrameAssembly() { decoders_.join(); }

void FrameAssembly::add_chunk(protocol::RegionChunk&& chunk, std::size_t wire_bytes) {
  if (decoding_.load() >= kMaxDecoding) {
    ++decode_dropped_;
    return;
  }
  ++decoding_;
  at_decoders_.insert({chunk.region_index, chunk.frame_id});
  auto region = std::make_shared<DecodedRegion>();
  region->frame_id = chunk.frame_id;
  region->index = chunk.region_index;
  region->count = chunk.region_count;
  region->capture_time_ns = chunk.capture_time_ns;
  region->gaze_sequence = chunk.gaze_sequence;
  region->voxel_size_m = chunk.voxel_size_m;
  region->wire_bytes = wire_bytes;
  region->arrival_ns = now_ns();
  asio::post(decoders_, [this, region, session = session_, data = std::move(chunk.data), limit = chunk.point_count]() mutable {
    struct Done {
      std::atomic<int>& n;
      ~Done() { --n; }
    } done{decoding_};
    const auto t0 = std::chrono::steady_clock::now();
    codec::DecodeResult d;
    try {  // the decoder thread's error boundary: a chunk that breaks the codec is one bad chunk
      d = codec::decode(data, codec::DecodeLimits{std::max<std::uint32_t>(limit, 1)});
    } catch (const std::exception& e) {
      d.ok = false;
      d.error = e.what();
    }
    region->decode_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (!d.ok) {
      asio::post(ioc_, [this, e = d.error, i = region->index, id = region->frame_id, session] {
        spdlog::warn("region {}: undecodable chunk: {}", i, e);
        if (session == session_) decode_done(i, id);
      });
      return;
    }
    region->points = std::move(d.points);
    asio::post(ioc_, [this, region, session] { on_decoded(region, session); });
  });
}

void FrameAssembly::on_decoded(std::shared_ptr<const DecodedRegion> r, std::uint64_t session) {
  if (session != session_) return;  // a region of the previous session
  if (on_region) on_region(*r);
  const std::uint8_t index = r->index;
  const std::uint64_t id = r->frame_id;
  for (const auto& f : sync_.add(std::move(r), now_ns()))
    if (on_frame) on_frame(f);
  decode_done(index, id);
}

void FrameAssembly::add_unchanged(const protocol::RegionUnchanged& u) {
  const UnchangedRegion r{u.frame_id, u.region_index, u.region_count, u.since_frame_id, u.capture_time_ns, u.gaze_sequence};
  if (at_decoders_.count({u.region_index, u.since_frame_id})) {
    if (waiting_.size() < kMaxDecoding) waiting_.push_back(r);  // bounded as the decoders are
    return;
  }
  resolve(r);
}

void FrameAssembly::decode_done(std::uint8_t index, std::uint64_t frame_id) {
  if (const auto it = at_decoders_.find({index, frame_id}); it != at_decoders_.end()) at_decoders_.erase(it);
  if (at_decoders_.count({index, frame_id})) return;
  std::vector<UnchangedRegion> ready;
  std::erase_if(waiting_, [&](const UnchangedRegion& w) {
    if (w.index != index || w.since_frame_id != frame_id) return false;
    ready.push_back(w);
    return true;
  });
  for (const auto& w : ready) resolve(w);
}

void FrameAssembly::resolve(const UnchangedRegion& u) {
  for (const auto& f : sync_.add_unchanged(u, now_ns()))
    if (on_frame) on_frame(f);
}

void FrameAssembly::poll(std::int64_t now) {
  for (const auto& f : sync_.poll(now))
    if (on_frame) on_frame(f);
}

void FrameAssembly::new_session() {
  ++session_;
  at_decoders_.clear();
  waiting_.clear();
  sync_.reset_session();
}

}  // namespace fovea::client::net
