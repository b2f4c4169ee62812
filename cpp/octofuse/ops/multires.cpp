// Multi-resolution: queries and leaves at a tree depth (OctoMap's search(key,
// depth), begin_leafs(depth)), and coarsened maps.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"

#include <algorithm>
#include <cmath>
#include <mutex>

namespace octofuse {

using octomap::OcTreeKey;

namespace {

unsigned queryDepth(int depth) {
  if (depth < 0 || depth > static_cast<int>(detail::kTreeDepth))
    throw InvalidArgument("depth must lie in 0..16 (0: the finest), got " + std::to_string(depth));
  return depth == 0 ? detail::kTreeDepth : static_cast<unsigned>(depth);
}

}  // namespace

void OccupancyMap::logOddsAtDepth(const double* xyz, std::size_t n, int depth_in,
                                  float* out) const {
  const unsigned depth = queryDepth(depth_in);
  std::shared_lock lock(mutex_);
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    const octomap::OcTreeNode* node = nullptr;
    if (tree_->coordToKeyChecked(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key))
      node = tree_->search(key, depth);
    out[i] = node ? node->getLogOdds() : std::nanf("");
  }
}

Leaves OccupancyMap::leavesAtDepth(int depth_in, LeafFilter filter) const {
  const unsigned depth = queryDepth(depth_in);
  std::shared_lock lock(mutex_);
  Leaves out;
  for (auto it = tree_->begin_leafs(depth), end = tree_->end_leafs(); it != end; ++it) {
    detail::appendLeaf(*tree_, it, filter, out);
  }
  return out;
}

std::unique_ptr<OccupancyMap> OccupancyMap::coarsen(int levels) const {
  if (levels < 0 || levels > 15)
    throw InvalidArgument("levels must lie in 0..15, got " + std::to_string(levels));
  // a colour map's inner colours are brought up to date (copyExtrasFrom): exclusively
  std::unique_lock<std::shared_mutex> exclusive(mutex_, std::defer_lock);
  std::shared_lock<std::shared_mutex> shared(mutex_, std::defer_lock);
  if (color_)
    exclusive.lock();
  else
    shared.lock();
  const unsigned depth = detail::kTreeDepth - static_cast<unsigned>(levels);
  const double coarse = tree_->getResolution() * std::ldexp(1.0, levels);
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(coarse, model_, threads_, kind_));
  octomap::OcTree& dst = *out->tree_;
  // A node at depth d <= 16 - levels covers the same space as the coarse tree's node at depth
  // d + levels: both grids are aligned on the key origin.
  for (auto it = tree_->begin_leafs(depth), end = tree_->end_leafs(); it != end; ++it) {
    const float value = it->getLogOdds();
    const unsigned coarse_depth = it.getDepth() + static_cast<unsigned>(levels);
    const octomap::point3d c = it.getCoordinate();
    const OcTreeKey key = dst.coordToKey(c, coarse_depth);
    detail::forEachFinestKey(key, coarse_depth, detail::kAllLo, detail::kAllHi,
                             [&](const OcTreeKey& k) { dst.setNodeValue(k, value, false); });
  }
  out->copyExtrasFrom(*this, static_cast<unsigned>(levels));
  return out;
}

namespace {
// The newest stamp of the leaves under a stamped tree's node (inner nodes' own stamps are
// the wall clock at their last update: nothing to copy).
unsigned int newestStamp(const StampedTree& tree, const octomap::OcTreeNodeStamped* node) {
  if (!tree.nodeHasChildren(node)) return node->getTimestamp();
  unsigned int newest = 0;
  for (unsigned i = 0; i < 8; ++i)
    if (tree.nodeChildExists(node, i))
      newest = std::max(newest, newestStamp(tree, tree.getNodeChild(node, i)));
  return newest;
}
}  // namespace

// A map made from `src` (crop: levels 0; coarsen: levels > 0) has its plain tree; its colour
// or stamped tree takes the same finest voxels, each with the colour of the source node
// holding it at depth 16 - levels (inner nodes: the average of their children, as OctoMap's
// updateInnerOccupancy gives it) or the newest stamp below that node; then pruned as OctoMap
// prunes that tree type.
void OccupancyMap::copyExtrasFrom(const OccupancyMap& src, unsigned levels) {
  if (!color_ && !stamped_) return;
  const unsigned depth = detail::kTreeDepth - levels;
  if (src.color_ && levels > 0 && src.color_->getRoot() != nullptr)
    src.color_->updateInnerOccupancy();  // (the caller holds src's lock; colours only)
  for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it) {
    const float value = it->getLogOdds();
    detail::forEachFinestKey(it.getKey(), it.getDepth(), detail::kAllLo, detail::kAllHi,
                             [&](const OcTreeKey& k) {
      const octomap::point3d c = tree_->keyToCoord(k);
      if (color_) {
        octomap::ColorOcTreeNode* node = color_->setNodeValue(k, value, true);
        const octomap::ColorOcTreeNode* from = src.color_->search(c, depth);
        if (node && from && from->isColorSet()) node->setColor(from->getColor());
      } else {
        octomap::OcTreeNodeStamped* node = stamped_->setNodeValue(k, value, true);
        const octomap::OcTreeNodeStamped* from = src.stamped_->search(c, depth);
        if (node && from) node->setTimestamp(newestStamp(*src.stamped_, from));
      }
    });
  }
  forEachTree([](auto& tree) {
    if (tree.getRoot() != nullptr) tree.updateInnerOccupancy();
  });
  if (color_) color_->prune();
  if (stamped_) stamped_->prune();
  time_ = src.time_;
  has_time_ = src.has_time_;
  auto_decay_ = src.auto_decay_;
}

}  // namespace octofuse
