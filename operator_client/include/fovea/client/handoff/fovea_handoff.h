/*
 * fovea_handoff.h — layout of the Fovea rendering handoff (POSIX shared memory), version 1.
 *
 * Dependency-free C99 (plus the GCC/Clang __atomic builtins for the two inline reader helpers);
 * usable from C, C++, an Unreal or Unity native plugin. docs/HANDOFF.md explains how to map the
 * textures onto Niagara particles or a compute buffer.
 *
 * The operator_client (`--handoff shm:NAME`) creates the segment "/NAME" (shm_open) and writes one
 * frame per released point-cloud frame into one of three slots (triple buffering). The writer never
 * waits for a reader; a reader never blocks the writer. Each slot is a seqlock:
 *
 *   writer: seq = slot.sequence (even) → store seq+1 (odd: being written) → write the slot header
 *           and textures → store seq+2 (release) → header.latest = (publication << 8) | slot (release)
 *   reader: s1 = slot.sequence (acquire; odd → retry) → copy → acquire fence → s2 = slot.sequence;
 *           s1 == s2 → the copy is one whole frame, otherwise it was torn: retry.
 *
 * The writer always writes the slot after the last published one, so a torn read needs the writer
 * to publish two more frames during one copy; the check catches it when it happens anyway.
 *
 * Memory layout (all little-endian, offsets in bytes from the start of the mapping):
 *
 *   0                                   fovea_handoff_header (padded to header_bytes = 4096)
 *   header_bytes + i·slot_bytes         slot i (i = 0, 1, 2):
 *     + 0                               fovea_handoff_slot (padded to slot_header_bytes = 4096)
 *     + positions_offset                positions texture: width × height texels of RGBA32F (16 B)
 *     + colors_offset                   colours texture:   width × height texels of RGBA8 (4 B)
 *
 * Textures are row-major, row 0 first; texel i is at (x = i % width, y = i / width). Texels
 * [0, point_count) hold the frame's points, region after region (region k at
 * [region_first_texel[k], region_first_texel[k] + region_point_count[k])); every texel from
 * point_count on has all four position channels 0 (w = 0: draw nothing).
 *
 *   position texel: x, y, z in Unreal's world frame U (left-handed, x forward, y right, z up),
 *                   centimetres (Eq. 3 of the paper applied by the client); w = splat size in cm
 *                   (edge of the square the point stands for: the region's voxel size, at least
 *                   the configured minimum for unsampled regions).
 *   colour texel:   r, g, b = the point's 8-bit sRGB colour; a = region index (0 = fovea), an
 *                   integer, not an opacity.
 *
 * Timestamps are CLOCK_REALTIME nanoseconds of the operator machine (the server's capture time
 * converted with the measured clock offset).
 */
#ifndef FOVEA_HANDOFF_H
#define FOVEA_HANDOFF_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FOVEA_HANDOFF_MAGIC 0x44484f46u /* bytes 'F' 'O' 'H' 'D' */
#define FOVEA_HANDOFF_VERSION 1u
#define FOVEA_HANDOFF_SLOTS 3u
#define FOVEA_HANDOFF_MAX_REGIONS 8u
#define FOVEA_HANDOFF_JOINTS 7u
/* Robot stick figure: base origin, joint frames 1–7, flange, tool (TCP). */
#define FOVEA_HANDOFF_ROBOT_POINTS 10u
#define FOVEA_HANDOFF_HEADER_BYTES 4096u
#define FOVEA_HANDOFF_SLOT_HEADER_BYTES 4096u

/* writer_state values */
#define FOVEA_HANDOFF_WRITER_RUNNING 1u
#define FOVEA_HANDOFF_WRITER_CLOSED 2u /* the writer exited; a new one recreates the segment */

/* Segment header: written once at creation, except the last three 64-bit words (atomics). */
typedef struct fovea_handoff_header {
  uint32_t magic;             /* FOVEA_HANDOFF_MAGIC, stored last (release): 0 = still being set up */
  uint32_t version;           /* FOVEA_HANDOFF_VERSION */
  uint32_t header_bytes;      /* offset of slot 0 */
  uint32_t slot_count;        /* FOVEA_HANDOFF_SLOTS */
  uint32_t texture_width;     /* texels per row */
  uint32_t texture_height;    /* rows: capacity = width × height points */
  uint32_t max_regions;       /* FOVEA_HANDOFF_MAX_REGIONS */
  uint32_t reserved0;
  uint64_t slot_bytes;        /* distance between two slots */
  uint64_t slot_header_bytes; /* size reserved for fovea_handoff_slot */
  uint64_t positions_offset;  /* positions texture, from the start of a slot */
  uint64_t positions_bytes;   /* width × height × 16 */
  uint64_t colors_offset;     /* colours texture, from the start of a slot */
  uint64_t colors_bytes;      /* width × height × 4 */
  uint64_t total_bytes;       /* size of the segment */
  int64_t writer_pid;
  int64_t created_time_ns;
  /* Atomic words (8-byte aligned): */
  uint64_t latest;       /* (publication << 8) | slot of the newest frame; 0 = none yet */
  uint64_t writer_state; /* FOVEA_HANDOFF_WRITER_* */
  uint64_t heartbeat_ns; /* time of the last publication */
} fovea_handoff_header;

