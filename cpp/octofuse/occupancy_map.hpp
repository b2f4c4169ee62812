// The octofuse core: one OctoMap occupancy octree and the ways sensors update it.
// Knows nothing of Python; the binding file (cpp/bindings.cpp) exposes it.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/constants.hpp"
#include "octofuse/sharded_update.hpp"
#include "octofuse/tree_kinds.hpp"

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <shared_mutex>
#include <stdexcept>
#include <string>
#include <unordered_map>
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
  // Where the insertion's time went (milliseconds, steady_clock; not part of the counts'
  // equality). The rest of an insertion's time is the input's conversion and checks.
  double trace_ms = 0;      ///< rays' keys into the key sets (projective: the frustum's voxels)
  double partition_ms = 0;  ///< key sets merged into the update set, aborts, shard buckets
  double update_ms = 0;     ///< the tree update: paths to the shards and the shards
  double compose_ms = 0;    ///< the nodes above the shards settled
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
  std::vector<std::uint8_t> colors;  ///< 3 per leaf, colour maps' coloredLeaves() only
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

/// ---- issue 16 (OctoMap/octomap_server parity): types ----------------------------------
/// An axis-aligned box in metres. A voxel belongs to it when its key lies between the keys
/// of min and max, both included (OctoMap's bbx rule: the voxels holding the corners count).
struct Box {
  double min[3];
  double max[3];
};

/// The most nodes cutting pruned leaves at a box's faces may create (crop, clear_box): ~24
/// bytes each, about 240 MB.
constexpr double kDefaultMaxSplitNodes = 1e7;

/// How merge() combines a voxel known in both maps.
enum class MergeMode { kAdd = 0, kMax = 1 };

/// What merge() did, in finest voxels of the other map.
struct MergeStats {
  std::size_t voxels = 0;  ///< finest voxels of the other map applied
  std::size_t added = 0;   ///< of these, unknown in this map before
};

/// compare(): two maps voxel by voxel at the finest resolution (OctoMap's compare_octrees,
/// without its requirement that both trees have the same leaves).
struct CompareStats {
  std::size_t both = 0;         ///< finest voxels known in both
  std::size_t only_first = 0;   ///< known in this map only
  std::size_t only_second = 0;  ///< known in the other only
  std::size_t agree = 0;        ///< of `both`, same state (occupied / free)
  std::size_t occupied_free = 0;  ///< occupied here, free in the other
  std::size_t free_occupied = 0;  ///< free here, occupied in the other
  double kld = 0.0;             ///< sum of KL(p_this || p_other) over `both` (compare_octrees' KLD)
  double max_abs_log_odds = 0.0;  ///< largest |L_this - L_other| over `both`
};
/// distanceField(): distances (metres) to the nearest occupied voxel in a box.
struct DistanceField {
  std::vector<float> distances;     ///< per query point; NaN outside the box
  std::vector<float> grid;          ///< per voxel of the box (x slowest, z fastest), if asked
  std::size_t shape[3] = {0, 0, 0};
  double first_center[3] = {0, 0, 0};
  double max_distance = 0;          ///< the cap DynamicEDT3D applies (>= the one asked for)
};
/// One change record of OctoMap's change detection: a finest voxel whose node was created
/// (`created`) or whose state (occupied / not) flipped since the last reset.
struct ChangedKey {
  octomap::OcTreeKey key;
  bool created;
};

/// What a colour insert (color.cpp) hands to commit(), on the inserting thread: the points
/// whose colours are integrated after the occupancy update, as OctoMap sees them (float).
struct ColorBatch {
  std::vector<octomap::point3d> points;
  std::vector<std::uint8_t> rgb;  ///< 3 per point
};
/// ---- end issue 16 types --------------------------------------------------------------

/// One OctoMap OcTree with thread-safe, validated insertion and vectorised queries.
/// Insertions take an exclusive lock, queries a shared one; none touches Python.
class OccupancyMap {
 public:
  /// A map of `kind` (OcTree, ColorOcTree or OcTreeStamped; tree_kinds.hpp).
  OccupancyMap(double resolution, const MapModel& model, int threads,
               TreeKind kind = TreeKind::kPlain);
  ~OccupancyMap();

  TreeKind kind() const { return kind_; }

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

