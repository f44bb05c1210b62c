#pragma once
// The rendering handoff (§3.1.2): every released frame goes into a POSIX shared-memory segment,
// laid out as fovea_handoff.h describes, for a game-engine plugin (Unreal Niagara, Unity compute
// buffers) to read without locks. Triple-buffered, one seqlock per slot: the writer never waits,
// a reader detects (and retries) a torn copy.
#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "fovea/client/gaze/gaze_source.hpp"
#include "fovea/client/handoff/fovea_handoff.h"
#include "fovea/client/handoff/handoff_config.hpp"
#include "fovea/client/handoff/texture_conversion.hpp"
#include "fovea/common/robot/messages.hpp"

namespace fovea::client {
struct FrameOut;
}

namespace fovea::client::handoff {

/// One frame to publish. Points in the map frame O (metres); times CLOCK_REALTIME ns.
struct HandoffFrame {
  std::uint64_t frame_id = 0;
  std::int64_t capture_time_ns = 0;
  std::int64_t ready_time_ns = 0;
  std::string profile;
  bool complete = true;
  std::span<const RegionView> regions;
  std::optional<Gaze> camera;                                    ///< head pose and gaze (U) the frame was cut for
  std::optional<robot::RobotState> robot;                        ///< latest joint state
  Eigen::Isometry3d T_map_base = Eigen::Isometry3d::Identity();  ///< robot base in O (m)
};

class ShmHandoffWriter {
 public:
  /// Creates the segment (replacing a stale one left by a writer that is gone) and maps it.
  /// Throws InputError naming `where` when the name is taken by a live writer or the segment
  /// cannot be created, sized or mapped (e.g. /dev/shm too small).
  explicit ShmHandoffWriter(const HandoffConfig& cfg, std::string where = "handoff");
  /// Marks the segment closed and removes its name; readers' existing mappings stay valid.
  ~ShmHandoffWriter();
  ShmHandoffWriter(const ShmHandoffWriter&) = delete;
  ShmHandoffWriter& operator=(const ShmHandoffWriter&) = delete;

  /// Converts and publishes one frame. One writer thread at a time; never blocks on readers.
  void publish(const HandoffFrame& f);
  /// The same from the client's frame callback (camera = the frame's gaze sample, robot base =
  /// teleop's default placement).
  void publish(const FrameOut& out);

  const std::string& name() const { return name_; }
  std::size_t capacity() const { return capacity_; }
  std::uint64_t publications() const { return publication_; }
  double last_conversion_ms() const { return last_conversion_ms_; }
  /// The mapped segment (for tests).
  const void* data() const { return base_; }
  std::size_t size() const { return bytes_; }

 private:
  std::string name_, where_;
  HandoffConfig cfg_;
  void* base_ = nullptr;
  std::size_t bytes_ = 0, capacity_ = 0;
  std::uint64_t publication_ = 0;
  std::uint32_t last_slot_ = FOVEA_HANDOFF_SLOTS - 1;
  std::uint32_t used_[FOVEA_HANDOFF_SLOTS] = {};  ///< texels holding data per slot (to clear)
  double last_conversion_ms_ = 0;
  std::vector<RegionView> scratch_;
};

/// A read-only mapping of a handoff segment (the example reader and tests).
class ShmHandoffReader {
 public:
  /// Opens "/name"; throws InputError naming it when it does not exist or is not a compatible
  /// segment (bad magic or version, wrong sizes).
  explicit ShmHandoffReader(const std::string& name);
  ~ShmHandoffReader();
  ShmHandoffReader(const ShmHandoffReader&) = delete;
  ShmHandoffReader& operator=(const ShmHandoffReader&) = delete;

  const void* data() const { return base_; }
  const fovea_handoff_header& header() const { return *static_cast<const fovea_handoff_header*>(base_); }
  std::size_t capacity() const { return std::size_t{header().texture_width} * header().texture_height; }
  bool writer_closed() const;

 private:
  void* base_ = nullptr;
  std::size_t bytes_ = 0;
};

}  // namespace fovea::client::handoff
