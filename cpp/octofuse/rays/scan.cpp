// The scanner ray source: 2D laser scans (one ring) and spinning multi-beam LiDAR range
// images (rings x columns), each beam along its direction in the sensor frame.
#include "octofuse/rays/sources.hpp"

namespace octofuse {

using detail::addRay;
using detail::toWorld;

template <typename T>
RaySet scanRays(const KeySpace& space, const T* ranges, const BeamLayout& layout,
                const Pose& pose, const InsertOptions& options, const float* sigma) {
  const std::size_t n = layout.beams();
  detail::checkCount(n, "beams");
  const double min_range = options.min_range, max_range = *options.max_range;
  RaySet set;
  set.origin = sensorOrigin(space, pose.translation[0], pose.translation[1],
                            pose.translation[2], "pose puts the scanner");
  // each beam's unit direction: cos(e) cos(a), cos(e) sin(a), sin(e) (a 2D laser's e = 0
  // gives exactly cos(a), sin(a), 0)
  const std::size_t columns = layout.directions.empty() ? layout.azimuth.size() : n;
  std::vector<double> cos_a, sin_a;
  if (layout.directions.empty()) {
    cos_a.resize(columns);
    sin_a.resize(columns);
    for (std::size_t c = 0; c < columns; ++c) {
      cos_a[c] = std::cos(layout.azimuth[c]);
      sin_a[c] = std::sin(layout.azimuth[c]);
    }
  }
  detail::fillInParallel(space, set, {n, 1, std::max<std::size_t>(n, 1)}, sigma != nullptr,
                         options.discretize, nullptr, 1,
                         [&](std::size_t begin, std::size_t end, detail::RayWriter& out) {
    for (std::size_t i = begin; i < end; ++i) {
      double r = static_cast<double>(ranges[i]);
      if (!(r > 0.0) || r < min_range) {  // NaN, 0, negative (-inf), too close
        ++out.stats.no_information;
        continue;
      }
      const bool hit = r < max_range;  // +inf and >= max_range: no return
      if (!hit) r = max_range;
      double dx, dy, dz;
      if (layout.directions.empty()) {
        const std::size_t ring = i / columns, column = i % columns;
        const double e = layout.elevation[ring];
        const double ce = std::cos(e);
        dx = ce * cos_a[column];
        dy = ce * sin_a[column];
        dz = std::sin(e);
      } else {
        dx = layout.directions[3 * i];
        dy = layout.directions[3 * i + 1];
        dz = layout.directions[3 * i + 2];
      }
      const float along = sigma && hit ? detail::measuredSigma(sigma, i) : 0.0f;
      addRay(space, out, toWorld(pose, r * dx, r * dy, r * dz), hit, i, along);
    }
  });
  return set;
}

#define OCTOFUSE_INSTANTIATE(T)                                                              \
  template RaySet scanRays<T>(const KeySpace&, const T*, const BeamLayout&, const Pose&,     \
                              const InsertOptions&, const float*);
OCTOFUSE_INSTANTIATE(float)
OCTOFUSE_INSTANTIATE(double)
#undef OCTOFUSE_INSTANTIATE

}  // namespace octofuse
