// Helpers the ray sources share (internal to rays/).
#pragma once

#include "octofuse/rays/rays.hpp"

#include <cmath>
#include <sstream>
#include <string>

namespace octofuse::detail {

/// A sensor-frame point into the world frame by a pose, in double: the one transform.
struct WorldPoint {
  double x, y, z;
};
inline WorldPoint toWorld(const Pose& pose, double x, double y, double z) {
  const double* r = pose.rotation;
  const double* t = pose.translation;
  return WorldPoint{r[0] * x + r[1] * y + r[2] * z + t[0], r[3] * x + r[4] * y + r[5] * z + t[1],
                    r[6] * x + r[7] * y + r[8] * z + t[2]};
}

/// The range model's σ of one measured element: finite and > 0, or InvalidArgument.
inline float measuredSigma(const float* sigma, std::size_t i) {
  const double s = sigma[i];
  if (!(std::isfinite(s) && s > 0.0)) {
    std::ostringstream msg;
    msg << "sigma must be finite and > 0 for every measured pixel, beam or point, got " << s;
    throw InvalidArgument(msg.str());
  }
  return static_cast<float>(s);
}

/// Appends a ray ending at world point e (dropped, counted, when outside the key range).
inline void addRay(const KeySpace& space, RaySet& set, const WorldPoint& e, bool hit,
                   std::size_t index, const float* sigma, float along) {
  octomap::point3d end;
  if (!space.floatPoint(e.x, e.y, e.z, end)) {
    ++set.stats.dropped;
    return;
  }
  set.rays.push_back(Ray{end, hit, static_cast<std::uint32_t>(index)});
  if (sigma) set.sigma.push_back(along);
}

/// Inputs are indexed by 32 bits.
void checkCount(std::size_t n, const char* what);

}  // namespace octofuse::detail
