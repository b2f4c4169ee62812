// Issue 16, multi-resolution: queries and leaves at a tree depth (OctoMap's search(key,
// depth), begin_leafs(depth)), and coarsened maps.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/parity_detail.hpp"
#include "octofuse/pruned_ops.hpp"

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
  std::shared_lock lock(mutex_);
  const unsigned k = static_cast<unsigned>(levels), cut = detail::kTreeDepth - k;
  const double coarse = tree_->getResolution() * std::ldexp(1.0, levels);
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(coarse, model_, threads_));
  octomap::OcTree& dst = *out->tree_;
  const octomap::OcTreeNode* root = tree_->getRoot();
  if (!root) return out;
  // A node of depth d >= 1 covers the same space as the coarse tree's node of depth d + k:
  // both grids are aligned on the key origin. So the tree is copied node by node, cut at
  // depth 16 - k (an inner node there becomes a coarse voxel holding its value, the maximum
  // of its children), values clamped as setNodeValue clamps them; then settled as setting
  // every coarse voxel would settle it. The source's root spans 8 coarse nodes of depth k:
  // its children are placed one by one.
  auto copy = [&](auto& self, const octomap::OcTreeNode* s, bool leaf, unsigned depth,
                  octomap::OcTreeNode* d) -> void {
    if (leaf || depth == cut) {
      d->setLogOdds(detail::clampToTree(s->getLogOdds(), dst));
      return;
    }
    for (unsigned i = 0; i < 8; ++i)
      if (tree_->nodeChildExists(s, i)) {
        const octomap::OcTreeNode* child = tree_->getNodeChild(s, i);
        self(self, child, !tree_->nodeHasChildren(child), depth + 1, dst.createNodeChild(d, i));
      }
  };
  octomap::OcTreeNode* coarse_root = detail::TreeAccess<octomap::OcTree>::makeRoot(dst);
  const bool root_leaf = !tree_->nodeHasChildren(root);
  const unsigned edge = 1u << (15 - k);  // a depth-1 node's edge, in coarse voxels
  for (unsigned i = 0; i < 8; ++i) {
    const octomap::OcTreeNode* s = root;  // a root without children: a leaf, in 8 parts
    bool leaf = true;
    if (!root_leaf) {
      if (!tree_->nodeChildExists(root, i)) continue;
      s = tree_->getNodeChild(root, i);
      leaf = !tree_->nodeHasChildren(s);
    }
    OcTreeKey first;  // the coarse key of the child's first voxel
    for (int a = 0; a < 3; ++a)
      first[a] = static_cast<octomap::key_type>(((i >> a) & 1) ? kKeyOffset : kKeyOffset - edge);
    octomap::OcTreeNode* d = coarse_root;
    for (unsigned depth = 0; depth <= k; ++depth) {
      const unsigned pos = octomap::computeChildIdx(first, static_cast<int>(15 - depth));
      d = dst.nodeChildExists(d, pos) ? dst.getNodeChild(d, pos) : dst.createNodeChild(d, pos);
    }
    copy(copy, s, leaf, 1, d);
  }
  detail::settleAll(dst, coarse_root);
  return out;
}

}  // namespace octofuse
