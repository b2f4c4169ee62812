#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/pruned_ops.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/recent_keys.hpp"
#include "octofuse/tree/sharded_update.hpp"
#include "octofuse/util/stopwatch.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cfloat>
#include <cstdlib>
#include <iomanip>
#include <limits>
#include <mutex>
#include <sstream>
#include <thread>
#include <unordered_set>

namespace octofuse {

namespace {

using octomap::KeyRay;
using octomap::OcTreeKey;
using octomap::point3d;



bool isProbability(double p) { return std::isfinite(p) && p > 0.0 && p < 1.0; }

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}


}  // namespace

void validateRanges(double min_range, double max_range) {
  if (!std::isfinite(min_range) || min_range < 0.0)
    throw InvalidArgument("min_range must be finite and >= 0, got " + number(min_range));
  if (!std::isfinite(max_range) || max_range <= 0.0)
    throw InvalidArgument("max_range must be finite and > 0, got " + number(max_range));
  if (min_range >= max_range)
    throw InvalidArgument("min_range (" + number(min_range) + ") must be smaller than max_range (" +
                          number(max_range) + ")");
}

double rotationDeviation(const Pose& pose) {
  const double* r = pose.rotation;
  double sum = 0.0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      // (R^T R)_ij = column i . column j
      const double dot = r[i] * r[j] + r[3 + i] * r[3 + j] + r[6 + i] * r[6 + j];
      const double e = dot - (i == j ? 1.0 : 0.0);
      sum += e * e;
    }
  return std::sqrt(sum);
}

namespace {

double determinant(const double* r) {
  return r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
         r[2] * (r[3] * r[7] - r[4] * r[6]);
}

// The polar factor of a near-orthonormal matrix (the nearest rotation in the Frobenius
// norm, what an SVD gives as U V^T) by Newton's iteration R <- (R + R^-T) / 2, which
// converges quadratically from ||R^T R - I|| < 1.
void nearestRotation(double* r) {
  for (int iteration = 0; iteration < 20; ++iteration) {
    const double det = determinant(r);
    // R^-T = cofactor(R) / det
    const double cof[9] = {
        r[4] * r[8] - r[5] * r[7], r[5] * r[6] - r[3] * r[8], r[3] * r[7] - r[4] * r[6],
        r[2] * r[7] - r[1] * r[8], r[0] * r[8] - r[2] * r[6], r[1] * r[6] - r[0] * r[7],
        r[1] * r[5] - r[2] * r[4], r[2] * r[3] - r[0] * r[5], r[0] * r[4] - r[1] * r[3]};
    double change = 0.0;
    for (int k = 0; k < 9; ++k) {
      const double next = 0.5 * (r[k] + cof[k] / det);
      change = std::max(change, std::abs(next - r[k]));
      r[k] = next;
    }
    if (change < 1e-15) break;
  }
}

}  // namespace

Pose rigidPose(const Pose& pose) {
  for (double v : pose.rotation)
    if (!std::isfinite(v)) throw InvalidArgument("pose has non-finite entries");
  for (double v : pose.translation)
    if (!std::isfinite(v)) throw InvalidArgument("pose has non-finite entries");
  const double deviation = rotationDeviation(pose);
  if (!(deviation <= kRotationTolerance))
    throw InvalidArgument("pose is not rigid: its rotation block deviates from orthonormal by " +
                          number(deviation) + " (||R^T R - I||), more than the tolerance " +
                          number(kRotationTolerance));
  if (determinant(pose.rotation) < 0)
    throw InvalidArgument("pose is not rigid: its rotation block is a reflection (det < 0)");
  Pose out = pose;
  if (deviation > kRotationExact) nearestRotation(out.rotation);
  return out;
}

void validateCamera(double depth_scale, double fx, double fy, double cx, double cy,
                    std::size_t stride) {
  if (!std::isfinite(depth_scale) || depth_scale <= 0.0)
    throw InvalidArgument("depth_scale must be finite and > 0, got " + number(depth_scale));
  if (!std::isfinite(fx) || fx <= 0.0 || !std::isfinite(fy) || fy <= 0.0)
    throw InvalidArgument("fx and fy must be finite and > 0");
  if (!std::isfinite(cx) || !std::isfinite(cy)) throw InvalidArgument("cx and cy must be finite");
  if (stride < 1) throw InvalidArgument("stride must be >= 1");
}

