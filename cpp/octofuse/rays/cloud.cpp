// The point-cloud ray source: world-frame points seen from an origin (OctoMap's
// insertPointCloud input), and what every source shares.
#include "octofuse/rays/sources.hpp"

#include <limits>

namespace octofuse {

void detail::checkCount(std::size_t n, const char* what) {
  if (n > kMaxRayInputs)
    throw InvalidArgument(std::string("too many ") + what + " for one insert (" +
                          std::to_string(n) + "; at most 2^31 - 1)");
}

octomap::point3d sensorOrigin(const KeySpace& space, double x, double y, double z,
                              const char* what) {
  octomap::point3d origin;
  if (!space.floatPoint(x, y, z, origin)) {
    std::ostringstream msg;
    msg << what << " outside the map's key range (+-" << space.extent()
        << " m, or not finite)";
    throw InvalidArgument(msg.str());
  }
  return origin;
}

template <typename T>
RaySet cloudRays(const KeySpace& space, const T* xyz, std::size_t n, const double origin[3],
                 const InsertOptions& options, const InsertExtras& extras, int threads) {
  detail::checkCount(n, "points");
  const float* sigma = extras.sigma;
  RaySet set;
  set.origin = sensorOrigin(space, origin[0], origin[1], origin[2], "origin is");
  set.cut_range = options.max_range ? *options.max_range : -1.0;
  detail::fillInParallel(space, set, {n, 1, 65536}, sigma != nullptr, options.discretize,
                         extras.rgb, threads,
                         [&](std::size_t begin, std::size_t end, detail::RayWriter& chunk) {
    detail::RayWriter out = chunk;  // (a local: its count stays in a register)
    for (std::size_t i = begin; i < end; ++i) {
      octomap::point3d p;
      if (!space.floatPoint(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], p)) {
        ++out.stats.dropped;  // non-finite or outside the key range
        continue;
      }
      out.add(p, static_cast<std::uint32_t>(i), true,
              sigma ? detail::measuredSigma(sigma, i) : 0.0f);
    }
    chunk = out;
  });
  return set;
}

template RaySet cloudRays<float>(const KeySpace&, const float*, std::size_t, const double*,
                                 const InsertOptions&, const InsertExtras&, int);
template RaySet cloudRays<double>(const KeySpace&, const double*, std::size_t, const double*,
                                  const InsertOptions&, const InsertExtras&, int);

}  // namespace octofuse
