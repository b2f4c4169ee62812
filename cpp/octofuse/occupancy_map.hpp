// The octofuse core: one OctoMap occupancy octree and the ways sensors update it.
// Knows nothing of Python; the binding file (cpp/bindings.cpp) exposes it.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/util/constants.hpp"
#include "octofuse/measurement.hpp"
#include "octofuse/integrate/integrate.hpp"
#include "octofuse/rays/key_space.hpp"
#include "octofuse/rays/rays.hpp"
#include "octofuse/tree/sharded_update.hpp"
#include "octofuse/tree/tree_kinds.hpp"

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

/// A tree file or byte string that is not a valid OctoMap tree.
class InvalidTreeData : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The map's binary Bayes filter: its default inverse sensor model (each insert may bring
/// its sensor's own, InsertOptions::prob_hit/prob_miss), the clamping bounds and the occupancy threshold.
/// Probabilities; OctoMap's defaults.
struct MapModel {
  double prob_hit = kDefaultProbHit;
  double prob_miss = kDefaultProbMiss;
  double clamp_min = kDefaultClampMin;
  double clamp_max = kDefaultClampMax;
  double occupancy_threshold = kDefaultOccupancyThreshold;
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

/// ---- regions, combining, unknown space, colour: types ----------------------------------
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

/// A tree file's tree: a plain OcTree, or for an .ot of id ColorOcTree or OcTreeStamped the
/// tree of that type (OcTreeStamped's .ot holds no stamps: they read as 0). One is set.
struct TreeFile {
  std::unique_ptr<octomap::OcTree> plain;
  std::unique_ptr<octomap::ColorOcTree> color;
  std::unique_ptr<StampedTree> stamped;
};
/// ---- end of the operations' types ------------------------------------------------------

/// One OctoMap OcTree with thread-safe, validated insertion and vectorised queries.
/// Insertions take an exclusive lock, queries a shared one; none touches Python.
class OccupancyMap {
 public:
  /// A map of `kind` (OcTree, ColorOcTree or OcTreeStamped; tree_kinds.hpp).
  OccupancyMap(double resolution, const MapModel& model, int threads,
               TreeKind kind = TreeKind::kPlain);
  ~OccupancyMap();

  TreeKind kind() const { return kind_; }

  double resolution() const { return space_.resolution(); }
  const MapModel& model() const { return model_; }
  int threads() const { return threads_; }
  void setThreads(int threads);

  // -- insertion: the three stages of the pipeline (rays/ -> integrate/ -> commit), the same
  // for every sensor kind, measurement model and tree kind (docs/design.md). Each insert is
  // one update: every voxel at most once, occupied wins. `extras` carries the range model's
  // σ per input element (integrate/range_model.cpp) and a colour map's colours.

  /// World-frame points (n x 3, row-major) seen from `origin`, OctoMap's insertPointCloud
  /// semantics: free keys along each ray (end excluded), the end key occupied; rays longer
  /// than options.max_range (Euclidean, if given) are cut there and only clear. Non-finite
  /// points and points outside the key range are dropped. Colours: after the occupancy
  /// update, ColorOcTree::integrateNodeColor for every point not beyond max_range, in order.
  template <typename T>
  InsertStats insertPointCloud(const T* xyz, std::size_t n, const double origin[3],
                               const InsertOptions& options, const InsertExtras& extras = {});

  /// A depth image (h x w, row-major) in the camera's optical frame; 0, NaN and a range below
  /// min_range give no information, a range beyond max_range clears the pixel's ray up to
  /// max_range. options.method: every pixel's ray traced, or the projective integrator.
  template <typename T>
  InsertStats insertDepthImage(const T* depth, std::size_t height, std::size_t width,
                               const PinholeCamera& camera, const Pose& pose,
                               const InsertOptions& options, const InsertExtras& extras = {});

  /// A scan or range image (layout.beams() ranges, ring-major, metres) from a scanner at
  /// `pose`: NaN, 0, negative and below min_range give no information; +inf and >= max_range
  /// are beams without return that clear up to max_range.
  template <typename T>
  InsertStats insertScan(const T* ranges, const BeamLayout& layout, const Pose& pose,
                         const InsertOptions& options, const InsertExtras& extras = {});

  /// The rays a scan gives (stage 1 only): each beam's end in the world, as OctoMap's float
  /// points, and whether it is a hit (the rest clear only). Beams without information are
  /// left out.
  template <typename T>
  std::vector<float> scanEnds(const T* ranges, const BeamLayout& layout, const Pose& pose,
                              const InsertOptions& options, std::vector<std::uint8_t>& hits) const;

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

  // -- distributed runs (octofuse.distributed): update sets and shard composition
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

  // ---- operations on trees (ops/): regions.cpp, combine.cpp, unknown.cpp,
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
                                   const double origin[3], const InsertOptions& options);
#ifdef OCTOFUSE_HAVE_EDT
  /// Distances to the nearest occupied voxel of the box (distance.cpp: OctoMap's
  /// DynamicEDT3D on a copy of the tree), capped near max_distance; unknown voxels count as
  /// occupied or free by choice. Obstacles outside the box are not seen.
  /// The box may hold at most max_voxels voxels (DynamicEDT3D keeps ~30 bytes for each).
  DistanceField distanceField(const Box& box, double max_distance, bool unknown_occupied,
                              const double* xyz, std::size_t n, bool grid,
                              double max_voxels = kDefaultMaxVoxels) const;
#endif