void validateModel(const MapModel& m) {
  if (!isProbability(m.prob_hit))
    throw InvalidArgument("prob_hit must lie in (0, 1), got " + number(m.prob_hit));
  if (!isProbability(m.prob_miss))
    throw InvalidArgument("prob_miss must lie in (0, 1), got " + number(m.prob_miss));
  if (!isProbability(m.clamp_min))
    throw InvalidArgument("clamp_min must lie in (0, 1), got " + number(m.clamp_min));
  if (!isProbability(m.clamp_max))
    throw InvalidArgument("clamp_max must lie in (0, 1), got " + number(m.clamp_max));
  if (!isProbability(m.occupancy_threshold))
    throw InvalidArgument("occupancy_threshold must lie in (0, 1), got " +
                          number(m.occupancy_threshold));
  if (m.clamp_min >= m.clamp_max)
    throw InvalidArgument("clamp_min (" + number(m.clamp_min) + ") must be smaller than clamp_max (" +
                          number(m.clamp_max) + ")");
  // a threshold above clamp_max leaves nothing occupiable, one at or below clamp_min nothing
  // free: every voxel's log-odds stays within the clamps
  if (!(m.occupancy_threshold <= m.clamp_max))
    throw InvalidArgument("occupancy_threshold (" + number(m.occupancy_threshold) +
                          ") is above clamp_max (" + number(m.clamp_max) +
                          "): no voxel could ever be occupied");
  if (!(m.occupancy_threshold > m.clamp_min))
    throw InvalidArgument("occupancy_threshold (" + number(m.occupancy_threshold) +
                          ") is not above clamp_min (" + number(m.clamp_min) +
                          "): no voxel could ever be free");
  const std::pair<const char*, double> probabilities[] = {
      {"prob_hit", m.prob_hit},   {"prob_miss", m.prob_miss},
      {"clamp_min", m.clamp_min}, {"clamp_max", m.clamp_max},
      {"occupancy_threshold", m.occupancy_threshold}};
  for (const auto& [name, p] : probabilities) {
    const double lo = std::log(p / (1.0 - p));
    if (!(std::abs(lo) <= kMaxModelLogOdds))
      throw InvalidArgument(std::string(name) + " = " + number(p) + " has log-odds " + number(lo) +
                            ", outside [-" + number(kMaxModelLogOdds) + ", " +
                            number(kMaxModelLogOdds) + "] (OctoMap's .bt reader takes log-odds "
                            "-200 for an inner node)");
  }
}

void validateResolution(double resolution) {
  if (!std::isfinite(resolution) || resolution <= 0.0)
    throw InvalidArgument("resolution must be finite and > 0, got " + number(resolution));
  if (resolution < kMinResolution || resolution > kMaxResolution)
    throw InvalidArgument("resolution " + number(resolution) + " is outside [" +
                          number(kMinResolution) + ", " + number(kMaxResolution) +
                          "] m, the range OctoMap's float keys and rays handle");
}

