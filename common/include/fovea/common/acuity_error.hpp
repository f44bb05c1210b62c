#pragma once
// The perceptual cost of a foveated cloud, a metric the paper lacks: the share of reference points
// whose error, seen from the eye, exceeds the eye's minimum angle of resolution at their
// eccentricity (Eq. 1). Pure, thread-safe.
#include <span>

#include "fovea/common/foveation.hpp"
#include "fovea/common/partition.hpp"
#include "fovea/common/point.hpp"

namespace fovea {

struct AcuityError {
  double share = 0;             ///< fraction of reference points with angular error > MAR(E)
  double fovea_share = 0;       ///< the same over the points inside the 5° fovea cone
  std::size_t points = 0, fovea_points = 0;
};

/// For every reference point p: E = angle between p − H and the gaze L; error = distance to the
/// nearest point of `test`; angular error = atan(error / |p − H|). A point counts when the angular
/// error exceeds MAR(E) = m·E + MAR0. Points at the eye are skipped. Throws std::invalid_argument
/// for an empty cloud or a zero gaze.
AcuityError acuity_error_share(std::span<const Point> reference, std::span<const Point> test, const GazeRay& ray,
                               const AcuityModel& acuity);

}  // namespace fovea
