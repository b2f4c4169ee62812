// Colour maps (OctoMap's ColorOcTree): coloured point clouds and depth images, colour
// queries and coloured leaves.
//
// The order is that of a ColorOcTree user: the occupancy update of the whole cloud or image
// first (insertPointCloud), then ColorOcTree::integrateNodeColor(point, r, g, b) for each
// point in the input's order, into the node holding it; updateInnerOccupancy() (inner nodes'
// colours: the average of their children's) before the tree is written (fullBytes).
#include <algorithm>
#include <atomic>
#include <cmath>

#include "octofuse/occupancy_map.hpp"
#include "octofuse/transform.hpp"
#include "octofuse/flat_table.hpp"
#include "octofuse/parallel.hpp"
#include "octofuse/sharded_update.hpp"

namespace octofuse {

namespace {

using octomap::OcTreeKey;
using octomap::point3d;

// Hands a batch to commit() for the duration of one insert call on this thread.
class ScopedColors {
 public:
  ScopedColors(const ColorBatch*& slot, const ColorBatch* batch) : slot_(slot) { slot_ = batch; }
  ~ScopedColors() { slot_ = nullptr; }
  ScopedColors(const ScopedColors&) = delete;
  ScopedColors& operator=(const ScopedColors&) = delete;

 private:
  const ColorBatch*& slot_;
};

const octomap::ColorOcTreeNode::Color kNoColor(255, 255, 255);

}  // namespace

thread_local const ColorBatch* OccupancyMap::pending_colors_ = nullptr;

template <typename T>
InsertStats OccupancyMap::insertColoredPointCloud(const T* xyz, const std::uint8_t* rgb,
                                                  std::size_t n, const double origin_in[3],
                                                  double max_range, bool discretize,
                                                  UpdateModel update) {
  if (!color_) throw InvalidArgument("colours need a colour map (color=True)");
  ColorBatch batch;
  point3d origin;
  // an origin outside the key range is refused by insertPointCloud
  if (floatPoint(origin_in[0], origin_in[1], origin_in[2], origin)) {
    for (std::size_t i = 0; i < n; ++i) {
      point3d p;
      if (!floatPoint(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], p)) continue;
      // insertPointCloud's maxrange cut: such a ray only clears, and its point has no colour
      if (max_range > 0.0 && (p - origin).norm() > max_range) continue;
      batch.points.push_back(p);
      batch.rgb.insert(batch.rgb.end(), rgb + 3 * i, rgb + 3 * i + 3);
    }
  }
  ScopedColors scope(pending_colors_, &batch);
  return insertPointCloud(xyz, n, origin_in, max_range, discretize, update);
}

template <typename T>
InsertStats OccupancyMap::insertColoredDepthImage(const T* depth, const std::uint8_t* rgb,
                                                  std::size_t height, std::size_t width,
                                                  double depth_scale, double fx, double fy,
                                                  double cx, double cy, const Pose& pose_in,
                                                  double min_range, double max_range,
                                                  std::size_t stride, bool discretize,
                                                  bool ray_range, bool projective,
                                                  UpdateModel update) {
  if (!color_) throw InvalidArgument("colours need a colour map (color=True)");
  validateCamera(depth_scale, fx, fy, cx, cy, stride);
  validateRanges(min_range, max_range);
  const Pose pose = rigidPose(pose_in);
  ColorBatch batch;
  point3d origin;
  if (floatPoint(pose.translation[0], pose.translation[1], pose.translation[2], origin)) {
    // the pixels that mark a hit, by the insert's range rules (insertDepthImage)
    for (std::size_t v = 0; v < height; v += stride)
      for (std::size_t u = 0; u < width; u += stride) {
        const double z = static_cast<double>(depth[v * width + u]) / depth_scale;
        if (!(z > 0.0)) continue;
        const double x = (static_cast<double>(u) - cx) * z / fx;
        const double y = (static_cast<double>(v) - cy) * z / fy;
        if (ray_range ? std::sqrt(x * x + y * y + z * z) < min_range
                      : (z < min_range || z > max_range))
          continue;
        const Point e = transform(pose, x, y, z);
        point3d end;
        if (!floatPoint(e.x, e.y, e.z, end)) continue;
        if (ray_range && (end - origin).norm() > max_range) continue;
        batch.points.push_back(end);
        const std::uint8_t* c = rgb + 3 * (v * width + u);
        batch.rgb.insert(batch.rgb.end(), c, c + 3);
      }
  }
  ScopedColors scope(pending_colors_, &batch);
  if (projective)
    return insertDepthImageProjective(depth, height, width, depth_scale, fx, fy, cx, cy, pose_in,
                                      min_range, max_range, stride, ray_range, update);
  return insertDepthImage(depth, height, width, depth_scale, fx, fy, cx, cy, pose_in, min_range,
                          max_range, stride, discretize, ray_range, update);
}