int resolveThreads(int threads) {
  if (threads < 0) throw InvalidArgument("threads must be >= 1 (or 0 for all cores), got " +
                                         std::to_string(threads));
  if (threads == 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return std::min(threads, kMaxThreads);
}

OccupancyMap::OccupancyMap(double resolution, const MapModel& model, int threads, TreeKind kind)
    : kind_(kind), model_(model), threads_(resolveThreads(threads)) {
  validateResolution(resolution);
  validateModel(model);
  if (kind == TreeKind::kColor)
    color_ = std::make_unique<octomap::ColorOcTree>(resolution);
  else if (kind == TreeKind::kStamped)
    stamped_ = std::make_unique<StampedTree>(resolution);
  else
    tree_ = std::make_unique<octomap::OcTree>(resolution);
  setKeyLimits(resolution);
  applyModel();
}

OccupancyMap::~OccupancyMap() = default;

OccupancyMap::OccupancyMap(TreeFile file, const MapModel& model, int threads)
    : kind_(file.color ? TreeKind::kColor : file.stamped ? TreeKind::kStamped : TreeKind::kPlain),
      tree_(std::move(file.plain)),
      color_(std::move(file.color)),
      stamped_(std::move(file.stamped)),
      model_(model),
      threads_(resolveThreads(threads)) {
  const double resolution = withTree([](const auto& t) { return t.getResolution(); });
  validateResolution(resolution);
  setKeyLimits(resolution);
}

void OccupancyMap::setThreads(int threads) {
  std::unique_lock lock(mutex_);
  threads_ = resolveThreads(threads);
}

void OccupancyMap::applyModel() {
  withTree([&](auto& tree) {
    tree.setProbHit(model_.prob_hit);
    tree.setProbMiss(model_.prob_miss);
    tree.setClampingThresMin(model_.clamp_min);
    tree.setClampingThresMax(model_.clamp_max);
    tree.setOccupancyThres(model_.occupancy_threshold);
  });
}

std::size_t OccupancyMap::updateVoxels(const double* xyz, std::size_t n, const float* log_odds,
                                       bool set) {
  std::unique_lock lock(mutex_);
  std::size_t updated = 0;
  if (stamped_) stamped_->stamp = currentStamp();
  beginNativeTracking();
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    if (!std::isfinite(log_odds[i]) || !toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key))
      continue;
    withTree([&](auto& tree) {
      if (set)
        tree.setNodeValue(key, log_odds[i], false);
      else
        tree.updateNode(key, log_odds[i], false);
    });
    markUpdated(key);
    ++updated;
  }
  endNativeTracking();
  return updated;
}

// Calls visit(i, node) for every point, node == nullptr where the map knows nothing.
template <typename Visit>
void OccupancyMap::forEachNode(const double* xyz, std::size_t n, Visit visit) const {
  std::shared_lock lock(mutex_);
  withTree([&](const auto& tree) {
    for (std::size_t i = 0; i < n; ++i) {
      OcTreeKey key;
      const octomap::OcTreeNode* node = nullptr;
      if (toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key)) node = tree.search(key);
      visit(i, node);
    }
  });
}

void OccupancyMap::occupancy(const double* xyz, std::size_t n, double* out) const {
  forEachNode(xyz, n, [&](std::size_t i, const octomap::OcTreeNode* node) {
    out[i] = node ? node->getOccupancy() : std::nan("");
  });
}

void OccupancyMap::logOdds(const double* xyz, std::size_t n, float* out) const {
  forEachNode(xyz, n, [&](std::size_t i, const octomap::OcTreeNode* node) {
    out[i] = node ? node->getLogOdds() : std::nanf("");
  });
}

void OccupancyMap::classify(const double* xyz, std::size_t n, std::int8_t* out) const {
  forEachNode(xyz, n, [&](std::size_t i, const octomap::OcTreeNode* node) {
    out[i] = node ? (occupancyTree().isNodeOccupied(node) ? 1 : 0) : -1;
  });
}

void OccupancyMap::castRays(const double* origins, const double* directions, std::size_t n,
                            double max_range, bool ignore_unknown, std::uint8_t* out_hit,
                            double* out_end) const {
  std::shared_lock lock(mutex_);
  for (std::size_t i = 0; i < n; ++i) {
    point3d end(0, 0, 0);
    bool hit = false;
    // the direction is normalised in double: in float its squared length over- or
    // underflows for components above ~1.8e19 or below ~1e-22
    const double* dd = directions + 3 * i;
    const double scale = std::max({std::abs(dd[0]), std::abs(dd[1]), std::abs(dd[2])});
    point3d o;
    if (std::isfinite(scale) && scale > 0.0 &&
        floatPoint(origins[3 * i], origins[3 * i + 1], origins[3 * i + 2], o)) {
      const double u[3] = {dd[0] / scale, dd[1] / scale, dd[2] / scale};
      const double len = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
      const point3d d(static_cast<float>(u[0] / len), static_cast<float>(u[1] / len),
                      static_cast<float>(u[2] / len));
      hit = castRayQuiet(o, d, end, ignore_unknown, max_range);
    }
    out_hit[i] = hit ? 1 : 0;
    out_end[3 * i] = end.x();
    out_end[3 * i + 1] = end.y();
    out_end[3 * i + 2] = end.z();
  }
}

