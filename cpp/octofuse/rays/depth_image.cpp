// The depth-image ray source: every stride-th pixel back-projected through the pinhole
// camera, then into the world by the pose.
#include "octofuse/rays/sources.hpp"

namespace octofuse {

using detail::addRay;
using detail::toWorld;

template <typename T>
RaySet depthRays(const KeySpace& space, const T* depth, std::size_t height, std::size_t width,
                 const PinholeCamera& camera, const Pose& pose, const InsertOptions& options,
                 const InsertExtras& extras, int threads) {
  detail::checkCount(height * width, "depth image pixels");
  const float* sigma = extras.sigma;
  const double fx = camera.fx, fy = camera.fy, cx = camera.cx, cy = camera.cy;
  const double min_range = options.min_range, max_range = *options.max_range;
  const bool ray_range = options.range_mode == RangeMode::kRay;
  const std::size_t stride = options.stride;
  RaySet set;
  set.origin = sensorOrigin(space, pose.translation[0], pose.translation[1],
                            pose.translation[2], "pose puts the camera");
  // OctoMap's convention in ray mode: the ranges are Euclidean, and max_range is applied to
  // the back-projected cloud exactly as insertPointCloud applies its maxrange
  if (ray_range) set.cut_range = max_range;
  const std::size_t rows = (height + stride - 1) / stride;
  const std::size_t columns = (width + stride - 1) / stride;
  detail::fillInParallel(space, set, {rows, columns, 64}, sigma != nullptr, options.discretize,
                         extras.rgb, threads,
                         [&](std::size_t first, std::size_t last, detail::RayWriter& part) {
    for (std::size_t v = first * stride; v < last * stride && v < height; v += stride) {
      const T* row = depth + v * width;
      for (std::size_t u = 0; u < width; u += stride) {
        const std::size_t pixel = v * width + u;
        double z = static_cast<double>(row[u]) / camera.depth_scale;
        if (!(z > 0.0)) {  // 0, NaN, negative: no information
          ++part.stats.no_information;
          continue;
        }
        bool hit = true;
        if (ray_range) {
          const double x = (static_cast<double>(u) - cx) * z / fx;
          const double y = (static_cast<double>(v) - cy) * z / fy;
          const double length = std::sqrt(x * x + y * y + z * z);
          if (length < min_range) {
            ++part.stats.no_information;
            continue;
          }
          // σ of the depth z, along the ray: the ray is |(x, y, z)| / z times longer
          const float along = sigma ? static_cast<float>(detail::measuredSigma(sigma, pixel) *
                                                         length / z)
                                    : 0.0f;
          addRay(space, part, toWorld(pose, x, y, z), true, pixel, along);
          continue;
        }
        if (z < min_range) {  // too close: no information
          ++part.stats.no_information;
          continue;
        }
        hit = z <= max_range;
        if (!hit) z = max_range;
        const double x = (static_cast<double>(u) - cx) * z / fx;
        const double y = (static_cast<double>(v) - cy) * z / fy;
        float along = 0.0f;
        if (sigma && hit)
          along = static_cast<float>(detail::measuredSigma(sigma, pixel) *
                                     std::sqrt(x * x + y * y + z * z) / z);
        addRay(space, part, toWorld(pose, x, y, z), hit, pixel, along);
      }
      part.colorWritten();  // (the row's colour points, while its rays are in cache)
    }
  });
  return set;
}

#define OCTOFUSE_INSTANTIATE(T)                                                              \
  template RaySet depthRays<T>(const KeySpace&, const T*, std::size_t, std::size_t,          \
                               const PinholeCamera&, const Pose&, const InsertOptions&,      \
                               const InsertExtras&, int);
OCTOFUSE_INSTANTIATE(float)
OCTOFUSE_INSTANTIATE(double)
OCTOFUSE_INSTANTIATE(std::uint16_t)
#undef OCTOFUSE_INSTANTIATE

}  // namespace octofuse