// Called by commit() under the exclusive lock, after the occupancy update. Points are
// integrated in the input's order wherever two of them can reach the same node: each shard
// (the subtrees applyUpdates cuts the key space into) runs its points in order, the shards
// in parallel; points whose shard is covered by a pruned leaf above it (a large uniform
// region: its node is shared with neighbouring shards) run afterwards, serially, in order.
void OccupancyMap::integrateColors(const ColorBatch& batch) {
  const std::size_t n = batch.points.size();
  std::vector<OcTreeKey> keys(n);
  std::vector<std::uint8_t> valid(n);
  for (std::size_t i = 0; i < n; ++i) {
    const point3d& p = batch.points[i];
    valid[i] = toKey(p.x(), p.y(), p.z(), keys[i]);
  }
  auto integrate = [&](std::size_t i) {
    color_->integrateNodeColor(keys[i], batch.rgb[3 * i], batch.rgb[3 * i + 1],
                               batch.rgb[3 * i + 2]);
  };
  constexpr std::size_t kMinParallelPoints = 4096;
  if (n < kMinParallelPoints || threads_ <= 1 || color_->getRoot() == nullptr) {
    for (std::size_t i = 0; i < n; ++i)
      if (valid[i]) integrate(i);
    return;
  }
  const unsigned depth_max = color_->getTreeDepth();
  const unsigned levels = shardLevels(color_->getResolution());
  const unsigned shard_depth = depth_max - levels;
  struct Bucket {
    std::size_t id;
  };
  FlatTable<Bucket> index;
  std::vector<std::vector<std::size_t>> buckets;
  for (std::size_t i = 0; i < n; ++i) {
    if (!valid[i]) continue;
    const OcTreeKey& k = keys[i];
    const std::uint64_t code = (std::uint64_t{k[0]} >> levels) |
                               ((std::uint64_t{k[1]} >> levels) << 16) |
                               ((std::uint64_t{k[2]} >> levels) << 32);
    auto [bucket, inserted] = index.emplace(code);
    if (inserted) {
      bucket->id = buckets.size();
      buckets.emplace_back();
    }
    buckets[bucket->id].push_back(i);
  }
  // a shard whose path from the root stops above the shard depth lies in a pruned leaf
  std::vector<std::uint8_t> shared(buckets.size(), 0);
  for (std::size_t b = 0; b < buckets.size(); ++b) {
    const OcTreeKey& key = keys[buckets[b].front()];
    const octomap::ColorOcTreeNode* node = color_->getRoot();
    for (unsigned depth = 0; depth < shard_depth && node != nullptr; ++depth) {
      const unsigned pos = octomap::computeChildIdx(key, depth_max - 1 - depth);
      if (!color_->nodeChildExists(node, pos)) {
        shared[b] = !color_->nodeHasChildren(node);
        node = nullptr;
      } else {
        node = color_->getNodeChild(node, pos);
      }
    }
  }
  std::atomic<std::size_t> next{0};
  runParallel(static_cast<std::size_t>(std::min<int>(threads_, static_cast<int>(buckets.size()))),
              [&](std::size_t) {
                for (std::size_t b = next++; b < buckets.size(); b = next++)
                  if (!shared[b])
                    for (std::size_t i : buckets[b]) integrate(i);
              });
  std::vector<std::size_t> rest;
  for (std::size_t b = 0; b < buckets.size(); ++b)
    if (shared[b]) rest.insert(rest.end(), buckets[b].begin(), buckets[b].end());
  std::sort(rest.begin(), rest.end());
  for (std::size_t i : rest) integrate(i);
}