// OccupancyOcTreeBase::castRay (OctoMap 1.9.7) without its OCTOMAP_WARNING/ERROR output:
// the same steps and arithmetic. The caller has checked the origin and the direction.
bool OccupancyMap::castRayQuiet(const point3d& origin, const point3d& direction_in,
                                point3d& end, bool ignore_unknown, double max_range) const {
  return withTree([&](const auto& tree) -> bool {
    OcTreeKey current_key;
    if (!tree.coordToKeyChecked(origin, current_key)) return false;
    const octomap::OcTreeNode* starting_node = tree.search(current_key);
    if (starting_node) {
      if (tree.isNodeOccupied(starting_node)) {
        end = tree.keyToCoord(current_key);
        return true;
      }
    } else if (!ignore_unknown) {
      end = tree.keyToCoord(current_key);
      return false;
    }
    const point3d direction = direction_in.normalized();
    const bool max_range_set = max_range > 0.0;
    const double resolution = tree.getResolution();
    int step[3];
    double t_max[3], t_delta[3];
    for (unsigned i = 0; i < 3; ++i) {
      step[i] = direction(i) > 0.0 ? 1 : direction(i) < 0.0 ? -1 : 0;
      if (step[i] != 0) {
        double voxel_border = tree.keyToCoord(current_key[i]);
        voxel_border += double(step[i] * resolution * 0.5);
        t_max[i] = (voxel_border - origin(i)) / direction(i);
        t_delta[i] = resolution / std::fabs(direction(i));
      } else {
        t_max[i] = std::numeric_limits<double>::max();
        t_delta[i] = std::numeric_limits<double>::max();
      }
    }
    if (step[0] == 0 && step[1] == 0 && step[2] == 0) return false;
    const double max_range_sq = max_range * max_range;
    const unsigned key_max = 2 * kKeyOffset - 1;
    while (true) {
      unsigned dim;
      if (t_max[0] < t_max[1])
        dim = t_max[0] < t_max[2] ? 0 : 2;
      else
        dim = t_max[1] < t_max[2] ? 1 : 2;
      if ((step[dim] < 0 && current_key[dim] == 0) || (step[dim] > 0 && current_key[dim] == key_max)) {
        end = tree.keyToCoord(current_key);  // the key range's border
        return false;
      }
      current_key[dim] += step[dim];
      t_max[dim] += t_delta[dim];
      end = tree.keyToCoord(current_key);
      if (max_range_set) {
        double dist_sq = 0.0;
        for (unsigned j = 0; j < 3; ++j) dist_sq += (end(j) - origin(j)) * (end(j) - origin(j));
        if (dist_sq > max_range_sq) return false;
      }
      const octomap::OcTreeNode* node = tree.search(current_key);
      if (node) {
        if (tree.isNodeOccupied(node)) return true;
      } else if (!ignore_unknown) {
        return false;
      }
    }
  });
}

double OccupancyMap::leafCount(LeafFilter filter, bool expand) const {
  std::shared_lock lock(mutex_);
  return withTree([&](const auto& tree) -> double {
    double count = 0.0;
    const unsigned depth = tree.getTreeDepth();
    for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
      const bool occupied = tree.isNodeOccupied(*it);
      if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
        continue;
      count += expand ? std::ldexp(1.0, 3 * static_cast<int>(depth - it.getDepth())) : 1.0;
    }
    return count;
  });
}