  // ---- tree kinds (tree/): colour (color.cpp), time stamps and change detection
  // (stamped.cpp), speckle deletion (unknown.cpp)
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
  // ---- end of the tree kinds' members ---------------------------------------------------

 private:
  /// A map of the tree file's tree (its kind is the tree's).
  OccupancyMap(TreeFile file, const MapModel& model, int threads);
  /// Calls f with the map's one tree as its kind's type (OcTree, ColorOcTree or StampedTree):
  /// what every query and change of the tree goes through.
  template <typename F>
  decltype(auto) withTree(F&& f) const {
    if (color_) return f(static_cast<const octomap::ColorOcTree&>(*color_));
    if (stamped_) return f(static_cast<const StampedTree&>(*stamped_));
    return f(static_cast<const octomap::OcTree&>(*tree_));
  }
  template <typename F>
  decltype(auto) withTree(F&& f) {
    if (color_) return f(*color_);
    if (stamped_) return f(*stamped_);
    return f(*tree_);
  }
  /// The tree's occupancy parameters and node test, whatever its kind.
  const octomap::AbstractOccupancyOcTree& occupancyTree() const {
    return withTree([](const auto& t) -> const octomap::AbstractOccupancyOcTree& { return t; });
  }
  /// A plain OcTree with the tree's nodes and values (and the map's model): what .bt files,
  /// merging a map into itself and distance maps take. The caller holds the lock.
  std::unique_ptr<octomap::OcTree> valueCopy() const;
  /// OctoMap's key arithmetic at the map's resolution (coordToKey, keyToCoord, getNodeSize).
  const octomap::OcTree& keyMath() const { return space_.tree(); }
  /// Gives a colour or stamped map made from `src` by crop (levels 0) or coarsen (levels > 0),
  /// whose values were built in the plain tree `values`, its tree: `values`' nodes with src's
  /// colours or stamps (multires.cpp). A plain map takes `values` as its tree.
  void takeValues(std::unique_ptr<octomap::OcTree> values, const OccupancyMap& src,
                  unsigned levels);
  /// An update set applied to the tree (the sharded update), with what the map adds to it:
  /// change and update records, a stamped map's stamp and auto decay, a colour insert's
  /// colours (stamped.cpp). Stage times into `times`, if given.
  void applyToTree(std::vector<KeyUpdate>& updates, UpdateTimes* times);
  /// Around a change made by OctoMap's own calls (updateNode, setNodeValue) on the tree:
  /// begin turns its change detection on, end moves its records into changed_.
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
  static thread_local ColorBatch* pending_colors_;
  /// (links the batch's points into chains as it goes)
  void integrateColors(ColorBatch& batch);
  std::size_t decayLocked(unsigned int older_than, unsigned int now);
  void applyModel();
  // The key checks of KeySpace (rays/key_space.hpp), for this map's tree.
  bool inKeyRange(const octomap::point3d& p) const { return space_.inKeyRange(p); }
  bool toKey(double x, double y, double z, octomap::OcTreeKey& key) const {
    return space_.toKey(x, y, z, key);
  }
  bool floatPoint(double x, double y, double z, octomap::point3d& out) const {
    return space_.floatPoint(x, y, z, out);
  }
  bool rayFits(const octomap::point3d& origin, const octomap::point3d& end) const {
    return space_.rayFits(origin, end);
  }
  void setKeyLimits(double resolution) { space_ = KeySpace(resolution); }
  /// Stages 2 and 3 of an insert of `rays` (stage 1's output, not yet finished): finishRays,
  /// the model's integrator, commit() (with the rays' colour points, if any).
  InsertStats integrateAndCommit(RaySet& rays, const InsertOptions& options);
  /// One insert's hit and miss log-odds: the sensor's, or the map's.
  LogOddsModel logOddsOf(const InsertOptions& options) const;
  /// Checks an insert's options (ranges, stride, model) once, for every sensor kind.
  void validateOptions(const InsertOptions& options, bool needs_max_range) const;
  /// OctoMap's castRay, step for step, without its messages on stderr.
  bool castRayQuiet(const octomap::point3d& origin, const octomap::point3d& direction,
                    octomap::point3d& end, bool ignore_unknown, double max_range) const;
  template <typename Visit>
  void forEachNode(const double* xyz, std::size_t n, Visit visit) const;
  // regions.cpp

  void checkBox(const Box& box, octomap::OcTreeKey& lo, octomap::OcTreeKey& hi) const;
  /// merge() from `src` (another map's tree, or a copy of this one's), the locks held.
  template <typename SourceTree>
  MergeStats mergeLocked(const SourceTree& src, MergeMode mode, double max_voxels);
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

  // The map's one tree, of its kind: exactly one of these is set. A colour map's tree is a
  // ColorOcTree, a stamped map's an OcTreeStamped (which prunes only children equal in value
  // and stamp), and each answers every query itself.
  TreeKind kind_ = TreeKind::kPlain;
  std::unique_ptr<octomap::OcTree> tree_;
  std::unique_ptr<octomap::ColorOcTree> color_;
  std::unique_ptr<StampedTree> stamped_;
  KeySpace space_;  ///< the keys at the map's resolution and the per-point checks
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
TreeFile readTreeFile(const std::string& data, const MapModel& model);

}  // namespace octofuse