void OccupancyMap::colors(const double* xyz, std::size_t n, std::uint8_t* out) const {
  std::shared_lock lock(mutex_);
  if (!color_) throw InvalidArgument("colours need a colour map (color=True)");
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    const octomap::ColorOcTreeNode* node = nullptr;
    if (toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key)) node = color_->search(key);
    const octomap::ColorOcTreeNode::Color c = node ? node->getColor() : kNoColor;
    out[3 * i] = c.r;
    out[3 * i + 1] = c.g;
    out[3 * i + 2] = c.b;
  }
}

// leaves() on the colour tree (the same leaves, in the same order), with their colours.
Leaves OccupancyMap::coloredLeaves(LeafFilter filter, bool expand, double max_voxels) const {
  if (!color_) throw InvalidArgument("colours need a colour map (color=True)");
  // leaves() refuses, with the count, to expand beyond max_voxels
  if (expand && !(leafCount(filter, true) <= max_voxels)) leaves(filter, true, max_voxels);
  std::shared_lock lock(mutex_);
  Leaves out;
  const double res = color_->getResolution();
  const unsigned depth = color_->getTreeDepth();
  for (auto it = color_->begin_leafs(), end = color_->end_leafs(); it != end; ++it) {
    const bool occupied = color_->isNodeOccupied(*it);
    if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
      continue;
    const point3d c = it.getCoordinate();
    const double size = it.getSize();
    const octomap::ColorOcTreeNode::Color rgb = it->getColor();
    const int cells = expand ? 1 << (depth - it.getDepth()) : 1;
    const double step = cells == 1 ? size : res;
    for (int i = 0; i < cells; ++i)
      for (int j = 0; j < cells; ++j)
        for (int k = 0; k < cells; ++k) {
          if (cells == 1) {
            out.centers.insert(out.centers.end(), {c.x(), c.y(), c.z()});
          } else {
            out.centers.insert(out.centers.end(), {c.x() - size / 2 + (i + 0.5) * res,
                                                   c.y() - size / 2 + (j + 0.5) * res,
                                                   c.z() - size / 2 + (k + 0.5) * res});
          }
          out.sizes.push_back(step);
          out.log_odds.push_back(it->getLogOdds());
          out.colors.insert(out.colors.end(), {rgb.r, rgb.g, rgb.b});
        }
  }
  return out;
}

template InsertStats OccupancyMap::insertColoredPointCloud<float>(const float*, const std::uint8_t*,
                                                                  std::size_t, const double*,
                                                                  double, bool, UpdateModel);
template InsertStats OccupancyMap::insertColoredPointCloud<double>(const double*,
                                                                   const std::uint8_t*,
                                                                   std::size_t, const double*,
                                                                   double, bool, UpdateModel);
#define OCTOFUSE_INSTANTIATE_COLOR_DEPTH(T)                                                  \
  template InsertStats OccupancyMap::insertColoredDepthImage<T>(                             \
      const T*, const std::uint8_t*, std::size_t, std::size_t, double, double, double, double, \
      double, const Pose&, double, double, std::size_t, bool, bool, bool, UpdateModel);
OCTOFUSE_INSTANTIATE_COLOR_DEPTH(float)
OCTOFUSE_INSTANTIATE_COLOR_DEPTH(double)
OCTOFUSE_INSTANTIATE_COLOR_DEPTH(std::uint16_t)
#undef OCTOFUSE_INSTANTIATE_COLOR_DEPTH

}  // namespace octofuse
