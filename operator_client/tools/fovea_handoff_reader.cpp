// fovea_handoff_reader: the example reader of the rendering handoff, written the way an engine
// plugin would be — only fovea_handoff.h and POSIX, no Fovea library. Prints one JSON line per
// new frame read:
//   {"publication":12,"frame_id":40,"profile":"F2","points":55676,"regions":[6613,...],
//    "retries":0,"consistent":true,...}
// Usage: see kUsage below (fovea_handoff_reader --help).
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "fovea/client/handoff/fovea_handoff.h"
#include "fovea/common/version.hpp"  // macros only

namespace {

using Clock = std::chrono::steady_clock;

std::int64_t realtime_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return std::int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

constexpr double kDefaultTimeoutS = 10;

const char* const kUsage =
    "usage: fovea_handoff_reader NAME [--frames N] [--timeout-s T] [--slow-ms M]\n"
    "Reads the rendering handoff /dev/shm/NAME that `operator_client --handoff shm:NAME` writes and prints\n"
    "one JSON line per new frame (frame id, points per region, torn-read retries, consistency, latencies).\n"
    "  --frames N     stop after N frames (default: until the writer closes)\n"
    "  --timeout-s T  give up when the segment does not appear, or no new frame comes, for T s (default 10)\n"
    "  --slow-ms M    copy deliberately slowly (M ms spread over each copy), to show torn-read retries\n"
    "  --help, --version\n"
    "Exit status: 0 after reading frames, 1 when none came (one line says why), 2 for bad arguments or a\n"
    "bad segment.\n";

int usage(const char* msg) {
  std::fprintf(stderr, "fovea_handoff_reader: %s (fovea_handoff_reader --help for the usage)\n", msg);
  return 2;
}

struct Mapping {
  void* base = nullptr;
  std::size_t bytes = 0;
  ~Mapping() {
    if (base) munmap(base, bytes);
  }
};

/// Opens and maps "/name"; empty string on success, else the reason.
std::string open_segment(const std::string& name, Mapping& m) {
  const int fd = shm_open(("/" + name).c_str(), O_RDONLY, 0);
  if (fd < 0) return std::strerror(errno);
  struct stat st {};
  if (fstat(fd, &st) != 0 || st.st_size < static_cast<off_t>(sizeof(fovea_handoff_header))) {
    close(fd);
    return "segment smaller than its header";
  }
  m.bytes = static_cast<std::size_t>(st.st_size);
  m.base = mmap(nullptr, m.bytes, PROT_READ, MAP_SHARED, fd, 0);
  close(fd);
  if (m.base == MAP_FAILED) {
    m.base = nullptr;
    return std::strerror(errno);
  }
  return "";
}

/// One attempt at copying the newest frame, slowly when slow_ms > 0. 1 = whole frame, 0 = torn or
/// not ready, -1 = nothing published.
int copy_once(const void* base, fovea_handoff_slot& info, std::vector<float>& pos, std::vector<std::uint8_t>& col,
              int slow_ms) {
  uint64_t seq = 0;
  const int slot = fovea_handoff_read_begin(base, &seq);
  if (slot < 0) return fovea_handoff_publication(base) == 0 ? -1 : 0;
  std::memcpy(&info, fovea_handoff_slot_at(base, static_cast<uint32_t>(slot)), sizeof info);
  const std::size_t n = std::min<std::size_t>(info.point_count, pos.size() / 4);
  const float* p = fovea_handoff_positions(base, static_cast<uint32_t>(slot));
  const uint8_t* c = fovea_handoff_colors(base, static_cast<uint32_t>(slot));
  const int chunks = slow_ms > 0 ? 8 : 1;
  for (int k = 0; k < chunks; ++k) {
    const std::size_t a = n * k / chunks, b = n * (k + 1) / chunks;
    std::memcpy(pos.data() + 4 * a, p + 4 * a, (b - a) * 16);
    std::memcpy(col.data() + 4 * a, c + 4 * a, (b - a) * 4);
    if (slow_ms > 0) std::this_thread::sleep_for(std::chrono::microseconds(slow_ms * 1000 / chunks));
  }
  return fovea_handoff_read_end(base, slot, seq) ? 1 : 0;
}

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--help") == 0 || std::strcmp(argv[i], "-h") == 0) {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (std::strcmp(argv[i], "--version") == 0) {
      std::puts(FOVEA_VERSION_LINE("fovea_handoff_reader"));
      return 0;
    }
  }
  if (argc < 2 || argv[1][0] == '-') return usage("missing segment NAME");
  const std::string name = argv[1];
  long frames_wanted = -1, slow_ms = 0;
  double timeout_s = kDefaultTimeoutS;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc) return usage(("missing value after " + a).c_str());
    char* end = nullptr;
    const char* v = argv[++i];
    if (a == "--frames") {
      frames_wanted = std::strtol(v, &end, 10);
      if (*end || frames_wanted < 1) return usage("--frames needs a positive integer");
    } else if (a == "--timeout-s") {
      timeout_s = std::strtod(v, &end);
      if (*end || !(timeout_s > 0)) return usage("--timeout-s needs a positive number");
    } else if (a == "--slow-ms") {
      slow_ms = std::strtol(v, &end, 10);
      if (*end || slow_ms < 0 || slow_ms > 10000) return usage("--slow-ms needs an integer in 0..10000");
    } else {
      return usage(("unknown option " + a).c_str());
    }
  }

  // Wait for the segment and its header (the client may start later).
  Mapping m;
  const auto t_open = Clock::now();
  for (;;) {
    std::string err = open_segment(name, m);
    if (err.empty()) {
      const char* bad = fovea_handoff_check(m.base, m.bytes);
      if (!bad) break;
      if (std::strcmp(bad, FOVEA_HANDOFF_NOT_READY) != 0) {
        std::fprintf(stderr, "fovea_handoff_reader: /%s: %s\n", name.c_str(), bad);
        return 2;
      }
      err = bad;
      munmap(m.base, m.bytes);
      m.base = nullptr;
    }
    if (Clock::now() - t_open > std::chrono::duration<double>(timeout_s)) {
      std::fprintf(stderr,
                   "fovea_handoff_reader: /%s: %s after %g s (is `operator_client --handoff shm:%s` running?)\n",
                   name.c_str(), err.c_str(), timeout_s, name.c_str());
      return 1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const auto* h = fovea_handoff_header_of(m.base);
  const std::size_t capacity = std::size_t{h->texture_width} * h->texture_height;
  std::vector<float> pos(capacity * 4);
  std::vector<std::uint8_t> col(capacity * 4);
  fovea_handoff_slot info{};

  long frames = 0;
  uint64_t last_publication = 0;
  unsigned long total_retries = 0;
  auto t_last = Clock::now();
  for (;;) {
    const uint64_t pub = fovea_handoff_publication(m.base);
    if (pub == last_publication) {
      if (__atomic_load_n(&h->writer_state, __ATOMIC_ACQUIRE) == FOVEA_HANDOFF_WRITER_CLOSED) break;
      if (Clock::now() - t_last > std::chrono::duration<double>(timeout_s)) break;
      std::this_thread::sleep_for(std::chrono::microseconds(500));
      continue;
    }
    unsigned retries = 0;
    int r;
    while ((r = copy_once(m.base, info, pos, col, static_cast<int>(slow_ms))) == 0) {
      if (++retries > 10000) {
        std::fprintf(stderr, "fovea_handoff_reader: every copy was torn (10000 retries): reading too slowly\n");
        return 1;
      }
    }
    if (r < 0) continue;
    total_retries += retries;
    last_publication = info.publication;
    t_last = Clock::now();
    const std::int64_t now = realtime_ns();

    // What a plugin would check before handing the textures to the GPU: every texel's region
    // (colour alpha) and splat size (position w) agree with the slot's per-region table.
    const std::size_t n = std::min<std::size_t>(info.point_count, capacity);
    bool consistent = info.region_count <= FOVEA_HANDOFF_MAX_REGIONS;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    std::size_t sum = 0;
    for (uint32_t k = 0; consistent && k < info.region_count; ++k) {
      const std::size_t a = info.region_first_texel[k], b = a + info.region_point_count[k];
      if (a != sum || b > n) {
        consistent = false;
        break;
      }
      sum = b;
      for (std::size_t i = a; i < b; ++i) {
        if (col[4 * i + 3] != k || pos[4 * i + 3] != info.region_splat_size_cm[k]) {
          consistent = false;
          break;
        }
        for (int d = 0; d < 3; ++d)
          lo[d] = std::min<double>(lo[d], pos[4 * i + d]), hi[d] = std::max<double>(hi[d], pos[4 * i + d]);
      }
    }
    consistent = consistent && sum == n;

    char profile[sizeof info.profile + 1] = {};
    std::memcpy(profile, info.profile, sizeof info.profile);
    std::string regions;
    for (uint32_t k = 0; k < std::min<uint32_t>(info.region_count, FOVEA_HANDOFF_MAX_REGIONS); ++k)
      regions += (k ? "," : "") + std::to_string(info.region_point_count[k]);
    std::printf(
        "{\"publication\":%llu,\"frame_id\":%llu,\"profile\":\"%s\",\"points\":%u,\"regions\":[%s],\"dropped\":%u,"
        "\"retries\":%u,\"consistent\":%s,\"complete\":%s,\"width\":%u,\"used_height\":%u,"
        "\"bbox_U_cm\":[[%.1f,%.1f,%.1f],[%.1f,%.1f,%.1f]],\"camera_valid\":%s,\"robot_valid\":%s,"
        "\"capture_to_written_ms\":%.2f,\"written_to_read_ms\":%.2f}\n",
        static_cast<unsigned long long>(info.publication), static_cast<unsigned long long>(info.frame_id), profile,
        info.point_count, regions.c_str(), info.dropped_points, retries, consistent ? "true" : "false",
        info.complete ? "true" : "false", h->texture_width, info.used_height, n ? lo[0] : 0, n ? lo[1] : 0,
        n ? lo[2] : 0, n ? hi[0] : 0, n ? hi[1] : 0, n ? hi[2] : 0, info.camera_valid ? "true" : "false",
        info.robot_valid ? "true" : "false", (info.written_time_ns - info.capture_time_ns) / 1e6,
        (now - info.written_time_ns) / 1e6);
    std::fflush(stdout);
    if (++frames == frames_wanted) break;
  }
  if (frames == 0) {
    std::fprintf(stderr, "fovea_handoff_reader: /%s: no frame published in %g s (is the client receiving frames?)\n",
                 name.c_str(), timeout_s);
    return 1;
  }
  std::fprintf(stderr, "fovea_handoff_reader: %ld frames, %lu torn-read retries\n", frames, total_retries);
  return 0;
}
