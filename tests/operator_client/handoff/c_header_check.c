/* fovea_handoff.h is C: this file is compiled as C (with -Wall -Wextra -Werror) and called from the
 * C++ tests, so a C or Objective-C engine plugin can use the header as it is. */
#include "fovea/client/handoff/fovea_handoff.h"

/* Copies the newest frame's point count and first texel's region through the C helpers. */
int fovea_c_read_latest(const void* base, size_t bytes, unsigned* points, unsigned* first_region) {
  fovea_handoff_slot info;
  uint8_t colors[4 * 4];
  float positions[4 * 4];
  unsigned retries = 0;
  if (fovea_handoff_check(base, bytes) != NULL) return -1;
  if (!fovea_handoff_copy_latest(base, &info, positions, colors, 4, 8, &retries)) return 0;
  *points = info.point_count;
  *first_region = info.point_count ? colors[3] : 255u;
  return 1;
}
