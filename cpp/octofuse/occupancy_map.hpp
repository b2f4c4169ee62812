// The octofuse core: one OctoMap occupancy octree and the ways sensors update it.
// Knows nothing of Python; the binding file (cpp/bindings.cpp) exposes it.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/constants.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <shared_mutex>
#include <stdexcept>
#include <string>
#include <vector>

namespace octofuse {

/// An input the core refuses; the message names the argument and the problem.
class InvalidArgument : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

/// A tree file or byte string that is not a valid OctoMap tree.
class InvalidTreeData : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The map's binary Bayes filter: its default inverse sensor model (each insert may bring
/// its sensor's own, an UpdateModel), the clamping bounds and the occupancy threshold.
/// Probabilities; OctoMap's defaults.
struct MapModel {
  double prob_hit = kDefaultProbHit;
  double prob_miss = kDefaultProbMiss;
  double clamp_min = kDefaultClampMin;
  double clamp_max = kDefaultClampMax;
  double occupancy_threshold = kDefaultOccupancyThreshold;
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
};

/// One sensor's inverse sensor model for one insert (probabilities); NaN means "use the
/// map's default".
struct UpdateModel {
  double prob_hit;
  double prob_miss;
};

/// Leaf nodes of the tree as flat arrays.
struct Leaves {
  std::vector<double> centers;  ///< 3 per leaf
  std::vector<double> sizes;    ///< edge length, metres
  std::vector<float> log_odds;
};

enum class LeafFilter { kAll = 0, kOccupied = 1, kFree = 2 };

struct TreeStats {
  double resolution = 0.0;       ///< metres
  std::size_t nodes = 0;
  std::size_t leaves = 0;
  std::size_t occupied_leaves = 0;
  std::size_t free_leaves = 0;
  std::size_t memory_bytes = 0;
  double occupied_volume = 0.0;  ///< m^3
  double free_volume = 0.0;      ///< m^3
};

/// One OctoMap OcTree with thread-safe, validated insertion and vectorised queries.
/// Insertions take an exclusive lock, queries a shared one; none touches Python.
class OccupancyMap {
 public:
  OccupancyMap(double resolution, const MapModel& model, int threads);

  double resolution() const { return tree_->getResolution(); }
  const MapModel& model() const { return model_; }
  int threads() const { return threads_; }
  void setThreads(int threads);

  /// World-frame points (n x 3, row-major) seen from `origin`, OctoMap's insertPointCloud
  /// semantics: free keys along each ray (end excluded), the end key occupied, a key in
  /// both occupied, each key updated once; rays longer than max_range (if > 0) are cut
  /// there and only clear. Non-finite points and points outside the key range are dropped.
  template <typename T>
  InsertStats insertPointCloud(const T* xyz, std::size_t n, const double origin[3],
                               double max_range, bool discretize, UpdateModel update);

  /// A depth image (h x w, row-major) in the optical frame (z forward, x right, y down);
  /// depth = value / depth_scale metres. 0, NaN and a range < min_range give no
  /// information; a range > max_range clears the pixel's ray up to max_range. The ranges
  /// are depths (z) or, with ray_range, Euclidean along the ray (insertPointCloud's maxrange
  /// on the back-projected cloud, byte for byte).
  template <typename T>
  InsertStats insertDepthImage(const T* depth, std::size_t height, std::size_t width,
                               double depth_scale, double fx, double fy, double cx, double cy,
                               const Pose& pose, double min_range, double max_range,
                               std::size_t stride, bool discretize, bool ray_range,
                               UpdateModel update);

  /// The fast depth-image path: free space by projecting every voxel of the camera's
  /// frustum into the image (free when its centre lies in front of the measured depth, or of
  /// max_range where the depth is beyond it) instead of tracing every pixel's ray; occupied
  /// voxels are the end points' keys as in insertDepthImage. The same log-odds rule, each
  /// voxel updated once, occupied wins. Range rules as insertDepthImage.
  template <typename T>
  InsertStats insertDepthImageProjective(const T* depth, std::size_t height, std::size_t width,
                                         double depth_scale, double fx, double fy, double cx,
                                         double cy, const Pose& pose, double min_range,
                                         double max_range, std::size_t stride, bool ray_range,
                                         UpdateModel update);

  /// A 2D laser scan in the laser frame (x forward, y left, beams in the x-y plane).
  /// NaN, 0, negative and < min_range give no information; >= max_range (and +inf) is
  /// a beam without return that clears up to max_range.
  template <typename T>
  InsertStats insertScan(const T* ranges, const double* angles, std::size_t n, const Pose& pose,
                         double min_range, double max_range, UpdateModel update);

  // -- the range-dependent inverse sensor model (range_model.cpp, docs/sensor_models.md):
  // as insertDepthImage / insertScan, with each pixel's or beam's measurement σ (metres;
  // for depth images σ of the depth z, one per pixel of the full image) weighting its hit
  // and miss log-odds. Only measured pixels/beams read their σ, which must be finite, > 0.
  // ray_range: insertDepthImage's range mode.
  template <typename T>
  InsertStats insertDepthImageRanged(const T* depth, const float* sigma, std::size_t height,
                                     std::size_t width, double depth_scale, double fx, double fy,
                                     double cx, double cy, const Pose& pose, double min_range,
                                     double max_range, std::size_t stride, bool discretize,
                                     bool ray_range, UpdateModel update);
  template <typename T>
  InsertStats insertScanRanged(const T* ranges, const float* sigma, const double* angles,
                               std::size_t n, const Pose& pose, double min_range,
                               double max_range, UpdateModel update);

