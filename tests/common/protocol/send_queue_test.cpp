// The control sessions' bounded write queue and its one drop rule (both daemons).
#include "fovea/common/protocol/send_queue.hpp"

#include <gtest/gtest.h>

namespace fovea::protocol {
namespace {

SendQueue::Bytes bytes(std::size_t n) { return std::make_shared<const std::vector<std::uint8_t>>(n, 0); }

TEST(SendQueue, DroppableKindsAreTheOnesANewerMessageReplaces) {
  for (MsgType t : {MsgType::frame_manifest, MsgType::statistics, MsgType::robot_state, MsgType::gaze_sample,
                    MsgType::clock_ping, MsgType::robot_command})
    EXPECT_TRUE(droppable(t)) << to_string(t);
  for (MsgType t : {MsgType::hello, MsgType::welcome, MsgType::auth_response, MsgType::clock_pong, MsgType::profile_switch,
                    MsgType::robot_control, MsgType::error, MsgType::goodbye, MsgType::stream_hello})
    EXPECT_FALSE(droppable(t)) << to_string(t);
}

TEST(SendQueue, DropsStaleKindsFirstThenOverflows) {
  SendQueue q(SendQueueLimits{2, 4, 1000});
  EXPECT_EQ(q.push(bytes(10), true), SendQueue::Push::queued);
  EXPECT_EQ(q.push(bytes(10), true), SendQueue::Push::queued);
  EXPECT_EQ(q.push(bytes(10), true), SendQueue::Push::dropped);
  EXPECT_EQ(q.dropped(), 1u);
  EXPECT_EQ(q.push(bytes(10), false), SendQueue::Push::queued);
  EXPECT_EQ(q.push(bytes(10), false), SendQueue::Push::queued);
  EXPECT_EQ(q.push(bytes(10), false), SendQueue::Push::overflow);
  EXPECT_EQ(q.size(), 4u);
  EXPECT_EQ(q.bytes(), 40u);
  q.pop_front();
  EXPECT_EQ(q.bytes(), 30u);
  EXPECT_EQ(q.push(bytes(10), false), SendQueue::Push::queued);
}

TEST(SendQueue, ByteLimitOverflows) {
  SendQueue q(SendQueueLimits{64, 256, 100});
  EXPECT_EQ(q.push(bytes(60), false), SendQueue::Push::queued);
  EXPECT_EQ(q.push(bytes(41), false), SendQueue::Push::overflow);
  EXPECT_EQ(q.push(bytes(40), false), SendQueue::Push::queued);
  EXPECT_EQ(q.bytes(), 100u);
}

}  // namespace
}  // namespace fovea::protocol
