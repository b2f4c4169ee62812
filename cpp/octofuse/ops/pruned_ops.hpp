// Walks of the octree on pruned leaves, for the operations on whole maps (merge, compare,
// crop, coarsen, clear_box, unknown space, frontiers, distance maps): a pruned leaf near the
// root stands for up to 2^45 finest voxels, so these walks never visit a leaf's voxels one by
// one. Each gives the tree OctoMap's per-voxel calls (updateNode / setNodeValue with
// lazy_eval false on every finest key) would give. Internal to the core.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/tree/tree_kinds.hpp"

#include "octofuse/ops/parity_detail.hpp"

#include <algorithm>
#include <cstdint>

namespace octofuse::detail {

/// A node's place: its first finest key on each axis and its edge in finest voxels
/// (2^(16 - depth)).
struct Cube {
  unsigned first[3];
  unsigned size;

  /// Child i in OctoMap's order (bit 0: x, bit 1: y, bit 2: z in the upper half).
  Cube child(unsigned i) const {
    const unsigned half = size / 2;
    return {{first[0] + ((i & 1) ? half : 0), first[1] + ((i & 2) ? half : 0),
             first[2] + ((i & 4) ? half : 0)},
            half};
  }
  unsigned last(int axis) const { return first[axis] + size - 1; }
};

inline Cube rootCube() { return {{0, 0, 0}, 1u << kTreeDepth}; }

/// The node (key, depth) of an OctoMap leaf iterator as a Cube.
inline Cube cubeOf(const octomap::OcTreeKey& key, unsigned depth) {
  Cube c;
  leafKeyRange(key, depth, c.first, c.size);
  return c;
}

/// Finest keys lo..hi on each axis, both included.
struct KeyBox {
  unsigned lo[3];
  unsigned hi[3];

  bool overlaps(const Cube& c) const {
    for (int a = 0; a < 3; ++a)
      if (c.last(a) < lo[a] || c.first[a] > hi[a]) return false;
    return true;
  }
  bool contains(const Cube& c) const {
    for (int a = 0; a < 3; ++a)
      if (c.first[a] < lo[a] || c.last(a) > hi[a]) return false;
    return true;
  }
  /// The finest voxels of c inside the box (c overlapping it).
  double overlapVoxels(const Cube& c) const {
    double n = 1.0;
    for (int a = 0; a < 3; ++a)
      n *= std::min(c.last(a), hi[a]) - std::max(c.first[a], lo[a]) + 1.0;
    return n;
  }
  double voxels() const {
    return (hi[0] - lo[0] + 1.0) * (hi[1] - lo[1] + 1.0) * (hi[2] - lo[2] + 1.0);
  }
};

inline KeyBox keyBox(const octomap::OcTreeKey& lo, const octomap::OcTreeKey& hi) {
  return {{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}};
}

inline const KeyBox kAllKeys{{0, 0, 0}, {65535, 65535, 65535}};

/// Finest voxels under a node of depth `depth`: 8^(16 - depth), at most 2^48 (exact in
/// 64 bits and in a double).
inline std::uint64_t voxelsAt(unsigned depth) {
  return std::uint64_t(1) << (3 * (kTreeDepth - depth));
}

/// What OctoMap's setNodeValue does to a value before writing it.
template <class Tree>
float clampToTree(float value, const Tree& tree) {
  return std::min(std::max(value, tree.getClampingThresMinLog()), tree.getClampingThresMaxLog());
}

/// The protected parts of OctoMap's trees the walks need: the root of an empty tree, and a
/// node's child array once its children are gone (1.9.7's deleteNodeChild leaves it).
template <class Tree>
struct TreeAccess : Tree {
  using Node = typename Tree::NodeType;

