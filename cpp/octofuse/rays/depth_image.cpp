// The depth-image ray source: every stride-th pixel back-projected through the pinhole
// camera, then into the world by the pose.
#include <cmath>

#include "octofuse/rays/eight_pixels.hpp"
#include "octofuse/rays/eight_rays.hpp"
#include "octofuse/rays/sources.hpp"
#include "octofuse/util/vector_kernels.hpp"

namespace octofuse {

using detail::addRay;
using detail::toWorld;

#ifdef OCTOFUSE_EIGHT_PIXELS
namespace {

OCTOFUSE_AVX512_BEGIN

// A row's rays with depth ranges, eight pixels at a time: the columns 0, stride, ... of the
// first 8 `groups` pixels of row v, depths raw[...]. A lane whose end is within the fast
// bounds (backProjectEight) and whose ray passes RayFinish's first test (EightRays) is
// written here; any other by `part.add` (RayFinish's exact test) or, outside the fast
// bounds, by `pixel` (the scalar way); all in input order.
template <class Pixel>
void rowRaysEight(const BackProjection& b, const double* raw, std::size_t groups,
                  std::size_t stride, std::size_t v, std::size_t width, detail::RayWriter& part,
                  Pixel&& pixel) {
  EightRays rays(part);
  EightPixels e;
  for (std::size_t g = 0; g < groups; ++g) {
    backProjectEight(b, raw + 8 * g, static_cast<double>(8 * g * stride),
                     static_cast<double>(stride), static_cast<double>(v), e);
    const __m256 end[3] = {_mm256_load_ps(e.end[0]), _mm256_load_ps(e.end[1]),
                           _mm256_load_ps(e.end[2])};
    const __mmask8 direct = rays.pass(end, e.fast);
    part.stats.no_information += static_cast<std::size_t>(__builtin_popcount(~e.valid & 0xffu));
    for (unsigned bits = e.valid; bits; bits &= bits - 1) {
      const int k = __builtin_ctz(bits);
      const std::size_t u = (8 * g + static_cast<std::size_t>(k)) * stride;
      const bool hit = (e.hit >> k) & 1;
      const octomap::point3d p(e.end[0][k], e.end[1][k], e.end[2][k]);
      const std::uint32_t index = static_cast<std::uint32_t>(v * width + u);
      if ((direct >> k) & 1) {
        detail::RayWriter::store(part.rays + part.count, p, index, hit);
        ++part.count;
        ++(hit ? part.stats.hits : part.stats.free_rays);
      } else if ((e.fast >> k) & 1) {
        part.add(p, index, hit, 0.0f);
      } else {
        pixel(u);
      }
    }
  }
}

OCTOFUSE_AVX512_END

}  // namespace
#endif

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
#ifdef OCTOFUSE_EIGHT_PIXELS
  // depth ranges without σ or discretize: eight pixels at once where the CPU runs the AVX-512
  // kernels (rowRaysEight: the same rays, in the same order)
  const bool eight = vectorKernels() == VectorKernels::kAvx512 && !ray_range && !sigma &&
                     !options.discretize;
  const BackProjection projection{camera.depth_scale, fx, fy, cx, cy, min_range, max_range,
                                  false, pose.rotation, pose.translation, space.keyFactor(),
                                  space.keySafe()};
#endif
  // a bound on a band of rows' rays: the pixels measured (z > 0) and, with depth ranges, not
  // below min_range (in the raw values, with a margin for the division's rounding: a relative
  // 2^-53 while min_range and min_range * scale are normal numbers; otherwise (a subnormal
  // min_range, whose z rounds by a whole unit; a product that overflows) every raw value
  // above 0 is counted)
  const double scale = camera.depth_scale;
  const double product = min_range * scale;
  const bool margin = (min_range == 0.0 || std::isnormal(min_range)) &&
                      (product == 0.0 || std::isnormal(product));
  const double lowest = ray_range || !margin ? 0.0 : product * (1.0 - 1e-9);
  auto bound = [&](std::size_t first, std::size_t last) {
    std::size_t rays = 0;
    for (std::size_t v = first * stride; v < last * stride && v < height; v += stride) {
      const T* row = depth + v * width;
      for (std::size_t u = 0; u < width; u += stride)
        rays += row[u] > T(0) && static_cast<double>(row[u]) >= lowest;
    }
    return rays;
  };
  detail::Chunks chunks{rows, columns, 64};
  if (scale > 0.0 && scale < 1e300) chunks.bound = bound;  // (else a pixel > 0 may give z = 0)
  detail::fillInParallel(space, set, chunks, sigma != nullptr, options.discretize,
                         extras.rgb, threads,
                         [&](std::size_t first, std::size_t last, detail::RayWriter& part) {
#ifdef OCTOFUSE_EIGHT_PIXELS
    std::vector<double> raw(eight ? columns : 0);  // a row's depths
#endif
    for (std::size_t v = first * stride; v < last * stride && v < height; v += stride) {
      const T* row = depth + v * width;
      auto pixel = [&](std::size_t u) {
        const std::size_t pixel = v * width + u;
        double z = static_cast<double>(row[u]) / camera.depth_scale;
        if (!(z > 0.0)) {  // 0, NaN, negative: no information
          ++part.stats.no_information;
          return;
        }
        bool hit = true;
        if (ray_range) {
          const double x = (static_cast<double>(u) - cx) * z / fx;
          const double y = (static_cast<double>(v) - cy) * z / fy;
          const double length = std::sqrt(x * x + y * y + z * z);
          if (length < min_range) {
            ++part.stats.no_information;
            return;
          }
          // σ of the depth z, along the ray: the ray is |(x, y, z)| / z times longer
          const float along = sigma ? static_cast<float>(detail::measuredSigma(sigma, pixel) *
                                                         length / z)
                                    : 0.0f;
          addRay(space, part, toWorld(pose, x, y, z), true, pixel, along);
          return;
        }
        if (z < min_range) {  // too close: no information
          ++part.stats.no_information;
          return;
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
      };
      std::size_t u = 0;
#ifdef OCTOFUSE_EIGHT_PIXELS
      if (eight) {
        const std::size_t groups = columns / 8;
        for (std::size_t i = 0; i < 8 * groups; ++i) raw[i] = static_cast<double>(row[i * stride]);
        rowRaysEight(projection, raw.data(), groups, stride, v, width, part, pixel);
        u = 8 * groups * stride;
      }
#endif
      for (; u < width; u += stride) pixel(u);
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
