#pragma once
// The operators being served and what the sessions know of each other through them.
//
// Owns: every connected Operator (its gaze, profile, counters, pipeline thread, region streams and a
// weak link to its control session), the session ids and robot ids, the pipeline threads of removed
// operators until they have returned. No Asio: the sessions reach an operator's control session and
// streams through the two small interfaces below, whatever their transport.
// Threads: OperatorRegistry is io-thread only. In an Operator, `mutex` guards gaze and profile (the
// control session writes, the pipeline thread reads), the atomics are shared with the pipeline
// thread, `streams` and `control` are io-thread only.
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "fovea/common/protocol/auth.hpp"
#include "fovea/common/protocol/messages.hpp"
#include "fovea/server/rate/operator_rate.hpp"
#include "fovea/server/robot/arbiter.hpp"

namespace fovea::server::net {

/// One region chunk ready to write: the header prefix and the shared encoded payload.
struct OutChunk {
  std::vector<std::uint8_t> prefix;
  std::shared_ptr<const std::vector<std::uint8_t>> data;  ///< empty for a record
  std::uint64_t frame_id = 0;
  /// 0: a region chunk; N: a RegionUnchanged record (in `prefix`) pointing at frame N's chunk.
  std::uint64_t unchanged_since = 0;
};

/// Bytes of a probe_padding message besides its padding (header and id).
inline constexpr std::uint32_t kProbeOverhead = protocol::kHeaderSize + 8;

/// A region stream as its operator sees it (RegionStream<Stream> implements it).
class RegionSink {
 public:
  virtual ~RegionSink() = default;
  /// Latest-wins: replaces a chunk still waiting (counted as dropped). A record never displaces the
  /// chunk it points at: it waits behind it.
  virtual void offer(std::shared_ptr<const OutChunk> chunk) = 0;
  virtual void close() = 0;
  virtual std::uint64_t dropped() const = 0;
  virtual std::uint64_t bytes() const = 0;
  virtual std::uint64_t sent() const = 0;
  /// TCP_INFO of the stream's socket (rate control); nullopt when closed or unreadable.
  virtual std::optional<rate::TcpSample> tcp_sample() = 0;
  /// Starts the socket's congestion control `cc` afresh (through reno): BBR then probes the path
  /// again from its start-up instead of from its old bandwidth estimate.
  virtual void restart_congestion(const std::string& cc) = 0;
};

/// A control session as the rest of the server sees it (ControlSession<Stream> implements it).
class ControlLink {
 public:
  virtual ~ControlLink() = default;
  /// Queues one encoded message of type `type`. Whether a newer one of its kind may replace it is
  /// the protocol's one drop rule (protocol::droppable, the message table's column).
  virtual void send_bytes(std::shared_ptr<const std::vector<std::uint8_t>> bytes, protocol::MsgType type) = 0;
  void send(const protocol::Message& m) {
    send_bytes(std::make_shared<std::vector<std::uint8_t>>(protocol::encode(m)), protocol::type_of(m));
  }
  /// Ends the session after a failure on the server's side (an Error to the peer, logged).
  virtual void internal_failure(const std::string& what) = 0;
  virtual void close() = 0;
  virtual std::uint64_t dropped() const = 0;
};

/// One operator: its gaze, its profile, its pipeline thread and its streams.
struct Operator {
  std::uint64_t id = 0;
  fovea::robot::OperatorId robot_id = 0;  ///< small id for the robot arbiter
  std::string name, peer;                 ///< name as printable() for logs
  std::string certificate;                ///< the control session's TLS certificate CN (printable); empty without TLS
  protocol::Nonce auth_nonce{};           ///< the challenge of this session's authentication (zeros without)
  protocol::Mac stream_secret{};          ///< random per session, sent only in the Welcome
  std::weak_ptr<ControlLink> control;
  std::vector<std::shared_ptr<RegionSink>> streams;  // io thread only

  std::mutex mutex;  // guards gaze and profile
  std::optional<protocol::GazeSample> gaze;
  std::string profile;

  std::atomic<bool> stop{false};
  std::atomic<std::uint64_t> frames{0};
  std::atomic<std::uint64_t> points_out{0};
  /// Frames handed to the io thread and not yet delivered; beyond kMaxFramesInFlight the pipeline
  /// skips a frame (counted) instead of queueing it: latest wins there too.
  std::atomic<int> frames_in_flight{0};
  std::atomic<std::uint64_t> frames_skipped{0};
  static constexpr int kMaxFramesInFlight = 2;
  std::thread pipeline;
  std::atomic<bool> pipeline_done{false};  ///< set when the pipeline thread's function returns

  /// Table V's server stages not in the manifest, summed over the frames sent (pipeline thread
  /// writes, the stats timer reads).
  struct StageTimes {
    double read_ms = 0, fusion_ms = 0, ray_cast_ms = 0;
    double encoding_ms = 0;  ///< also in the manifest; here for the server's own statistics
    std::uint64_t frames = 0;
  };
  std::mutex stage_mutex;
  StageTimes stages;

  /// Rate control (stream.rate_control auto; null when off or before the first frame): the pipeline
  /// thread creates it for the operator's profile and asks it per frame; the io thread feeds it
  /// TCP_INFO and latest-wins drops before each frame's chunks are offered, and the operator's
  /// feedback. Guarded by rate_mutex, as is dropped_seen (the streams' drop count already fed).
  std::mutex rate_mutex;
  std::unique_ptr<rate::OperatorRate> rate;
  std::uint64_t dropped_seen = 0;
  bool rate_fresh = true;  ///< `rate` was just made: the drops so far are not its
  std::atomic<std::uint64_t> frames_over_cap{0};
  /// Feeds `rate` from the streams (io thread).
  void sample_streams(std::int64_t now_ns);
  /// The probe stream (rate control's capacity probe; null: the client attached none). Io thread only.
  std::shared_ptr<RegionSink> probe_stream;
  /// Offers a padding train on the probe stream when rate control has one due (io thread).
  void offer_probe(std::int64_t now_ns);
};

class OperatorRegistry {
 public:
  /// Called for every removed operator (after its streams are closed), e.g. to stop its robot.
  using OnRemove = std::function<void(Operator&)>;
  explicit OperatorRegistry(OnRemove on_remove = {}) : on_remove_(std::move(on_remove)) {}

  /// A new operator with a fresh session id and robot id, not yet registered.
  std::shared_ptr<Operator> create();
  void add(std::shared_ptr<Operator> op) { operators_[op->id] = std::move(op); }
  std::shared_ptr<Operator> find(std::uint64_t id) const;
  std::size_t size() const { return operators_.size(); }
  const std::map<std::uint64_t, std::shared_ptr<Operator>>& all() const { return operators_; }

  /// Unregisters, stops its pipeline and closes its streams; the pipeline thread is joined later
  /// (join_finished) so that removing never waits for a frame in progress. No-op for unknown ids.
  void remove(std::uint64_t id, const std::string& why);
  void remove_all(const std::string& why);
  /// Joins the pipeline threads of removed operators that have returned (all: every one, waiting).
  void join_finished(bool all);

 private:
  OnRemove on_remove_;
  std::map<std::uint64_t, std::shared_ptr<Operator>> operators_;
  fovea::robot::OperatorId next_robot_id_ = 0;
  struct Finished {
    std::shared_ptr<Operator> op;
    std::thread thread;
  };
  std::vector<Finished> finished_;
};

}  // namespace fovea::server::net
