// Multi-resolution: queries and leaves at a tree depth (OctoMap's search(key,
// depth), begin_leafs(depth)), and coarsened maps.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"
#include "octofuse/ops/pruned_ops.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <type_traits>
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
  withTree([&](const auto& tree) {
    for (std::size_t i = 0; i < n; ++i) {
      OcTreeKey key;
      const octomap::OcTreeNode* node = nullptr;
      if (tree.coordToKeyChecked(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key))
        node = tree.search(key, depth);
      out[i] = node ? node->getLogOdds() : std::nanf("");
    }
  });
}

Leaves OccupancyMap::leavesAtDepth(int depth_in, LeafFilter filter) const {
  const unsigned depth = queryDepth(depth_in);
  std::shared_lock lock(mutex_);
  Leaves out;
  withTree([&](const auto& tree) {
    for (auto it = tree.begin_leafs(depth), end = tree.end_leafs(); it != end; ++it)
      detail::appendLeaf(tree, it, filter, out);
  });
  return out;
}

std::unique_ptr<OccupancyMap> OccupancyMap::coarsen(int levels) const {
  if (levels < 0 || levels > 15)
    throw InvalidArgument("levels must lie in 0..15, got " + std::to_string(levels));
  // a colour map's inner colours are brought up to date (takeValues): exclusively
  std::unique_lock<std::shared_mutex> exclusive(mutex_, std::defer_lock);
  std::shared_lock<std::shared_mutex> shared(mutex_, std::defer_lock);
  if (color_)
    exclusive.lock();
  else
    shared.lock();
  const unsigned k = static_cast<unsigned>(levels), cut = detail::kTreeDepth - k;
  const double coarse = resolution() * std::ldexp(1.0, levels);
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(coarse, model_, threads_, kind_));
  auto values = std::make_unique<octomap::OcTree>(coarse);
  out->withTree([&](const auto& tree) { detail::copyModel(tree, *values); });
  octomap::OcTree& dst = *values;
  withTree([&](const auto& tree) {
    using Node = typename std::remove_reference_t<decltype(tree)>::NodeType;
    const Node* root = tree.getRoot();
    if (!root) return;
    // A node of depth d >= 1 covers the same space as the coarse tree's node of depth d + k:
    // both grids are aligned on the key origin. So the tree is copied node by node, cut at
    // depth 16 - k (an inner node there becomes a coarse voxel holding its value, the maximum
    // of its children), values clamped as setNodeValue clamps them; then settled as setting
    // every coarse voxel would settle it. The source's root spans 8 coarse nodes of depth k:
    // its children are placed one by one.
    auto copy = [&](auto& self, const Node* s, bool leaf, unsigned depth,
                    octomap::OcTreeNode* d) -> void {
      if (leaf || depth == cut) {
        d->setLogOdds(detail::clampToTree(s->getLogOdds(), dst));
        return;
      }
      for (unsigned i = 0; i < 8; ++i)
        if (tree.nodeChildExists(s, i)) {
          const Node* child = tree.getNodeChild(s, i);
          self(self, child, !tree.nodeHasChildren(child), depth + 1, dst.createNodeChild(d, i));
        }
    };
    octomap::OcTreeNode* coarse_root = detail::TreeAccess<octomap::OcTree>::makeRoot(dst);
    const bool root_leaf = !tree.nodeHasChildren(root);
    const unsigned edge = 1u << (15 - k);  // a depth-1 node's edge, in coarse voxels
    for (unsigned i = 0; i < 8; ++i) {
      const Node* s = root;  // a root without children: a leaf, in 8 parts
      bool leaf = true;
      if (!root_leaf) {
        if (!tree.nodeChildExists(root, i)) continue;
        s = tree.getNodeChild(root, i);
        leaf = !tree.nodeHasChildren(s);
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
  });
  out->takeValues(std::move(values), *this, k);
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

// A map made from `src` (crop: levels 0; coarsen: levels > 0) gets its values as a plain tree;
// a colour or stamped map's tree is built node for node on it (so the cost follows the nodes,
// not the voxels a pruned leaf covers). A leaf takes the colour of the source node holding it at
// its depth less `levels` (inner nodes: the average of their children, as OctoMap's
// updateInnerOccupancy gives it). A stamped leaf whose source node is finer (children of one
// value with different stamps: OcTreeStamped prunes only equal stamps) takes that subtree
// as it is when cropping, the newest stamp below it when coarsening.
void OccupancyMap::takeValues(std::unique_ptr<octomap::OcTree> values, const OccupancyMap& src,
                              unsigned levels) {
  time_ = src.time_;
  has_time_ = src.has_time_;
  auto_decay_ = src.auto_decay_;
  if (!color_ && !stamped_) {
    tree_ = std::move(values);
    return;
  }
  const octomap::OcTree& plain = *values;
  const octomap::OcTreeNode* root = plain.getRoot();
  if (root == nullptr) return;
  if (src.color_ && levels > 0 && src.color_->getRoot() != nullptr)
    src.color_->updateInnerOccupancy();  // (the caller holds src's lock exclusively)
  auto mirror = [&](auto& extra, auto&& leaf) {
    using Tree = std::remove_reference_t<decltype(extra)>;
    using Node = typename Tree::NodeType;
    auto walk = [&](auto& self, const octomap::OcTreeNode* p, Node* e, unsigned depth,
                    OcTreeKey key) -> void {
      e->setLogOdds(p->getLogOdds());
      if (!plain.nodeHasChildren(p)) {
        leaf(e, key, depth);
        return;
      }
      const unsigned bit = detail::kTreeDepth - 1 - depth;
      for (unsigned i = 0; i < 8; ++i) {
        if (!plain.nodeChildExists(p, i)) continue;
        OcTreeKey child = key;
        for (unsigned axis = 0; axis < 3; ++axis)
          if (i & (1u << axis)) child[axis] |= static_cast<octomap::key_type>(1u << bit);
        self(self, plain.getNodeChild(p, i), extra.createNodeChild(e, i), depth + 1, child);
      }
    };
    walk(walk, root, detail::TreeAccess<Tree>::makeRoot(extra), 0, OcTreeKey(0, 0, 0));
  };
  // the source's depth of a node of this map (OctoMap's search takes 0 for the finest: a
  // node above the source's root is searched at depth 1)
  auto sourceDepth = [&](unsigned depth) { return depth > levels ? depth - levels : 1u; };
  // the source point of a node of this map: its centre
  auto centre = [&](const OcTreeKey& key, unsigned depth) {
    const double size = plain.getNodeSize(depth);
    octomap::point3d c;
    for (unsigned axis = 0; axis < 3; ++axis)
      c(axis) = static_cast<float>((std::floor(static_cast<double>(key[axis]) - kKeyOffset) +
                                    0.5 * size / plain.getResolution()) * plain.getResolution());
    return c;
  };
  if (color_) {
    mirror(*color_, [&](octomap::ColorOcTreeNode* e, const OcTreeKey& key, unsigned depth) {
      const octomap::ColorOcTreeNode* from =
          src.color_->search(centre(key, depth), sourceDepth(depth));
      if (from && from->isColorSet()) e->setColor(from->getColor());
    });
  } else {
    mirror(*stamped_, [&](octomap::OcTreeNodeStamped* e, const OcTreeKey& key, unsigned depth) {
      const octomap::OcTreeNodeStamped* from =
          src.stamped_->search(centre(key, depth), sourceDepth(depth));
      if (!from) return;
      if (levels == 0 && src.stamped_->nodeHasChildren(from)) {
        auto copy = [&](auto& self, const octomap::OcTreeNodeStamped* s,
                        octomap::OcTreeNodeStamped* d) -> void {
          d->copyData(*s);
          for (unsigned i = 0; i < 8; ++i)
            if (src.stamped_->nodeChildExists(s, i))
              self(self, src.stamped_->getNodeChild(s, i), stamped_->createNodeChild(d, i));
        };
        copy(copy, from, e);
        return;
      }
      e->setTimestamp(newestStamp(*src.stamped_, from));
    });
  }
}

}  // namespace octofuse
