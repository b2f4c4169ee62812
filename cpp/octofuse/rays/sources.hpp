// Helpers the ray sources share (internal to rays/).
#pragma once

#include "octofuse/rays/rays.hpp"
#include "octofuse/util/parallel.hpp"

#include <algorithm>
#include <vector>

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

/// Runs a ray source over input items [0, n) (points, image rows) in contiguous chunks on up
/// to `threads` threads, each chunk's rays, σ and counts into a part of its own, then joins the
/// parts in input order: the RaySet one pass gives. fill(begin, end, part) appends the rays
/// of items [begin, end) to part.rays (and part.sigma) and counts into part.stats.
template <class Fill>
void fillInParallel(RaySet& set, std::size_t n, int threads, std::size_t min_chunk, Fill&& fill) {
  const std::size_t parts = std::clamp<std::size_t>(n / std::max<std::size_t>(min_chunk, 1), 1,
                                                    static_cast<std::size_t>(std::max(threads, 1)));
  if (parts == 1) {
    fill(std::size_t{0}, n, set);
    return;
  }
  std::vector<RaySet> part(parts);
  runParallel(parts, [&](std::size_t p) { fill(n * p / parts, n * (p + 1) / parts, part[p]); });
  std::size_t rays = 0, sigmas = 0;
  for (const RaySet& r : part) {
    rays += r.rays.size();
    sigmas += r.sigma.size();
  }
  // the first part's vector becomes the set's if it holds them all; the set's (a spare) goes
  // back with the parts
  std::size_t from = 0;
  if (part[0].rays.capacity() >= rays || set.rays.capacity() < rays) {
    std::swap(set.rays, part[0].rays);
    from = 1;
  }
  set.sigma = std::move(part[0].sigma);
  set.rays.reserve(rays);
  set.sigma.reserve(sigmas);
  for (std::size_t p = 0; p < parts; ++p) {
    if (p >= from) set.rays.insert(set.rays.end(), part[p].rays.begin(), part[p].rays.end());
    if (p > 0) set.sigma.insert(set.sigma.end(), part[p].sigma.begin(), part[p].sigma.end());
    set.stats.no_information += part[p].stats.no_information;
    set.stats.dropped += part[p].stats.dropped;
  }
}

/// Inputs are indexed by 32 bits.
void checkCount(std::size_t n, const char* what);

}  // namespace octofuse::detail