  // -- distributed runs (issue 14; octofuse.distributed): update sets and shard composition
  /// From now on each insertion keeps its update set (the keys it changes, each once, with
  /// their log-odds changes; free first) instead of changing the tree: what a distributed
  /// run's workers compute. The tree does not matter to an update set.
  void startRecording();
  /// The update sets kept since startRecording, in insertion order; stops recording.
  std::vector<std::vector<KeyUpdate>> takeRecorded();
  /// Applies one update set (each key at most once) as the insertion that made it would
  /// have: the early aborts are decided against this tree. Returns the number of updates.
  std::size_t applyUpdateSet(std::vector<KeyUpdate>& updates);
  /// One map from maps holding disjoint shards (composeShards in sharded_update.hpp), e.g.
  /// maps each given its shards' slice of every update set; the parts are left empty.
  static std::unique_ptr<OccupancyMap> compose(const std::vector<OccupancyMap*>& parts,
                                               unsigned shard_levels, int threads);

  // -- files: the exact bytes OctoMap writes, without changing this map
  std::string binaryBytes() const;  ///< .bt: writeBinary on a copy (max-likelihood, pruned)
  std::string fullBytes() const;    ///< .ot: write() with log-odds
  /// Reads .bt or .ot bytes (recognised by their first line) after validating them.
  static std::unique_ptr<OccupancyMap> fromBytes(const std::string& data, const MapModel& model,
                                                 int threads);

  // ---- issue 16 (OctoMap/octomap_server parity): regions.cpp, combine.cpp, unknown.cpp,
  // multires.cpp. Every box is validated (finite, min <= max, inside the key range).
  // They work on pruned leaves (pruned_ops.hpp), never on a leaf's voxels one by one; what
  // can still grow with the finest voxels is counted first and refused (InvalidArgument, with
  // the count) above its limit: nodes made by cutting pruned leaves at a box's faces
  // (max_split_nodes), voxels returned or recorded one by one (max_voxels).
  /// Sets every known finest voxel in the box to clamp_min (octomap_server's clear_bbx,
  /// limited to the box: pruned leaves reaching out of it are split); returns how many.
  /// While recording changes or updates, each voxel is recorded: at most max_voxels.
  std::size_t clearBox(const Box& box, double max_split_nodes = kDefaultMaxSplitNodes,
                       double max_voxels = kDefaultMaxVoxels);
  /// A new map (same model) holding only this map's finest voxels in the box.
  std::unique_ptr<OccupancyMap> crop(const Box& box,
                                     double max_split_nodes = kDefaultMaxSplitNodes) const;
  /// Leaves that overlap the box (OctoMap's begin_leafs_bbx), whole (not cut at the box).
  Leaves leavesInBox(const Box& box, LeafFilter filter) const;
  /// Adds (log-odds summed, clamped: OctoMap's updateNode) or takes the larger log-odds of
  /// every finest voxel of `other` into this map. Same resolution required. While recording
  /// changes or updates, each voxel is recorded: at most max_voxels.
  MergeStats merge(const OccupancyMap& other, MergeMode mode,
                   double max_voxels = kDefaultMaxVoxels);
  CompareStats compare(const OccupancyMap& other) const;
  /// Centres (3 per voxel) of the unknown voxels of size resolution * 2^(16 - depth) in the
  /// box (OctoMap's getUnknownLeafCenters, which skips the box's min-side layer; this does not).
  /// At most max_voxels of them.
  std::vector<double> unknownCenters(const Box& box, int depth,
                                     double max_voxels = kDefaultMaxVoxels) const;
  /// Free finest voxels with at least one unknown face neighbour (in the box if given); at
  /// most max_voxels of them.
  std::vector<double> frontiers(const Box* box, double max_voxels = kDefaultMaxVoxels) const;
  /// Log-odds at each point of the node at `depth` (OctoMap's search(key, depth): the node
  /// at that depth, an inner node holding its children's maximum, or a pruned leaf above);
  /// NaN where unknown. depth 0 means the finest (16).
  void logOddsAtDepth(const double* xyz, std::size_t n, int depth, float* out) const;
  /// Leaves of the tree cut at `depth` (OctoMap's begin_leafs(depth)).
  Leaves leavesAtDepth(int depth, LeafFilter filter) const;
  /// A map of resolution * 2^levels whose voxels are this map's nodes at depth 16 - levels.
  std::unique_ptr<OccupancyMap> coarsen(int levels) const;
  /// Centres of the occupied finest voxels with no occupied voxel among their 26 neighbours
  /// (octomap_server's speckles, which it leaves out of what it publishes). Not deleted:
  /// OctoMap 1.9.7's deleteNode aborts when a branch empties.
  std::vector<double> speckles() const;
  /// Limits every later insertion to the box (OctoMap's bbx, done right: rays are traced
  /// in full, only the voxels in the box are updated); nullptr removes the limit.
  void setInsertBox(const Box* box);
  /// The insertion box, if set (its corners as given).
  bool insertBox(Box& out) const;
  /// octomap_server's insertScan (server_insert.cpp): `ground` points clear their rays only
  /// (the end voxel is left alone), the others clear their rays and mark their end voxels
  /// occupied; a non-ground ray beyond max_range (if > 0) is cut there and clears its end
  /// voxel; points nearer than min_range (if > 0) are skipped. One update, occupied wins.
  InsertStats insertSegmentedCloud(const double* ground, std::size_t n_ground,
                                   const double* nonground, std::size_t n_nonground,
                                   const double origin[3], double min_range, double max_range,
                                   UpdateModel update);
#ifdef OCTOFUSE_HAVE_EDT
  /// Distances to the nearest occupied voxel of the box (distance.cpp: OctoMap's
  /// DynamicEDT3D on a copy of the tree), capped near max_distance; unknown voxels count as
  /// occupied or free by choice. Obstacles outside the box are not seen.
  /// The box may hold at most max_voxels voxels (DynamicEDT3D keeps ~30 bytes for each).
  DistanceField distanceField(const Box& box, double max_distance, bool unknown_occupied,
                              const double* xyz, std::size_t n, bool grid,
                              double max_voxels = kDefaultMaxVoxels) const;
#endif

