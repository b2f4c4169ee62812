// A sensor-frame point into the world frame by a Pose, in double: the one back-projection
// arithmetic of the depth-image and scan inserts (and the colour pass that follows them).
#pragma once

#include "octofuse/occupancy_map.hpp"

namespace octofuse {

struct Point {
  double x, y, z;
};

inline Point transform(const Pose& pose, double x, double y, double z) {
  const double* r = pose.rotation;
  const double* t = pose.translation;
  return Point{r[0] * x + r[1] * y + r[2] * z + t[0], r[3] * x + r[4] * y + r[5] * z + t[1],
               r[6] * x + r[7] * y + r[8] * z + t[2]};
}

}  // namespace octofuse
