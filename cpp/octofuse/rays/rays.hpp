// Stage 1 of every insertion: a measurement becomes rays. One ray source per sensor kind
// (rays/cloud.cpp, rays/depth_image.cpp, rays/scan.cpp), each with the one range rule:
// below min range no information; no return or beyond max range: a ray that only clears,
// up to max range. Then finishRays (rays/finish.cpp): OctoMap's discretize, its Euclidean
// max-range cut, and the rays OctoMap cannot trace dropped.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/measurement.hpp"
#include "octofuse/rays/colors.hpp"
#include "octofuse/rays/key_space.hpp"

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <type_traits>
#include <utility>
#include <vector>

namespace octofuse {

/// A ray's end: OctoMap's float point, held as plain floats so that a ray needs no
/// construction (a ray vector grows without writing what the ray sources write next).
struct RayEnd {
  float xyz[3];
  RayEnd() = default;
  RayEnd(const octomap::point3d& p) : xyz{p.x(), p.y(), p.z()} {}  // NOLINT: a point3d
  operator octomap::point3d() const { return octomap::point3d(xyz[0], xyz[1], xyz[2]); }
  float x() const { return xyz[0]; }
  float y() const { return xyz[1]; }
  float z() const { return xyz[2]; }
  float operator()(int i) const { return xyz[i]; }
  octomap::point3d operator-(const octomap::point3d& o) const {
    return octomap::point3d(*this) - o;
  }
};

/// One ray from the set's origin: it clears the voxels it crosses (its end voxel excluded)
/// and, if `hit`, marks its end voxel occupied. `index` is the input element it came from
/// (point, pixel or beam), for the colours of a colour map. 16 bytes: the stages read and
/// write every ray, and a frame's rays do not stay in a core's cache.
struct Ray {
  RayEnd end;
  std::uint32_t index : 31;
  std::uint32_t hit : 1;
};
static_assert(sizeof(Ray) == 16);
/// Inputs are indexed by 31 bits.
constexpr std::size_t kMaxRayInputs = (std::size_t{1} << 31) - 1;

/// An allocator that default-initialises (a vector of rays grows without writing them).
template <class T>
struct DefaultInitAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  DefaultInitAllocator() = default;
  template <class U>
  DefaultInitAllocator(const DefaultInitAllocator<U>&) noexcept {}  // NOLINT: rebinding
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};
using RayVector = std::vector<Ray, DefaultInitAllocator<Ray>>;

/// A thread's spare ray vectors: a RaySet takes the largest when it is made and gives its own
/// back when it ends (capacity kept, up to a bound), so a thread's inserts after the first
/// fill pages they have already touched instead of faulting in fresh ones.
RayVector spareRays();
void keepRays(RayVector&& rays);

/// The rays of one measurement, from one origin (the sensor's position, in OctoMap's float).
struct RaySet {
  RaySet() : rays(spareRays()) {}
  ~RaySet() { keepRays(std::move(rays)); }
  RaySet(RaySet&&) = default;
  RaySet& operator=(RaySet&&) = default;

  octomap::point3d origin;
  RayVector rays;
  /// With a range model: one σ per ray (metres, along the ray; 0 for rays without return,
  /// whose evidence is not weighted). Empty with OctoMap's constant model.
  std::vector<float> sigma;
  /// A Euclidean max range finishRays still applies (clouds and depth images in ray mode,
  /// as OctoMap's insertPointCloud cuts rays), or < 0.
  double cut_range = -1.0;
  /// no_information, dropped, hits and free_rays, counted as the rays are made and finished.
  InsertStats stats;
  /// Whether the last rule was applied (as the source wrote the rays, without discretize).
  bool finished = false;
  /// A colour insert's colour points (cloud and depth-image sources; empty otherwise).
  ColorBatch colors;
  /// The box of the origin and the rays' ends (per axis, float), and (once finished) the sum
  /// of the rays' L1 lengths (metres).
  struct Extent {
    float lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    double l1 = 0.0;
    void add(const octomap::point3d& p) {
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], p(a));
        hi[a] = std::max(hi[a], p(a));
      }
    }
    void merge(const Extent& o) {
      for (int a = 0; a < 3; ++a) {
        lo[a] = std::min(lo[a], o.lo[a]);
        hi[a] = std::max(hi[a], o.hi[a]);
      }
      l1 += o.l1;
    }
  } extent;
};

/// A sensor position in the key range, as OctoMap's float point; throws InvalidArgument
/// naming `what` (a cloud's origin, a camera's or scanner's pose) otherwise.
octomap::point3d sensorOrigin(const KeySpace& space, double x, double y, double z,
                              const char* what);

/// World-frame points (n x 3) seen from `origin`; max_range (Euclidean) is applied by
/// finishRays. extras.sigma: one per point (of the range) or null; extras.rgb: the points'
/// colours (n x 3) for the set's colour points, or null. Built on up to `threads` threads
/// (the same set on any number).
template <typename T>
RaySet cloudRays(const KeySpace& space, const T* xyz, std::size_t n, const double origin[3],
                 const InsertOptions& options, const InsertExtras& extras, int threads);

/// A depth image (h x w, row-major) back-projected through the camera and the pose: the one
/// back-projection of every depth-image insert (exact, projective's hits, colour);
/// extras.sigma per pixel, extras.rgb (h x w x 3) the pixels' colours, or null.
template <typename T>
RaySet depthRays(const KeySpace& space, const T* depth, std::size_t height, std::size_t width,
                 const PinholeCamera& camera, const Pose& pose, const InsertOptions& options,
                 const InsertExtras& extras, int threads);

/// A scan or range image (rings x columns, ring-major; metres) of a scanner with `layout`.
/// NaN, 0, negative and below min_range: no information; +inf and >= max_range: no return.
template <typename T>
RaySet scanRays(const KeySpace& space, const T* ranges, const BeamLayout& layout,
                const Pose& pose, const InsertOptions& options, const float* sigma);

/// OctoMap's computeDiscreteUpdate (with `discretize`: one ray per end voxel, the first seen,
/// hits and rays without return apart, ending at the voxel's centre), then cut_range (a ray
/// longer is cut there and only clears), then the rays computeRayKeys cannot trace dropped;
/// hits and free rays counted.
void finishRays(const KeySpace& space, RaySet& set, bool discretize, int threads);

}  // namespace octofuse
