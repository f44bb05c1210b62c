#pragma once
// The bounded queue of framed messages waiting to be written to one peer (one write in flight),
// used by both daemons for their control sessions. One drop rule, so a peer that does not read
// cannot grow the other side:
//   - a droppable message (`droppable()`, from the message table: one a newer one of its kind replaces: frame
//     manifest, statistics, robot state broadcast from the server; gaze sample, clock ping, robot
//     command from the operator) is dropped (and counted) once `soft_messages` are queued: it is
//     stale by the time the peer would read it;
//   - any other message (hello, welcome, clock pong, profile switch, error, goodbye) is queued
//     unless `hard_messages` or `max_bytes` would be exceeded: then the push reports overflow and
//     the owner closes the connection to the peer that does not read (counted by the owner).
// The owner writes front() (one write in flight) and pops it when the write completes.
// Pure logic, no I/O; not thread-safe (one owner, the io thread).
#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <vector>

#include "fovea/common/protocol/messages.hpp"

namespace fovea::protocol {

/// The drop rule: messages a newer one of the same kind makes stale (the message table's column).
inline bool droppable(MsgType t) {
  const MsgInfo* i = message_info(static_cast<std::uint8_t>(t));
  return i && i->droppable;
}
inline bool droppable(const Message& m) { return kMessageTable[m.index()].droppable; }

struct SendQueueLimits {
  std::size_t soft_messages = 64;    ///< droppable messages beyond this are dropped
  std::size_t hard_messages = 256;   ///< beyond this the peer is disconnected
  std::size_t max_bytes = 4u << 20;  ///< queued bytes beyond this: the peer is disconnected
};

class SendQueue {
 public:
  using Bytes = std::shared_ptr<const std::vector<std::uint8_t>>;
  enum class Push { queued, dropped, overflow };

  explicit SendQueue(SendQueueLimits limits = {}) : limits_(limits) {}

  Push push(Bytes b, bool droppable) {
    if (droppable && q_.size() >= limits_.soft_messages) {
      ++dropped_;
      return Push::dropped;
    }
    if (q_.size() >= limits_.hard_messages || bytes_ + b->size() > limits_.max_bytes) return Push::overflow;
    bytes_ += b->size();
    q_.push_back(std::move(b));
    return Push::queued;
  }
  bool empty() const { return q_.empty(); }
  const Bytes& front() const { return q_.front(); }
  void pop_front() {
    bytes_ -= q_.front()->size();
    q_.pop_front();
  }
  std::size_t size() const { return q_.size(); }
  std::size_t bytes() const { return bytes_; }
  std::uint64_t dropped() const { return dropped_; }

 private:
  SendQueueLimits limits_;
  std::deque<Bytes> q_;
  std::size_t bytes_ = 0;
  std::uint64_t dropped_ = 0;
};

}  // namespace fovea::protocol