Leaves OccupancyMap::leaves(LeafFilter filter, bool expand, double max_voxels) const {
  if (expand) {
    const double count = leafCount(filter, true);
    if (!(count <= max_voxels)) {
      std::ostringstream msg;
      msg << std::setprecision(3) << "expanding the leaves gives " << count
          << " voxels of the finest resolution (about " << count * 36 / 1e9
          << " GB), more than the limit of " << std::setprecision(15) << max_voxels
          << "; take the pruned leaves (expand=False) or raise max_voxels";
      throw InvalidArgument(msg.str());
    }
  }
  std::shared_lock lock(mutex_);
  return withTree([&](const auto& tree) -> Leaves {
    Leaves out;
    const double res = tree.getResolution();
    for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
      const bool occupied = tree.isNodeOccupied(*it);
      if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
        continue;
      const point3d c = it.getCoordinate();
      const double size = it.getSize();
      const float lo = it->getLogOdds();
      if (!expand || it.getDepth() == tree.getTreeDepth()) {
        out.centers.insert(out.centers.end(), {c.x(), c.y(), c.z()});
        out.sizes.push_back(size);
        out.log_odds.push_back(lo);
        continue;
      }
      const int cells = 1 << (tree.getTreeDepth() - it.getDepth());
      const double lo_corner[3] = {c.x() - size / 2, c.y() - size / 2, c.z() - size / 2};
      for (int i = 0; i < cells; ++i)
        for (int j = 0; j < cells; ++j)
          for (int k = 0; k < cells; ++k) {
            out.centers.insert(out.centers.end(), {lo_corner[0] + (i + 0.5) * res,
                                                   lo_corner[1] + (j + 0.5) * res,
                                                   lo_corner[2] + (k + 0.5) * res});
            out.sizes.push_back(res);
            out.log_odds.push_back(lo);
          }
    }
    return out;
  });
}

bool OccupancyMap::bounds(double out_min[3], double out_max[3]) const {
  std::shared_lock lock(mutex_);
  // OctoMap's getMetricMin/Max (calcMinMax's arithmetic: a leaf's max corner is its min corner
  // plus its size), computed here: calcMinMax caches into the tree, which a reader must not
  return withTree([&](const auto& tree) -> bool {
    if (tree.size() == 0) return false;
    for (int a = 0; a < 3; ++a) {
      out_min[a] = std::numeric_limits<double>::max();
      out_max[a] = -std::numeric_limits<double>::max();
    }
    for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
      const double size = it.getSize();
      const double low[3] = {it.getX() - size / 2.0, it.getY() - size / 2.0,
                             it.getZ() - size / 2.0};
      for (int a = 0; a < 3; ++a) {
        out_min[a] = std::min(out_min[a], low[a]);
        out_max[a] = std::max(out_max[a], low[a] + size);
      }
    }
    return true;
  });
}

TreeStats OccupancyMap::stats() const {
  std::shared_lock lock(mutex_);
  return withTree([&](const auto& tree) -> TreeStats {
    TreeStats s;
    s.resolution = tree.getResolution();
    s.nodes = tree.size();
    s.memory_bytes = tree.memoryUsage();
    for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
      const double size = it.getSize();
      ++s.leaves;
      if (tree.isNodeOccupied(*it)) {
        ++s.occupied_leaves;
        s.occupied_volume += size * size * size;
      } else {
        ++s.free_leaves;
        s.free_volume += size * size * size;
      }
    }
    return s;
  });
}

void OccupancyMap::commit(std::vector<KeyUpdate>& updates, InsertStats& stats) {
  limitToInsertBox(updates, stats);  // bbx-limited insertion (ops/regions.cpp)
  if (recording_) {
    recorded_.push_back(std::move(updates));
    return;
  }
  UpdateTimes times;
  applyToTree(updates, &times);
  stats.partition_ms += times.partition_ms;
  stats.update_ms += times.update_ms;
  stats.compose_ms += times.compose_ms;
  stats.color_ms += times.color_ms;
}

void OccupancyMap::startRecording() {
  std::unique_lock lock(mutex_);
  if (kind_ != TreeKind::kPlain)
    throw InvalidArgument("update sets are recorded for plain maps only (not colour or stamped)");
  recording_ = true;
}

std::vector<std::vector<KeyUpdate>> OccupancyMap::takeRecorded() {
  std::unique_lock lock(mutex_);
  recording_ = false;
  return std::move(recorded_);
}

std::size_t OccupancyMap::applyUpdateSet(std::vector<KeyUpdate>& updates) {
  std::unique_lock lock(mutex_);
  applyToTree(updates, nullptr);
  return updates.size();
}

