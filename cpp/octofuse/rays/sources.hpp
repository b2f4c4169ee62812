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

/// Where a ray source writes the rays of one chunk of its input: in place, at the chunk's
/// share of the set's vectors, with the chunk's counts.
struct RayWriter {
  Ray* rays = nullptr;
  float* sigma = nullptr;  ///< (with a range model)
  std::size_t count = 0;
  InsertStats stats;
  void add(const Ray& ray, float along) {
    rays[count] = ray;
    if (sigma) sigma[count] = along;
    ++count;
  }
};

/// Adds a ray ending at world point e (dropped, counted, when outside the key range).
inline void addRay(const KeySpace& space, RayWriter& out, const WorldPoint& e, bool hit,
                   std::size_t index, float along) {
  octomap::point3d end;
  if (!space.floatPoint(e.x, e.y, e.z, end)) {
    ++out.stats.dropped;
    return;
  }
  out.add(Ray{end, hit, static_cast<std::uint32_t>(index)}, along);
}

/// Runs a ray source over input items [0, n) (points, image rows, beams) in contiguous chunks
/// on up to `threads` threads. Each item gives at most `per_item` rays; a chunk writes its
/// rays (and σ, when `weighted`) in place, at its items' share of the set's vectors, and
/// counts into its own stats; then the chunks' rays are moved together, in input order (only
/// the chunks after one that dropped a ray move). fill(begin, end, writer) adds the rays of
/// items [begin, end) to the writer.
template <class Fill>
void fillInParallel(RaySet& set, std::size_t n, std::size_t per_item, bool weighted,
                    int threads, std::size_t min_chunk, Fill&& fill) {
  const std::size_t parts = std::clamp<std::size_t>(n / std::max<std::size_t>(min_chunk, 1), 1,
                                                    static_cast<std::size_t>(std::max(threads, 1)));
  set.rays.resize(n * per_item);
  if (weighted) set.sigma.resize(n * per_item);
  std::vector<RayWriter> part(parts);
  auto first = [&](std::size_t p) { return n * p / parts; };
  for (std::size_t p = 0; p < parts; ++p) {
    part[p].rays = set.rays.data() + first(p) * per_item;
    if (weighted) part[p].sigma = set.sigma.data() + first(p) * per_item;
  }
  if (parts == 1) fill(std::size_t{0}, n, part[0]);
  else runParallel(parts, [&](std::size_t p) { fill(first(p), first(p + 1), part[p]); });
  std::size_t total = 0;
  for (std::size_t p = 0; p < parts; ++p) {
    const std::size_t at = first(p) * per_item, count = part[p].count;
    if (total != at) {
      std::move(set.rays.begin() + at, set.rays.begin() + at + count, set.rays.begin() + total);
      if (weighted)
        std::move(set.sigma.begin() + at, set.sigma.begin() + at + count,
                  set.sigma.begin() + total);
    }
    total += count;
    set.stats.no_information += part[p].stats.no_information;
    set.stats.dropped += part[p].stats.dropped;
  }
  set.rays.resize(total);
  if (weighted) set.sigma.resize(total);
}

/// Inputs are indexed by 32 bits.
void checkCount(std::size_t n, const char* what);

}  // namespace octofuse::detail