  /// The root, created (a new node, value 0) if the tree is empty.
  static Node* makeRoot(Tree& tree) {
    Node*& root = tree.*(&TreeAccess::root);
    if (!root) {
      root = new Node();
      ++(tree.*(&TreeAccess::tree_size));
      tree.*(&TreeAccess::size_changed) = true;
    }
    return root;
  }
};

template <class Node>
struct NodeChildren : Node {
  /// Frees the child array of a node whose children have all been deleted.
  static void freeEmpty(Node& node) {
    octomap::AbstractOcTreeNode**& children = node.*(&NodeChildren::children);
    delete[] children;
    children = nullptr;
  }
};

/// What OctoMap does to a node on the path of an update once the update below it is done
/// (setNodeValueRecurs / updateNodeRecurs): prune it if its children are equal leaves, else
/// give it the maximum of its children. Except at the root, which keeps its children as
/// OctoMap's prune() keeps them: a .bt file cannot hold a root without children (OctoMap's
/// reader takes it for an inner node, and the whole key space comes back occupied).
template <class Tree>
void settle(Tree& tree, typename Tree::NodeType* node) {
  if (node == tree.getRoot() || !tree.pruneNode(node)) node->updateOccupancyChildren();
}

/// settle() on every inner node, children first: the tree a set of setNodeValue calls on
/// every finest voxel of a freshly built tree gives (each node on some update's path).
template <class Tree>
void settleAll(Tree& tree, typename Tree::NodeType* node) {
  if (!tree.nodeHasChildren(node)) return;
  for (unsigned i = 0; i < 8; ++i)
    if (tree.nodeChildExists(node, i)) settleAll(tree, tree.getNodeChild(node, i));
  settle(tree, node);
}

/// The finest voxels of the leaves under `node` (of depth `depth`), in `box`.
template <class Tree>
double leafVoxels(const Tree& tree, const typename Tree::NodeType* node, const Cube& cube,
                  const KeyBox& box) {
  if (!box.overlaps(cube)) return 0.0;
  if (!tree.nodeHasChildren(node)) return box.overlapVoxels(cube);
  double n = 0.0;
  for (unsigned i = 0; i < 8; ++i)
    if (tree.nodeChildExists(node, i))
      n += leafVoxels(tree, tree.getNodeChild(node, i), cube.child(i), box);
  return n;
}

/// Sets every known finest voxel of `box` to `value` (clamped) on pruned leaves, as
/// setNodeValue(key, value, false) on each of them would: a leaf inside the box is set whole,
/// a leaf the box's faces cut is expanded (OctoMap's expandNode) down to its parts inside,
/// and the nodes on the way are settled. Returns how many finest voxels.
template <class Tree>
std::uint64_t setKnown(Tree& tree, const KeyBox& box, float value) {
  struct Walk {
    Tree& tree;
    const KeyBox& box;
    float value;
    std::uint64_t voxels = 0;

    bool visit(typename Tree::NodeType* node, const Cube& cube) {
      if (!tree.nodeHasChildren(node)) {
        if (box.contains(cube)) {
          node->setLogOdds(value);
          voxels += std::uint64_t(cube.size) * cube.size * cube.size;
          return true;
        }
        tree.expandNode(node);
      }
      bool touched = false;
      for (unsigned i = 0; i < 8; ++i) {
        if (!tree.nodeChildExists(node, i)) continue;
        const Cube c = cube.child(i);
        if (box.overlaps(c)) touched |= visit(tree.getNodeChild(node, i), c);
      }
      if (touched) settle(tree, node);
      return touched;
    }
  };
  auto* root = tree.getRoot();
  if (!root) return 0;
  Walk walk{tree, box, clampToTree(value, tree)};
  walk.visit(root, rootCube());
  return walk.voxels;
}

/// Copies src's finest voxels in `box` into the empty tree dst without visiting them one by
/// one: a leaf inside the box is copied whole, a leaf the box's faces cut is split into the
/// children the box overlaps. With `clamp`, values are clamped to dst's bounds
/// (setNodeValue's rule): the tree is then the one setNodeValue(key, value, false) on each
/// voxel gives. Throws InvalidArgument, before anything is built, when cutting leaves would
/// create more than `max_split_nodes` nodes (defined in regions.cpp).
/// src is a tree of any kind (OcTree, ColorOcTree, StampedTree); dst holds values only.
template <class Tree>
void copyBox(const Tree& src, const KeyBox& box, bool clamp, double max_split_nodes,
             octomap::OcTree& dst);

/// The nodes cutting src's leaves at the box's faces creates (8 per leaf split, as
/// expandNode does; copyBox keeps those the box overlaps), without making them.
template <class Tree>
double splitNodes(const Tree& src, const KeyBox& box);
/// Throws InvalidArgument, with the count, if splitNodes is above the limit (max_nodes).
template <class Tree>
void checkSplitNodes(const Tree& src, const KeyBox& box, double max_split_nodes);

/// Gives dst src's sensor model, clamping bounds and occupancy threshold.
template <class From, class To>
void copyModel(const From& src, To& dst) {
  dst.setProbHit(src.getProbHit());
  dst.setProbMiss(src.getProbMiss());
  dst.setClampingThresMin(src.getClampingThresMin());
  dst.setClampingThresMax(src.getClampingThresMax());
  dst.setOccupancyThres(src.getOccupancyThres());
}

}  // namespace octofuse::detail
