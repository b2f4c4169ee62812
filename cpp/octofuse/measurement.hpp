// What one insertion is given, as every stage of the pipeline reads it: the sensor's pose,
// its geometry (a pinhole camera, a scanner's beam layout), the insert's options, and what
// it reports back. Plain structs, the same in C++ and in the Python binding.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <vector>

namespace octofuse {

/// An input the core refuses; the message names the argument and the problem.
class InvalidArgument : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

/// A rigid sensor-to-world transform: world = rotation (row-major) * p + translation.
struct Pose {
  double rotation[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  double translation[3] = {0, 0, 0};
};

/// What one insertion did. Every input element is counted in exactly one of
/// hits, free_rays, no_information, dropped.
struct InsertStats {
  std::size_t hits = 0;            ///< rays ending in an occupied voxel
  std::size_t free_rays = 0;       ///< rays beyond max range / without return: clear only
  std::size_t no_information = 0;  ///< pixels/beams ignored by the range rules (0, NaN, < min)
  std::size_t dropped = 0;         ///< non-finite, outside the key range, or a ray too long
  std::size_t free_voxels = 0;     ///< distinct voxels updated as free
  std::size_t occupied_voxels = 0; ///< distinct voxels updated as occupied
  // Where the insertion's time went (milliseconds, steady_clock; not part of the counts'
  // equality). The rest of an insertion's time is the input's conversion and checks.
  double trace_ms = 0;      ///< rays' keys into the key sets (projective: the frustum's voxels)
  double partition_ms = 0;  ///< key sets merged into the update set, aborts, shard buckets
  double update_ms = 0;     ///< the tree update: paths to the shards and the shards
  double compose_ms = 0;    ///< the nodes above the shards settled
  double color_ms = 0;      ///< colour maps: the points' colours into their nodes
  /// Whether a projective integrator found the free space (method kProjective, and it did not
  /// trace the rays instead); like the times, not part of the counts' equality.
  bool projected = false;
};


/// A pinhole depth camera: intrinsics (pixels) and depth units (depth = value / depth_scale
/// metres). The image is in the optical frame: z forward, x right, y down.
struct PinholeCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double depth_scale = 1.0;
};

/// A scanner's beams: a range image of rings x columns, ring r at elevation[r] and column c
/// at azimuth[c] (radians; azimuth counter-clockwise from +x about +z, elevation up from the
/// x-y plane, in the sensor frame: x forward, y left, z up). A 2D laser is one ring at
/// elevation 0. `directions` (3 per beam, unit, sensor frame), when not empty, gives each beam
/// its own direction instead (an Ouster's per-beam intrinsics, a scan with its own angles).
struct BeamLayout {
  std::vector<double> azimuth;
  std::vector<double> elevation = {0.0};
  std::vector<double> directions;
  std::size_t beams() const {
    return directions.empty() ? azimuth.size() * elevation.size() : directions.size() / 3;
  }
};

/// What min_range / max_range of a depth image measure: its pixels' depth z, or the
/// Euclidean length of their rays (OctoMap's insertPointCloud convention).
enum class RangeMode { kDepth = 0, kRay = 1 };
/// How a depth image's or a LiDAR range image's free space is found: every pixel's or beam's
/// ray traced, or the voxels in reach projected into the image (integrate/projective.cpp,
/// integrate/projective_scan.cpp).
enum class Method { kExact = 0, kProjective = 1 };

/// One insert's options, for every sensor kind (fields a kind does not use are ignored).
struct InsertOptions {
  std::optional<double> prob_hit;   ///< the sensor's hit probability; none: the map's
  std::optional<double> prob_miss;  ///< the sensor's miss probability; none: the map's
  double min_range = 0.0;           ///< metres: nearer readings give no information
  std::optional<double> max_range;  ///< metres: farther readings only clear up to it; none: unlimited (clouds)
  bool discretize = false;          ///< OctoMap's discretize: one ray per end voxel
  Method method = Method::kExact;   ///< depth images and range images (scans of 2+ rings)
  std::size_t stride = 1;           ///< depth images: every stride-th pixel in both directions
  RangeMode range_mode = RangeMode::kDepth;  ///< depth images
};

/// Per-element data that rides along an insert's input (null when absent): the range model's
/// measurement σ (metres; of the depth for images, of the range for scans and clouds) and the
/// colours of a colour map (3 per element).
struct InsertExtras {
  const float* sigma = nullptr;
  const std::uint8_t* rgb = nullptr;
};

}  // namespace octofuse