std::unique_ptr<OccupancyMap> OccupancyMap::compose(const std::vector<OccupancyMap*>& parts,
                                                    unsigned shard_levels, int threads) {
  if (parts.empty()) throw InvalidArgument("compose: no maps given");
  const OccupancyMap& first = *parts.front();
  for (const OccupancyMap* part : parts) {
    if (part->kind_ != TreeKind::kPlain)
      throw InvalidArgument("compose: plain maps only (not colour or stamped)");
    const MapModel& a = part->model_;
    const MapModel& b = first.model_;
    if (part->resolution() != first.resolution() || a.clamp_min != b.clamp_min ||
        a.clamp_max != b.clamp_max || a.occupancy_threshold != b.occupancy_threshold ||
        a.prob_hit != b.prob_hit || a.prob_miss != b.prob_miss)
      throw InvalidArgument("compose: the maps differ in resolution or model");
  }
  for (std::size_t i = 0; i < parts.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (parts[i] == parts[j]) throw InvalidArgument("compose: a map is given twice");
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(first.resolution(), first.model_, threads));
  std::vector<std::unique_lock<std::shared_mutex>> locks;
  std::vector<octomap::OcTree*> trees;
  for (OccupancyMap* part : parts) {
    locks.emplace_back(part->mutex_);
    trees.push_back(part->tree_.get());
  }
  try {
    composeShards(trees, shard_levels, *out->tree_);
  } catch (const std::logic_error& e) {
    throw InvalidArgument(std::string("compose: ") + e.what() +
                          " (the maps must hold disjoint shards)");
  }
  return out;
}

void OccupancyMap::clear() {
  std::unique_lock lock(mutex_);
  withTree([](auto& tree) { tree.clear(); });
}

std::unique_ptr<octomap::OcTree> OccupancyMap::valueCopy() const {
  auto copy = std::make_unique<octomap::OcTree>(resolution());
  withTree([&](const auto& tree) {
    detail::copyModel(tree, *copy);
    detail::copyBox(tree, detail::kAllKeys, false, std::numeric_limits<double>::infinity(), *copy);
  });
  return copy;
}

std::string OccupancyMap::binaryBytes() const {
  std::shared_lock lock(mutex_);
  // writeBinary thresholds and prunes the tree it is called on: do that to a copy. The
  // header is written here because the library's writeBinaryConst prints to stderr; the
  // tests compare these bytes with the library's own writeBinary.
  const std::unique_ptr<octomap::OcTree> values = valueCopy();
  lock.unlock();
  octomap::OcTree& copy = *values;
  copy.toMaxLikelihood();
  copy.prune();
  // A .bt cannot hold a root without children (its bits say "no children": the reader
  // takes the root as an inner node of nothing); a root that is a leaf (possible from an
  // .ot) is written as its eight equal children, which read back as the same voxels.
  if (copy.getRoot() != nullptr && !copy.nodeHasChildren(copy.getRoot()))
    copy.expandNode(copy.getRoot());
  std::ostringstream out;
  out << "# Octomap OcTree binary file\n"
      << "# (feel free to add / change comments, but leave the first line as it is!)\n#\n"
      << "id " << copy.getTreeType() << "\n"
      << "size " << copy.size() << "\n"
      << "res " << copy.getResolution() << "\n"
      << "data\n";
  // called by name: the library's own instance (through the vtable) prints a debug line
  copy.octomap::OccupancyOcTreeBase<octomap::OcTreeNode>::writeBinaryData(out);
  return out.str();
}

std::string OccupancyMap::fullBytes() const {
  std::ostringstream out;
  if (color_) {
    // What a ColorOcTree user writes: updateInnerOccupancy() first, which gives inner nodes
    // their children's average colour. Done in place under the exclusive lock (OctoMap's copy
    // constructor slices ColorOcTreeNode children): inner nodes' colours are read by nothing
    // else, and their occupancy is already the max of their children.
    // (ColorOcTree's updateInnerOccupancy, unlike OcTree's, does not check for an empty tree)
    std::unique_lock lock(mutex_);
    if (color_->getRoot() != nullptr) color_->updateInnerOccupancy();
    color_->write(out);
    return out.str();
  }
  std::shared_lock lock(mutex_);
  withTree([&](const auto& tree) { tree.write(out); });
  return out.str();
}

std::unique_ptr<OccupancyMap> OccupancyMap::fromBytes(const std::string& data,
                                                      const MapModel& model, int threads) {
  validateModel(model);
  return std::unique_ptr<OccupancyMap>(new OccupancyMap(readTreeFile(data, model), model, threads));
}

}  // namespace octofuse
