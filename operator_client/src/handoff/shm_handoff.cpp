#include "fovea/client/handoff/shm_handoff.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstddef>
#include <cstring>

#include "fovea/client/net/client.hpp"
#include "fovea/client/teleop/teleoperator.hpp"
#include "fovea/common/error.hpp"
#include "fovea/common/frames.hpp"
#include "fovea/common/robot/panda.hpp"

namespace fovea::client::handoff {

static_assert(sizeof(fovea_handoff_header) <= FOVEA_HANDOFF_HEADER_BYTES);
static_assert(sizeof(fovea_handoff_slot) <= FOVEA_HANDOFF_SLOT_HEADER_BYTES);
static_assert(offsetof(fovea_handoff_header, latest) % 8 == 0 &&
              offsetof(fovea_handoff_header, writer_state) % 8 == 0 &&
              offsetof(fovea_handoff_header, heartbeat_ns) % 8 == 0);
static_assert(offsetof(fovea_handoff_slot, sequence) == 0);
static_assert(std::atomic_ref<std::uint32_t>::is_always_lock_free);
static_assert(std::atomic_ref<std::uint64_t>::is_always_lock_free, "the seqlock needs lock-free 64-bit atomics");

namespace {

constexpr std::size_t kPage = 4096;

std::size_t round_up(std::size_t n) { return (n + kPage - 1) / kPage * kPage; }

std::int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::atomic_ref<std::uint64_t> atomic_word(std::uint64_t& w) { return std::atomic_ref<std::uint64_t>(w); }

std::string errno_text() { return std::strerror(errno); }

}  // namespace

std::string parse_handoff_target(const std::string& spec, const std::string& where) {
  if (spec.rfind("shm:", 0) != 0) throw_input_error(where, "handoff target '" + spec + "' must be shm:NAME");
  const std::string name = spec.substr(4);
  if (name.empty() || name.size() > 200) throw_input_error(where, "shm name must have 1 to 200 characters");
  for (const char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-'))
      throw_input_error(where, "shm name '" + name + "' may only contain letters, digits, '.', '_' and '-'");
  return name;
}

ShmHandoffWriter::ShmHandoffWriter(const HandoffConfig& cfg, std::string where)
    : name_(cfg.name), where_(std::move(where)), cfg_(cfg) {
  parse_handoff_target("shm:" + name_, where_);
  if (cfg.texture_width < 1 || cfg.texture_width > 16384)
    throw_input_error(where_, "texture_width must be in 1..16384");
  if (cfg.max_points < 1) throw_input_error(where_, "max_points must be >= 1");
  if (!(cfg.min_splat_size_cm > 0)) throw_input_error(where_, "min_splat_size_cm must be > 0");
  const std::size_t width = cfg.texture_width;
  const std::size_t height = (std::size_t{cfg.max_points} + width - 1) / width;
  if (height > 16384) throw_input_error(where_, "max_points / texture_width gives more than 16384 rows");
  capacity_ = width * height;
  const std::size_t positions_bytes = capacity_ * 16, colors_bytes = capacity_ * 4;
  const std::size_t positions_offset = FOVEA_HANDOFF_SLOT_HEADER_BYTES;
  const std::size_t colors_offset = round_up(positions_offset + positions_bytes);
  const std::size_t slot_bytes = round_up(colors_offset + colors_bytes);
  bytes_ = FOVEA_HANDOFF_HEADER_BYTES + FOVEA_HANDOFF_SLOTS * slot_bytes;

  const std::string path = "/" + name_;
  // A segment of the same name: refuse it while its writer lives, replace it otherwise.
  if (const int old = shm_open(path.c_str(), O_RDONLY, 0); old >= 0) {
    struct stat st {};
    pid_t pid = 0;
    bool running = false;
    if (fstat(old, &st) == 0 && static_cast<std::size_t>(st.st_size) >= sizeof(fovea_handoff_header)) {
      if (void* m = mmap(nullptr, sizeof(fovea_handoff_header), PROT_READ, MAP_SHARED, old, 0); m != MAP_FAILED) {
        const auto* h = static_cast<const fovea_handoff_header*>(m);
        if (h->magic == FOVEA_HANDOFF_MAGIC) {
          pid = static_cast<pid_t>(h->writer_pid);
          running = __atomic_load_n(&h->writer_state, __ATOMIC_ACQUIRE) == FOVEA_HANDOFF_WRITER_RUNNING;
        }
        munmap(m, sizeof(fovea_handoff_header));
      }
    }
    close(old);
    if (running && pid > 0 && pid != getpid() && (kill(pid, 0) == 0 || errno == EPERM))
      throw_input_error(where_, "shm segment " + path + " is in use by the running process " + std::to_string(pid));
    shm_unlink(path.c_str());
  }
  const int fd = shm_open(path.c_str(), O_RDWR | O_CREAT | O_EXCL, 0644);
  if (fd < 0) throw_input_error(where_, "cannot create shm segment " + path + ": " + errno_text());
  // posix_fallocate reserves the pages now, so a full /dev/shm fails here and not with SIGBUS later.
  if (const int e = posix_fallocate(fd, 0, static_cast<off_t>(bytes_)); e != 0) {
    close(fd);
    shm_unlink(path.c_str());
    throw_input_error(
        where_, "cannot size shm segment " + path + " to " + std::to_string(bytes_) + " bytes: " + std::strerror(e));
  }
  base_ = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_POPULATE, fd, 0);
  close(fd);
  if (base_ == MAP_FAILED) {
    base_ = nullptr;
    shm_unlink(path.c_str());
    throw_input_error(where_, "cannot map shm segment " + path + ": " + errno_text());
  }
  auto* h = static_cast<fovea_handoff_header*>(base_);
  h->version = FOVEA_HANDOFF_VERSION;
  h->header_bytes = FOVEA_HANDOFF_HEADER_BYTES;
  h->slot_count = FOVEA_HANDOFF_SLOTS;
  h->texture_width = static_cast<std::uint32_t>(width);
  h->texture_height = static_cast<std::uint32_t>(height);
  h->max_regions = FOVEA_HANDOFF_MAX_REGIONS;
  h->slot_bytes = slot_bytes;
  h->slot_header_bytes = FOVEA_HANDOFF_SLOT_HEADER_BYTES;
  h->positions_offset = positions_offset;
  h->positions_bytes = positions_bytes;
  h->colors_offset = colors_offset;
  h->colors_bytes = colors_bytes;
  h->total_bytes = bytes_;
  h->writer_pid = getpid();
  h->created_time_ns = now_ns();
  atomic_word(h->latest).store(0, std::memory_order_relaxed);
  atomic_word(h->heartbeat_ns).store(0, std::memory_order_relaxed);
  atomic_word(h->writer_state).store(FOVEA_HANDOFF_WRITER_RUNNING, std::memory_order_relaxed);
  // Last: a reader that sees the magic sees the whole header.
  std::atomic_ref<std::uint32_t>(h->magic).store(FOVEA_HANDOFF_MAGIC, std::memory_order_release);
}

ShmHandoffWriter::~ShmHandoffWriter() {
  if (!base_) return;
  auto* h = static_cast<fovea_handoff_header*>(base_);
  atomic_word(h->writer_state).store(FOVEA_HANDOFF_WRITER_CLOSED, std::memory_order_release);
  munmap(base_, bytes_);
  shm_unlink(("/" + name_).c_str());
}

void ShmHandoffWriter::publish(const HandoffFrame& f) {
  const auto t0 = std::chrono::steady_clock::now();
  auto* h = static_cast<fovea_handoff_header*>(base_);
  // Never the slot published last: a reader copying it keeps a consistent frame for one more period.
  const std::uint32_t slot = (last_slot_ + 1) % FOVEA_HANDOFF_SLOTS;
  auto* base = static_cast<std::uint8_t*>(base_) + h->header_bytes + slot * h->slot_bytes;
  auto* s = reinterpret_cast<fovea_handoff_slot*>(base);
  auto* positions = reinterpret_cast<float*>(base + h->positions_offset);
  auto* colors = base + h->colors_offset;

  auto seq = atomic_word(s->sequence);
  const std::uint64_t even = seq.load(std::memory_order_relaxed);
  seq.store(even + 1, std::memory_order_relaxed);
  std::atomic_thread_fence(std::memory_order_release);  // odd is visible before any data write

  const ConversionResult c = convert_to_textures(f.regions, cfg_.min_splat_size_cm, capacity_, positions, colors);
  clear_texels(positions, colors, c.written, used_[slot]);  // what an older, larger frame left there
  used_[slot] = c.written;

  s->publication = publication_ + 1;
  s->frame_id = f.frame_id;
  s->capture_time_ns = f.capture_time_ns;
  s->ready_time_ns = f.ready_time_ns;
  s->point_count = c.written;
  s->region_count = c.region_count;
  s->used_height = static_cast<std::uint32_t>((c.written + h->texture_width - 1) / h->texture_width);
  s->dropped_points = c.dropped;
  for (std::size_t k = 0; k < kMaxRegions; ++k) {
    s->region_point_count[k] = c.region_points[k];
    s->region_first_texel[k] = k < c.region_count ? c.region_first[k] : c.written;
    s->region_splat_size_cm[k] = c.region_splat_cm[k];
    s->region_voxel_size_m[k] = k < f.regions.size() ? f.regions[k].voxel_size_m : 0.f;
  }
  std::memset(s->profile, 0, sizeof s->profile);
  std::memcpy(s->profile, f.profile.data(), std::min(f.profile.size(), sizeof s->profile - 1));
  s->complete = f.complete ? 1 : 0;
  s->camera_valid = f.camera ? 1 : 0;
  if (f.camera) {
    for (int i = 0; i < 3; ++i) s->camera_position_U_cm[i] = f.camera->head_position_cm[i];
    const Eigen::Quaterniond& q = f.camera->head_orientation;
    s->camera_orientation_U_xyzw[0] = q.x();
    s->camera_orientation_U_xyzw[1] = q.y();
    s->camera_orientation_U_xyzw[2] = q.z();
    s->camera_orientation_U_xyzw[3] = q.w();
    const Eigen::Vector3d d = f.camera->direction.normalized();
    for (int i = 0; i < 3; ++i) s->gaze_direction_U[i] = d[i];
  }
  s->robot_valid = f.robot ? 1 : 0;
  if (f.robot) {
    const robot::RobotState& st = *f.robot;
    s->robot_flags = st.flags;
    robot::JointVector q;
    for (int i = 0; i < robot::kPandaJoints; ++i) s->robot_q_rad[i] = q[i] = st.q_rad[i];
    s->robot_gripper_width_m = st.gripper_width_m;
    s->robot_server_timestamp_ns = st.server_timestamp_ns;
    const auto links = robot::panda_frames(q);
    auto put = [&](std::size_t i, const Eigen::Vector3d& p_base) {
      const Eigen::Vector3d u = frames::point_U_from_O(f.T_map_base * p_base);
      for (int a = 0; a < 3; ++a) s->robot_points_U_cm[i][a] = u[a];
    };
    put(0, Eigen::Vector3d::Zero());
    for (std::size_t i = 0; i < links.size(); ++i) put(i + 1, links[i].translation());
  }
  const std::int64_t written = now_ns();
  s->written_time_ns = written;

  seq.store(even + 2, std::memory_order_release);
  ++publication_;
  last_slot_ = slot;
  atomic_word(h->latest).store((publication_ << 8) | slot, std::memory_order_release);
  atomic_word(h->heartbeat_ns).store(static_cast<std::uint64_t>(written), std::memory_order_relaxed);
  last_conversion_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void ShmHandoffWriter::publish(const FrameOut& out) {
  const AssembledFrame& fr = *out.frame;
  scratch_.clear();
  for (const auto& r : fr.regions) {
    if (r)
      scratch_.push_back({r->points.data(), r->points.size(), r->voxel_size_m});
    else
      scratch_.push_back({});
  }
  HandoffFrame f;
  f.frame_id = fr.frame_id;
  f.ready_time_ns = now_ns();
  f.capture_time_ns = std::isfinite(out.capture_to_ready_ms)
                          ? f.ready_time_ns - static_cast<std::int64_t>(out.capture_to_ready_ms * 1e6)
                          : 0;
  f.profile = out.profile;
  f.complete = fr.complete;
  f.regions = scratch_;
  f.camera = out.gaze;
  f.robot = out.robot;
  f.T_map_base = teleop::default_base_in_map();
  publish(f);
}

ShmHandoffReader::ShmHandoffReader(const std::string& name) {
  const std::string path = "/" + name;
  const int fd = shm_open(path.c_str(), O_RDONLY, 0);
  if (fd < 0) throw_input_error(path, "cannot open shm segment: " + errno_text());
  struct stat st {};
  if (fstat(fd, &st) != 0 || static_cast<std::size_t>(st.st_size) < sizeof(fovea_handoff_header)) {
    close(fd);
    throw_input_error(path, "segment too small for a Fovea handoff header");
  }
  bytes_ = static_cast<std::size_t>(st.st_size);
  base_ = mmap(nullptr, bytes_, PROT_READ, MAP_SHARED, fd, 0);
  close(fd);
  if (base_ == MAP_FAILED) {
    base_ = nullptr;
    throw_input_error(path, "cannot map shm segment: " + errno_text());
  }
  if (const char* e = fovea_handoff_check(base_, bytes_)) {
    munmap(base_, bytes_);
    base_ = nullptr;
    throw_input_error(path, e);
  }
}

ShmHandoffReader::~ShmHandoffReader() {
  if (base_) munmap(base_, bytes_);
}

bool ShmHandoffReader::writer_closed() const {
  return __atomic_load_n(&header().writer_state, __ATOMIC_ACQUIRE) == FOVEA_HANDOFF_WRITER_CLOSED;
}

}  // namespace fovea::client::handoff