  /// Adds `log_odds` to (or with `set`, sets) the finest voxel at each point, clamped.
  std::size_t updateVoxels(const double* xyz, std::size_t n, const float* log_odds, bool set);

  // -- queries (n points, row-major n x 3)
  void occupancy(const double* xyz, std::size_t n, double* out_probability) const;
  void logOdds(const double* xyz, std::size_t n, float* out_log_odds) const;
  void classify(const double* xyz, std::size_t n, std::int8_t* out_state) const;
  void castRays(const double* origins, const double* directions, std::size_t n, double max_range,
                bool ignore_unknown, std::uint8_t* out_hit, double* out_end) const;
  /// With `expand`, refuses (InvalidArgument, with the count) to return more than
  /// `max_voxels` voxels; the count is taken before anything is allocated.
  Leaves leaves(LeafFilter filter, bool expand, double max_voxels = kDefaultMaxVoxels) const;
  /// How many voxels leaves(filter, expand) returns (a double: it can exceed 2^64).
  double leafCount(LeafFilter filter, bool expand) const;
  bool bounds(double out_min[3], double out_max[3]) const;
  TreeStats stats() const;
  void clear();

  // -- files: the exact bytes OctoMap writes, without changing this map
  std::string binaryBytes() const;  ///< .bt: writeBinary on a copy (max-likelihood, pruned)
  std::string fullBytes() const;    ///< .ot: write() with log-odds
  /// Reads .bt or .ot bytes (recognised by their first line) after validating them.
  static std::unique_ptr<OccupancyMap> fromBytes(const std::string& data, const MapModel& model,
                                                 int threads);

 private:
  struct Ray {
    octomap::point3d end;
    bool hit;
  };

  struct RangedRay {
    octomap::point3d end;
    float sigma;  ///< along the ray, metres; 0: weights 1 (rays without return)
    bool hit;
  };

  explicit OccupancyMap(std::unique_ptr<octomap::OcTree> tree, const MapModel& model,
                        int threads);
  void applyModel();
  bool inKeyRange(const octomap::point3d& p) const;
  /// coordToKeyChecked, after a check in double that keeps OctoMap's int conversion of
  /// far-away coordinates (undefined behaviour) from ever running.
  bool toKey(double x, double y, double z, octomap::OcTreeKey& key) const;
  /// The float point OctoMap sees for a double one; false if outside the key range. A
  /// point inside the key range in double that float rounding moves out of it (-2^15 res
  /// exactly, say) is moved back by one float step towards the origin.
  bool floatPoint(double x, double y, double z, octomap::point3d& out) const;
  /// OctoMap's castRay, step for step, without its messages on stderr.
  bool castRayQuiet(const octomap::point3d& origin, const octomap::point3d& direction,
                    octomap::point3d& end, bool ignore_unknown, double max_range) const;
  bool rayFits(const octomap::point3d& origin, const octomap::point3d& end) const;
  void discretizeRays(std::vector<Ray>& rays) const;
  void cutAtMaxRange(const octomap::point3d& origin, double max_range, std::vector<Ray>& rays,
                     InsertStats& stats) const;
  template <typename Visit>
  void forEachNode(const double* xyz, std::size_t n, Visit visit) const;
  /// Traces the rays, updates their voxels; fills stats.free_voxels/occupied_voxels.
  void integrate(const octomap::point3d& origin, const std::vector<Ray>& rays,
                 UpdateModel update, InsertStats& stats);

  /// integrate() for RangedRays: per-ray weighted log-odds, the key-set rule of
  /// range_model.cpp.
  void integrateRanged(const octomap::point3d& origin, const std::vector<RangedRay>& rays,
                       UpdateModel update, InsertStats& stats);
  bool rangedRayFits(const octomap::point3d& origin, const octomap::point3d& end) const;

  std::unique_ptr<octomap::OcTree> tree_;
  MapModel model_;
  int threads_;
  mutable std::shared_mutex mutex_;
};

/// The range-dependent model's weights: of a hit, erf(res / (2 sqrt(2) sigma)); of a
/// voxel that a ray of `range` leaves at distance `exit`, Phi((range - exit) / sigma).
/// 1 for sigma <= 0.
float hitWeight(double sigma, double resolution);
float missWeight(double sigma, double range, double exit);

/// Checks a sensor model; throws InvalidArgument naming the bad parameter.
void validateModel(const MapModel& model);
/// Checks kMinResolution <= resolution <= kMaxResolution; throws InvalidArgument.
void validateResolution(double resolution);
/// The number of threads to use for a request: 0 = all cores, capped to kMaxThreads.
int resolveThreads(int threads);
/// Checks 0 <= min_range < max_range, both finite.
void validateRanges(double min_range, double max_range);
/// The deviation ||R^T R - I|| (Frobenius norm) of a pose's rotation block from orthonormal.
double rotationDeviation(const Pose& pose);
/// The one rule for poses: finite; a rotation block within kRotationTolerance of
/// orthonormal (and no reflection) is replaced by the nearest rotation (its polar factor),
/// unless it deviates by less than kRotationExact, when it is used as given. Throws
/// InvalidArgument naming the deviation and the tolerance otherwise.
Pose rigidPose(const Pose& pose);
/// Checks a depth image's scale, intrinsics and pixel stride.
void validateCamera(double depth_scale, double fx, double fy, double cx, double cy,
                    std::size_t stride);

/// Parses and validates .bt or .ot bytes into a tree carrying `model`'s parameters (the
/// clamping bounds give .bt leaves their values); throws InvalidTreeData on any defect.
std::unique_ptr<octomap::OcTree> readTree(const std::string& data, const MapModel& model);

}  // namespace octofuse