/* Per-slot frame description. `sequence` is the seqlock word (atomic); the rest is plain data
 * that is only valid when read between two equal, even values of `sequence`. */
typedef struct fovea_handoff_slot {
  uint64_t sequence;    /* even: stable; odd: being written */
  uint64_t publication; /* 1, 2, 3, ... (the high bits of header.latest) */
  uint64_t frame_id;    /* the server's frame id */
  int64_t capture_time_ns; /* map snapshot taken at the remote site (operator clock) */
  int64_t ready_time_ns;   /* frame assembled and decoded at the operator site */
  int64_t written_time_ns; /* textures of this slot completely written */
  uint32_t point_count;    /* texels holding points */
  uint32_t region_count;   /* regions of the frame's profile (≤ FOVEA_HANDOFF_MAX_REGIONS) */
  uint32_t used_height;    /* rows holding points: ceil(point_count / width) */
  uint32_t dropped_points; /* points beyond the capacity, not written (outermost regions first) */
  uint32_t region_point_count[FOVEA_HANDOFF_MAX_REGIONS];
  uint32_t region_first_texel[FOVEA_HANDOFF_MAX_REGIONS];
  float region_splat_size_cm[FOVEA_HANDOFF_MAX_REGIONS]; /* the w of the region's texels */
  float region_voxel_size_m[FOVEA_HANDOFF_MAX_REGIONS];  /* 0 = not sampled (fovea, FREF) */
  char profile[16];           /* "F0".."F3", "FREF"; NUL-terminated */
  uint32_t complete;          /* 1: every region arrived in time; 0: some shown from an older frame */
  uint32_t camera_valid;      /* 1: the camera fields hold the gaze sample this frame was cut for */
  double camera_position_U_cm[3];      /* operator's head (eye) position, U, cm */
  double camera_orientation_U_xyzw[4]; /* head orientation, U (an Unreal FQuat: x, y, z, w) */
  double gaze_direction_U[3];          /* unit gaze direction, U */
  uint32_t robot_valid;                /* 1: the robot fields hold the latest joint state */
  uint32_t robot_flags;                /* RobotState flags (holding control, watchdog, e-stop, ...) */
  double robot_q_rad[FOVEA_HANDOFF_JOINTS]; /* Panda joints 1–7 */
  double robot_gripper_width_m;
  int64_t robot_server_timestamp_ns;   /* server clock */
  double robot_points_U_cm[FOVEA_HANDOFF_ROBOT_POINTS][3]; /* stick figure, U, cm */
} fovea_handoff_slot;

/* ---- Reader helpers (header-only). `base` is the start of a read-only mapping. ---------------- */

static inline const fovea_handoff_header* fovea_handoff_header_of(const void* base) {
  return (const fovea_handoff_header*)base;
}

/* fovea_handoff_check's answer for a segment whose writer is still writing its header (try again). */
#define FOVEA_HANDOFF_NOT_READY "segment not initialised yet"

/* NULL if the mapping of `mapped_bytes` holds a compatible segment, else a static message
 * (FOVEA_HANDOFF_NOT_READY, compared by pointer or text, means: retry shortly). */
static inline const char* fovea_handoff_check(const void* base, size_t mapped_bytes) {
  const fovea_handoff_header* h = fovea_handoff_header_of(base);
  uint32_t magic;
  if (mapped_bytes < sizeof(fovea_handoff_header)) return "segment smaller than its header";
  magic = __atomic_load_n(&h->magic, __ATOMIC_ACQUIRE);
  if (magic == 0) return FOVEA_HANDOFF_NOT_READY;
  if (magic != FOVEA_HANDOFF_MAGIC) return "bad magic (not a Fovea handoff segment)";
  if (h->version != FOVEA_HANDOFF_VERSION) return "unsupported handoff version";
  if (h->slot_count != FOVEA_HANDOFF_SLOTS || h->max_regions != FOVEA_HANDOFF_MAX_REGIONS)
    return "unexpected slot or region count";
  if (h->texture_width == 0 || h->texture_height == 0) return "zero texture size";
  if (h->slot_header_bytes < sizeof(fovea_handoff_slot)) return "slot header too small";
  if (h->positions_bytes != (uint64_t)h->texture_width * h->texture_height * 16u ||
      h->colors_bytes != (uint64_t)h->texture_width * h->texture_height * 4u)
    return "texture sizes do not match width × height";
  if (h->positions_offset < h->slot_header_bytes || h->colors_offset < h->positions_offset + h->positions_bytes ||
      h->slot_bytes < h->colors_offset + h->colors_bytes)
    return "overlapping slot parts";
  if (h->total_bytes < h->header_bytes + FOVEA_HANDOFF_SLOTS * h->slot_bytes) return "segment too small for its slots";
  if (mapped_bytes < h->total_bytes) return "mapping smaller than the segment";
  return NULL;
}