  // ---- issue 16 items 1, 2, 7: colour (color.cpp), time stamps and change detection
  // (stamped.cpp), speckle deletion (unknown.cpp)
  /// insertPointCloud, then ColorOcTree::integrateNodeColor(point, rgb) for every point in
  /// order that is inside the key range and not beyond max_range (if > 0: the float distance
  /// insertPointCloud cuts rays at). Colour maps only.
  template <typename T>
  InsertStats insertColoredPointCloud(const T* xyz, const std::uint8_t* rgb, std::size_t n,
                                      const double origin[3], double max_range, bool discretize,
                                      UpdateModel update);
  /// insertDepthImage (or, with projective, insertDepthImageProjective), then the colour of
  /// every pixel that marks a hit (rgb: h x w x 3) integrated as insertColoredPointCloud does.
  template <typename T>
  InsertStats insertColoredDepthImage(const T* depth, const std::uint8_t* rgb, std::size_t height,
                                      std::size_t width, double depth_scale, double fx, double fy,
                                      double cx, double cy, const Pose& pose, double min_range,
                                      double max_range, std::size_t stride, bool discretize,
                                      bool ray_range, bool projective, UpdateModel update);
  /// The colour (3 per point) of the node holding each point; OctoMap's "no colour", white,
  /// where it has none or the point is unknown. Colour maps only.
  void colors(const double* xyz, std::size_t n, std::uint8_t* out_rgb) const;
  /// leaves() with each leaf's colour (Leaves::colors). Colour maps only.
  Leaves coloredLeaves(LeafFilter filter, bool expand, double max_voxels) const;

  /// The stamp (seconds) insertions write: a fixed value, or (has_time false) the wall clock
  /// read when each insertion starts (OctoMap reads it at every node update).
  void setTime(bool has_time, unsigned int seconds);
  bool time(unsigned int& seconds) const;
  /// After each insertion, decay(older_than) at the insertion's stamp; < 0: off.
  void setAutoDecay(double older_than);
  double autoDecay() const { return auto_decay_; }
  /// OcTreeStamped::degradeOutdatedNodes(older_than) at time `now`: every occupied leaf with
  /// now - stamp > older_than (unsigned seconds, OctoMap's arithmetic) gets one miss (the
  /// map's prob_miss), without a new stamp. Returns how many leaves. Stamped maps only.
  std::size_t decay(unsigned int older_than, unsigned int now);
  /// The stamp of the node holding each point; -1 where unknown. Stamped maps only.
  void stamps(const double* xyz, std::size_t n, std::int64_t* out) const;

