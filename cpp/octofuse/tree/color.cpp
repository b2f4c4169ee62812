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
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/tree/sharded_update.hpp"

namespace octofuse {

namespace {

using octomap::OcTreeKey;
using octomap::point3d;

const octomap::ColorOcTreeNode::Color kNoColor(255, 255, 255);

}  // namespace

thread_local const ColorBatch* OccupancyMap::pending_colors_ = nullptr;

// Called by commit() under the exclusive lock, after the occupancy update. Points are
// integrated in the input's order wherever two of them can reach the same node: each shard
// (the subtrees applyUpdates cuts the key space into) runs its points in order, the shards
// in parallel; points whose shard is covered by a pruned leaf above it (a large uniform
// region: its node is shared with neighbouring shards) run afterwards, serially, in order.
void OccupancyMap::integrateColors(const ColorBatch& batch) {
  const std::size_t n = batch.points.size();
  std::vector<OcTreeKey> keys(n);
  std::vector<std::uint8_t> valid(n);
  {
    constexpr std::size_t kBlock = 16384;
    const std::size_t blocks = (n + kBlock - 1) / kBlock;
    std::atomic<std::size_t> next{0};
    runParallel(std::max<std::size_t>(1, std::min<std::size_t>(threads_, blocks)),
                [&](std::size_t) {
                  for (std::size_t b = next++; b < blocks; b = next++)
                    for (std::size_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i) {
                      const point3d& p = batch.points[i];
                      valid[i] = toKey(p.x(), p.y(), p.z(), keys[i]);
                    }
                });
  }
  // ColorOcTree::integrateNodeColor(key, r, g, b), with each voxel's node (and its occupancy,
  // which colours do not change) found once per run of points (a table of the nodes found):
  // the same arithmetic on the same node
  struct NodeRef {
    octomap::ColorOcTreeNode* node;
    double occupancy;
  };
  using Cursor = FlatTable<NodeRef>;
  auto integrateAt = [&](Cursor& at, std::size_t i) {
    auto [ref, inserted] = at.emplace(packKey(keys[i]));
    if (inserted) {
      ref->node = color_->search(keys[i]);
      ref->occupancy = ref->node ? ref->node->getOccupancy() : 0.0;
    }
    octomap::ColorOcTreeNode* n = ref->node;
    if (n == nullptr) return;
    const std::uint8_t r = batch.rgb[3 * i], g = batch.rgb[3 * i + 1], b = batch.rgb[3 * i + 2];
    if (!n->isColorSet()) {
      n->setColor(r, g, b);
      return;
    }
    const octomap::ColorOcTreeNode::Color prev = n->getColor();
    const double p = ref->occupancy;
    n->setColor(static_cast<std::uint8_t>(static_cast<double>(prev.r) * p + static_cast<double>(r) * (0.99 - p)),
                static_cast<std::uint8_t>(static_cast<double>(prev.g) * p + static_cast<double>(g) * (0.99 - p)),
                static_cast<std::uint8_t>(static_cast<double>(prev.b) * p + static_cast<double>(b) * (0.99 - p)));
  };
  constexpr std::size_t kMinParallelPoints = 4096;
  if (n < kMinParallelPoints || threads_ <= 1 || color_->getRoot() == nullptr) {
    Cursor at;
    for (std::size_t i = 0; i < n; ++i)
      if (valid[i]) integrateAt(at, i);
    return;
  }
  const unsigned depth_max = color_->getTreeDepth();
  const unsigned levels = shardLevels(color_->getResolution());
  const unsigned shard_depth = depth_max - levels;
  // each point's shard (a bucket number, in order of first appearance), then the points
  // sorted by bucket, in input order within one (a counting sort)
  struct Bucket {
    std::size_t id;
  };
  FlatTable<Bucket> index;
  std::vector<std::uint32_t> bucket_of(n);
  std::vector<std::size_t> first_point;  // a point of each bucket
  std::vector<std::size_t> sizes;
  std::uint64_t last_code = ~std::uint64_t{0};  // no shard's: codes use 48 bits
  std::size_t last_bucket = 0;  // neighbouring points (pixels) mostly share a shard
  for (std::size_t i = 0; i < n; ++i) {
    if (!valid[i]) continue;
    const OcTreeKey& k = keys[i];
    const std::uint64_t code = (std::uint64_t{k[0]} >> levels) |
                               ((std::uint64_t{k[1]} >> levels) << 16) |
                               ((std::uint64_t{k[2]} >> levels) << 32);
    if (code != last_code) {
      auto [bucket, inserted] = index.emplace(code);
      if (inserted) {
        bucket->id = sizes.size();
        sizes.push_back(0);
        first_point.push_back(i);
      }
      last_code = code;
      last_bucket = bucket->id;
    }
    bucket_of[i] = static_cast<std::uint32_t>(last_bucket);
    ++sizes[last_bucket];
  }
  const std::size_t n_buckets = sizes.size();
  std::vector<std::size_t> start(n_buckets + 1, 0);
  for (std::size_t b = 0; b < n_buckets; ++b) start[b + 1] = start[b] + sizes[b];
  std::vector<std::size_t> order(start[n_buckets]);
  {
    std::vector<std::size_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < n; ++i)
      if (valid[i]) order[fill[bucket_of[i]]++] = i;
  }
  // a shard whose path from the root stops above the shard depth lies in a pruned leaf
  std::vector<std::uint8_t> shared(n_buckets, 0);
  for (std::size_t b = 0; b < n_buckets; ++b) {
    const OcTreeKey& key = keys[first_point[b]];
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
  runParallel(static_cast<std::size_t>(std::min<int>(threads_, static_cast<int>(n_buckets))),
              [&](std::size_t) {
                for (std::size_t b = next++; b < n_buckets; b = next++) {
                  if (shared[b]) continue;
                  Cursor at;
                  for (std::size_t j = start[b]; j < start[b + 1]; ++j) integrateAt(at, order[j]);
                }
              });
  std::vector<std::size_t> rest;
  for (std::size_t b = 0; b < n_buckets; ++b)
    if (shared[b]) rest.insert(rest.end(), order.begin() + start[b], order.begin() + start[b + 1]);
  std::sort(rest.begin(), rest.end());
  Cursor at;
  for (std::size_t i : rest) integrateAt(at, i);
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

}  // namespace octofuse