static inline const uint8_t* fovea_handoff_slot_base_(const void* base, uint32_t slot) {
  const fovea_handoff_header* h = fovea_handoff_header_of(base);
  return (const uint8_t*)base + h->header_bytes + (uint64_t)slot * h->slot_bytes;
}
static inline const fovea_handoff_slot* fovea_handoff_slot_at(const void* base, uint32_t slot) {
  return (const fovea_handoff_slot*)fovea_handoff_slot_base_(base, slot);
}
static inline const float* fovea_handoff_positions(const void* base, uint32_t slot) {
  return (const float*)(fovea_handoff_slot_base_(base, slot) + fovea_handoff_header_of(base)->positions_offset);
}
static inline const uint8_t* fovea_handoff_colors(const void* base, uint32_t slot) {
  return fovea_handoff_slot_base_(base, slot) + fovea_handoff_header_of(base)->colors_offset;
}

/* The newest publication counter (0: nothing published yet). Poll it to learn of new frames. */
static inline uint64_t fovea_handoff_publication(const void* base) {
  return __atomic_load_n(&fovea_handoff_header_of(base)->latest, __ATOMIC_ACQUIRE) >> 8;
}

/* Starts reading the newest frame: returns its slot (0..2) and the slot's even sequence in *seq,
 * or -1 when nothing is published yet or the slot is being written (try again). */
static inline int fovea_handoff_read_begin(const void* base, uint64_t* seq) {
  const uint64_t latest = __atomic_load_n(&fovea_handoff_header_of(base)->latest, __ATOMIC_ACQUIRE);
  if (latest == 0) return -1;
  const uint32_t slot = (uint32_t)(latest & 0xffu);
  if (slot >= FOVEA_HANDOFF_SLOTS) return -1;
  const uint64_t s = __atomic_load_n(&fovea_handoff_slot_at(base, slot)->sequence, __ATOMIC_ACQUIRE);
  if (s & 1u) return -1;
  *seq = s;
  return (int)slot;
}

/* Ends a read begun with fovea_handoff_read_begin: 1 if the slot was not rewritten meanwhile (the
 * copy is one whole frame), 0 if it was torn (discard the copy and start again). */
static inline int fovea_handoff_read_end(const void* base, int slot, uint64_t seq) {
  __atomic_thread_fence(__ATOMIC_ACQUIRE);
  return __atomic_load_n(&fovea_handoff_slot_at(base, (uint32_t)slot)->sequence, __ATOMIC_RELAXED) == seq;
}

/* Copies the newest frame: its description into *info and its first min(point_count,
 * capacity_texels) texels into positions (4 floats each) and colors (4 bytes each; either may be
 * NULL). Retries torn reads up to max_retries times, counting them in *retries (may be NULL).
 * Returns 1 on success, 0 when nothing is published yet or every attempt was torn. */
static inline int fovea_handoff_copy_latest(const void* base, fovea_handoff_slot* info, float* positions,
                                            uint8_t* colors, size_t capacity_texels, unsigned max_retries,
                                            unsigned* retries) {
  const fovea_handoff_header* h = fovea_handoff_header_of(base);
  const size_t texels = (size_t)h->texture_width * h->texture_height;
  unsigned attempt;
  for (attempt = 0; attempt <= max_retries; ++attempt) {
    uint64_t seq = 0;
    const int slot = fovea_handoff_read_begin(base, &seq);
    if (slot < 0) {
      if (fovea_handoff_publication(base) == 0) return 0;
      if (retries) ++*retries;
      continue;
    }
    memcpy(info, fovea_handoff_slot_at(base, (uint32_t)slot), sizeof *info);
    size_t n = info->point_count; /* may be garbage if torn: bound it before copying */
    if (n > texels) n = texels;
    if (n > capacity_texels) n = capacity_texels;
    if (positions) memcpy(positions, fovea_handoff_positions(base, (uint32_t)slot), n * 16u);
    if (colors) memcpy(colors, fovea_handoff_colors(base, (uint32_t)slot), n * 4u);
    if (fovea_handoff_read_end(base, slot, seq)) return 1;
    if (retries) ++*retries;
  }
  return 0;
}

#ifdef __cplusplus
}
#endif

#endif /* FOVEA_HANDOFF_H */