  /// OctoMap's enableChangeDetection: while on, every change of the tree records the finest
  /// keys whose node was created or whose state flipped (changed_keys, with OctoMap's rule:
  /// a key that flips back is dropped). Insertions, update_voxels, clear_box and merge
  /// record as OctoMap does; decay and deleted speckles record too (OctoMap records neither).
  void setChangeDetection(bool enable);
  bool changeDetection() const;
  /// The records; with `reset`, taken and cleared at once (what an incremental consumer
  /// needs: no change between the read and the reset is lost).
  std::vector<ChangedKey> changedKeys(bool reset);
  void resetChangeDetection();
  /// While on, every finest voxel an update reaches is recorded (updatedKeys): a superset of
  /// the changed keys that also holds value changes keeping the state (an occupied voxel hit
  /// again, a decayed one), for consumers of values (the incremental projection).
  void setUpdateTracking(bool enable);
  bool updateTracking() const;
  std::vector<octomap::OcTreeKey> updatedKeys(bool reset);

  /// Deletes the speckles (speckles()) from the tree, as OctoMap's deleteNode does in a
  /// release build (inner nodes left without children go too; the surviving parent takes
  /// the max of its children), without 1.9.7's leaked child arrays; returns how many.
  std::size_t deleteSpeckles();
  // ---- end issue 16 members ------------------------------------------------------------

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
  /// Calls f on the plain tree and on the colour or stamped one (same structure, same
  /// updates): what every change of the tree outside commit() goes through.
  template <typename F>
  void forEachTree(F f) {
    f(*tree_);
    if (color_) f(*color_);
    if (stamped_) f(*stamped_);
  }
  /// commit() for colour and stamped maps and while change detection is on (stamped.cpp).
  void commitExtras(std::vector<KeyUpdate>& updates);
  /// Around a change made by OctoMap's own calls (updateNode, setNodeValue) on tree_:
  /// begin turns tree_'s change detection on, end moves its records into changed_.
  void beginNativeTracking();
  void endNativeTracking();
  /// Records a change OctoMap does not record (decay, deletion): the key is added as a
  /// state change unless already recorded.
  void markChanged(const octomap::OcTreeKey& key);
  void markUpdated(const octomap::OcTreeKey& key) {
    if (track_updates_) updated_.insert(key);
  }
  unsigned int currentStamp() const;
  /// The colours of the colour insert running on this thread, for commit() to integrate
  /// after the occupancy update (the insert methods take the lock themselves).
  static thread_local const ColorBatch* pending_colors_;
  void integrateColors(const ColorBatch& batch);
  std::size_t decayLocked(unsigned int older_than, unsigned int now);
  void applyModel();
  // The per-point key checks. Each takes one comparison per axis against key_safe_ (one
  // voxel inside the key range, so that no rounding of a point inside it can leave the key
  // range) and computes the key with OctoMap's formula; only a point outside it (near the
  // key range's border, far away or not finite) takes the slow path (*Slow, below), which
  // decides exactly. Both give the same answer for every point.
  bool inKeyRange(const octomap::point3d& p) const {
    return nearOrigin(p.x(), p.y(), p.z()) || inKeyRangeSlow(p);
  }
  /// coordToKeyChecked, after a check in double that keeps OctoMap's int conversion of
  /// far-away coordinates (undefined behaviour) from ever running.
  bool toKey(double x, double y, double z, octomap::OcTreeKey& key) const {
    if (!nearOrigin(x, y, z)) return toKeySlow(x, y, z, key);
    key = octomap::OcTreeKey(keyOf(x), keyOf(y), keyOf(z));
    return true;
  }
  /// The float point OctoMap sees for a double one; false if outside the key range. A
  /// point inside the key range in double that float rounding moves out of it (-2^15 res
  /// exactly, say) is moved back by one float step towards the origin.
  bool floatPoint(double x, double y, double z, octomap::point3d& out) const {
    if (!nearOrigin(x, y, z)) return floatPointSlow(x, y, z, out);
    out = octomap::point3d(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
    return true;
  }
  /// |x|, |y|, |z| < key_safe_ (false for NaN).
  bool nearOrigin(double x, double y, double z) const {
    return std::abs(x) < key_safe_ && std::abs(y) < key_safe_ && std::abs(z) < key_safe_;
  }
  /// OctoMap's coordToKey, (int) floor(c / res) + 2^15, for |c| < key_safe_: the product
  /// is OctoMap's (resolution_factor * c, in double) and floor is taken without a libm call.
  octomap::key_type keyOf(double c) const {
    const double s = key_factor_ * c;
    int i = static_cast<int>(s);
    i -= s < static_cast<double>(i);
    return static_cast<octomap::key_type>(i + kKeyOffset);
  }
  void setKeyLimits();
  bool inKeyRangeSlow(const octomap::point3d& p) const;
  bool toKeySlow(double x, double y, double z, octomap::OcTreeKey& key) const;
  bool floatPointSlow(double x, double y, double z, octomap::point3d& out) const;
  /// OctoMap's castRay, step for step, without its messages on stderr.
  bool castRayQuiet(const octomap::point3d& origin, const octomap::point3d& direction,
                    octomap::point3d& end, bool ignore_unknown, double max_range) const;
  bool rayFits(const octomap::point3d& origin, const octomap::point3d& end) const;
  /// OctoMap's computeDiscreteUpdate on the rays source(i, ray) gives for i < n (false:
  /// dropped, counted): one ray per end voxel, hits and rays without return apart, ending
  /// at the voxel's centre. The one discretize of every insertion.
  template <typename Source>
  std::vector<Ray> discretizedRays(std::size_t n, Source source, std::size_t& dropped) const;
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
  // issue 16 helpers (regions.cpp, combine.cpp)
  void checkBox(const Box& box, octomap::OcTreeKey& lo, octomap::OcTreeKey& hi) const;
  /// merge() from `src` (another map's tree, or a copy of this one's), the locks held.
  MergeStats mergeLocked(const octomap::OcTree& src, MergeMode mode, double max_voxels);
  /// The one place an insertion changes the tree: its update set (each key once, free
  /// updates first: stats.free_voxels of them) is limited to the insertion box, then applied
  /// by the sharded update — or, while recording (setRecorder), appended to the recorder.
  void commit(std::vector<KeyUpdate>& updates, InsertStats& stats);
  bool recording_ = false;
  std::vector<std::vector<KeyUpdate>> recorded_;
  /// Drops the updates outside the insertion box (if set) and recounts stats' voxels;
  /// `updates` holds stats.free_voxels free updates, then the occupied ones.
  void limitToInsertBox(std::vector<KeyUpdate>& updates, InsertStats& stats) const;
  bool has_insert_box_ = false;
  Box insert_box_{};
  octomap::OcTreeKey insert_lo_, insert_hi_;

  std::unique_ptr<octomap::OcTree> tree_;
  double key_factor_ = 0.0;  ///< OctoMap's resolution_factor, 1 / resolution
  double key_safe_ = 0.0;    ///< (2^15 - 1) resolutions: the fast key checks' bound
  // Colour and stamped maps hold, beside tree_ (which answers every occupancy query), the
  // OctoMap tree of their type, given every update tree_ gets. ColorOcTree prunes by
  // occupancy only: it keeps tree_'s structure. OcTreeStamped prunes only children equal in
  // value and stamp: its tree refines tree_'s, with the same value at every finest voxel.
  TreeKind kind_ = TreeKind::kPlain;
  std::unique_ptr<octomap::ColorOcTree> color_;
  std::unique_ptr<StampedTree> stamped_;
  bool has_time_ = false;
  unsigned int time_ = 0;
  double auto_decay_ = -1.0;
  bool track_changes_ = false;
  bool track_updates_ = false;
  octomap::KeySet updated_;
  std::unordered_map<octomap::OcTreeKey, bool, octomap::OcTreeKey::KeyHash> changed_;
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

/// A tree file's trees: the plain tree and, for an .ot of id ColorOcTree or OcTreeStamped,
/// the tree of that type (OcTreeStamped's .ot holds no stamps: they read as 0).
struct TreeFile {
  std::unique_ptr<octomap::OcTree> plain;
  std::unique_ptr<octomap::ColorOcTree> color;
  std::unique_ptr<StampedTree> stamped;
};
TreeFile readTreeFile(const std::string& data, const MapModel& model);

}  // namespace octofuse
