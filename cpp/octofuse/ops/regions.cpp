// Regions: boxes, clear_box (octomap_server's clear_bbx), crop, leaves in a box.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"
#include "octofuse/tree/sharded_update.hpp"
#include "octofuse/ops/pruned_ops.hpp"

#include <cmath>
#include <iomanip>
#include <mutex>
#include <sstream>

namespace octofuse {

using octomap::OcTreeKey;

namespace {

std::string vector3(const double v[3]) {
  std::ostringstream s;
  s << std::setprecision(10) << "(" << v[0] << ", " << v[1] << ", " << v[2] << ")";
  return s.str();
}

// A count in a message: 3 significant digits (counts reach 1e14).
std::string count(double n) {
  std::ostringstream s;
  s << std::setprecision(3) << n;
  return s.str();
}

using detail::Cube;
using detail::KeyBox;

// The nodes cutting the box's leaves creates: a leaf the box's faces cut is split into its 8
// children, and so is each child the faces cut, down to the finest voxels. Counted per leaf
// in closed form: of the cubes of one size within the leaf, those the faces cut are those
// overlapping the box less those inside it, each a product over the axes.
template <class Tree>
struct SplitCount {
  const Tree& src;
  const KeyBox& box;
  double nodes = 0.0;

  void leaf(const Cube& cube) {
    for (unsigned size = cube.size; size > 1; size /= 2) {
      const long long cubes = cube.size / size;
      double overlapping = 1.0, inside = 1.0;
      for (int a = 0; a < 3; ++a) {
        const long long lo = static_cast<long long>(box.lo[a]) - cube.first[a];
        const long long hi = static_cast<long long>(box.hi[a]) - cube.first[a];
        // cube k covers [k size, (k + 1) size - 1] relative to the leaf's first key
        const long long first_over = std::max(0LL, floorDiv(lo, size));
        const long long last_over = std::min(cubes - 1, floorDiv(hi, size));
        const long long first_in = std::max(0LL, -floorDiv(-lo, size));
        const long long last_in = std::min(cubes - 1, floorDiv(hi + 1, size) - 1);
        overlapping *= static_cast<double>(std::max(0LL, last_over - first_over + 1));
        inside *= static_cast<double>(std::max(0LL, last_in - first_in + 1));
      }
      const double cut = overlapping - inside;
      if (cut <= 0) break;  // no cube of this size is cut: none smaller is
      nodes += 8 * cut;
    }
  }
  static long long floorDiv(long long a, long long b) {
    return a >= 0 ? a / b : -((-a + b - 1) / b);
  }
  void visit(const typename Tree::NodeType* s, const Cube& cube) {
    if (!src.nodeHasChildren(s)) {
      leaf(cube);
      return;
    }
    for (unsigned i = 0; i < 8; ++i) {
      if (!src.nodeChildExists(s, i)) continue;
      const Cube c = cube.child(i);
      if (box.overlaps(c)) visit(src.getNodeChild(s, i), c);
    }
  }
};

// copyBox's walk: the source node s (or, with leaf, the part of a leaf) at cube, which
// overlaps the box, copied into d (created for it). False if nothing of it lies in the box
// (then d was given no children).
template <class Tree>
struct BoxCopy {
  using Node = typename Tree::NodeType;
  const Tree& src;
  const KeyBox& box;
  bool clamp;
  octomap::OcTree& dst;

  bool copy(const Node* s, bool leaf, const Cube& cube, octomap::OcTreeNode* d) {
    if (leaf && box.contains(cube)) {
      const float value = s->getLogOdds();
      d->setLogOdds(clamp ? detail::clampToTree(value, dst) : value);
      return true;
    }
    bool any = false;
    for (unsigned i = 0; i < 8; ++i) {
      const Node* child = s;  // a leaf cut by the box: its parts
      bool child_leaf = true;
      if (!leaf) {
        if (!src.nodeChildExists(s, i)) continue;
        child = src.getNodeChild(s, i);
        child_leaf = !src.nodeHasChildren(child);
      }
      const Cube c = cube.child(i);
      if (!box.overlaps(c)) continue;
      octomap::OcTreeNode* made = dst.createNodeChild(d, i);
      if (copy(child, child_leaf, c, made)) {
        any = true;
      } else {  // an inner node whose leaves all lie outside the box
        detail::NodeChildren<octomap::OcTreeNode>::freeEmpty(*made);
        dst.deleteNodeChild(d, i);
      }
    }
    return any;
  }
};

}  // namespace

namespace detail {

template <class Tree>
double splitNodes(const Tree& src, const KeyBox& box) {
  const auto* root = src.getRoot();
  if (!root) return 0.0;
  SplitCount<Tree> counter{src, box};
  counter.visit(root, rootCube());
  return counter.nodes;
}

template <class Tree>
void checkSplitNodes(const Tree& src, const KeyBox& box, double max_split_nodes) {
  const double split = splitNodes(src, box);
  if (!(split <= max_split_nodes))
    throw InvalidArgument("the box's faces cut pruned leaves into " + count(split) +
                          " nodes, more than the limit of " + count(max_split_nodes) +
                          " (max_nodes): use a box whose faces lie away from large pruned "
                          "leaves (or on their borders), or raise max_nodes");
}

template <class Tree>
void copyBox(const Tree& src, const KeyBox& box, bool clamp, double max_split_nodes,
             octomap::OcTree& dst) {
  checkSplitNodes(src, box, max_split_nodes);
  const auto* root = src.getRoot();
  if (!root || !box.overlaps(rootCube())) return;
  octomap::OcTreeNode* made = TreeAccess<octomap::OcTree>::makeRoot(dst);
  BoxCopy<Tree> walk{src, box, clamp, dst};
  if (!walk.copy(root, !src.nodeHasChildren(root), rootCube(), made)) {
    dst.clear();
    return;
  }
  settleAll(dst, made);
}

#define OCTOFUSE_INSTANTIATE(Tree)                                                          \
  template double splitNodes<Tree>(const Tree&, const KeyBox&);                             \
  template void checkSplitNodes<Tree>(const Tree&, const KeyBox&, double);                  \
  template void copyBox<Tree>(const Tree&, const KeyBox&, bool, double, octomap::OcTree&);
OCTOFUSE_INSTANTIATE(octomap::OcTree)
OCTOFUSE_INSTANTIATE(octomap::ColorOcTree)
OCTOFUSE_INSTANTIATE(StampedTree)
#undef OCTOFUSE_INSTANTIATE

}  // namespace detail

void OccupancyMap::checkBox(const Box& box, OcTreeKey& lo, OcTreeKey& hi) const {
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(box.min[i]) || !std::isfinite(box.max[i]))
      throw InvalidArgument("box corners must be finite, got min " + vector3(box.min) +
                            " and max " + vector3(box.max));
    if (box.min[i] > box.max[i])
      throw InvalidArgument("box min " + vector3(box.min) + " exceeds box max " +
                            vector3(box.max) + " on some axis");
  }
  const bool min_in = keyMath().coordToKeyChecked(box.min[0], box.min[1], box.min[2], lo);
  const bool max_in = keyMath().coordToKeyChecked(box.max[0], box.max[1], box.max[2], hi);
  if (!min_in || !max_in) {
    const double edge = resolution() * kKeyOffset;
    std::ostringstream s;
    s << std::setprecision(10) << "box " << (min_in ? "max " + vector3(box.max)
                                                    : "min " + vector3(box.min))
      << " lies outside the map's key range: coordinates must lie in [" << -edge << ", "
      << edge << ") m at resolution " << resolution() << " m";
    throw InvalidArgument(s.str());
  }
}

std::size_t OccupancyMap::clearBox(const Box& box, double max_split_nodes, double max_voxels) {
  std::unique_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  const KeyBox keys = detail::keyBox(lo, hi);
  const float free_log = occupancyTree().getClampingThresMinLog();
  if (stamped_) stamped_->stamp = currentStamp();
  return withTree([&](auto& tree) -> std::size_t {
    if (track_changes_ || track_updates_) {
      // every finest voxel set is recorded: OctoMap's per-voxel calls, counted first
      const auto* root = tree.getRoot();
      const double known = root ? detail::leafVoxels(tree, root, detail::rootCube(), keys) : 0;
      if (!(known <= max_voxels))
        throw InvalidArgument("the box holds " + count(known) + " known finest voxels, more "
                              "than the limit of " + count(max_voxels) + " (max_voxels) for a "
                              "map recording its changes or updates (each voxel is recorded): "
                              "use a smaller box, turn the recording off, or raise max_voxels");
      std::vector<OcTreeKey> found;
      for (auto it = tree.begin_leafs_bbx(lo, hi), end = tree.end_leafs_bbx(); it != end; ++it)
        detail::forEachFinestKey(it.getKey(), it.getDepth(), lo, hi,
                                 [&](const OcTreeKey& k) { found.push_back(k); });
      beginNativeTracking();
      for (const OcTreeKey& k : found) {
        tree.setNodeValue(k, free_log, false);
        markUpdated(k);
      }
      endNativeTracking();
      return found.size();
    }
    detail::checkSplitNodes(tree, keys, max_split_nodes);
    return static_cast<std::size_t>(detail::setKnown(tree, keys, free_log));
  });
}

std::unique_ptr<OccupancyMap> OccupancyMap::crop(const Box& box, double max_split_nodes) const {
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(resolution(), model_, threads_, kind_));
  auto values = std::make_unique<octomap::OcTree>(resolution());
  out->withTree([&](const auto& tree) { detail::copyModel(tree, *values); });
  withTree([&](const auto& tree) {
    detail::copyBox(tree, detail::keyBox(lo, hi), true, max_split_nodes, *values);
  });
  out->takeValues(std::move(values), *this, 0);
  return out;
}

Leaves OccupancyMap::leavesInBox(const Box& box, LeafFilter filter) const {
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  Leaves out;
  withTree([&](const auto& tree) {
    for (auto it = tree.begin_leafs_bbx(lo, hi), end = tree.end_leafs_bbx(); it != end; ++it)
      detail::appendLeaf(tree, it, filter, out);
  });
  return out;
}

void OccupancyMap::setInsertBox(const Box* box) {
  std::unique_lock lock(mutex_);
  if (!box) {
    has_insert_box_ = false;
    return;
  }
  checkBox(*box, insert_lo_, insert_hi_);
  insert_box_ = *box;
  has_insert_box_ = true;
}

bool OccupancyMap::insertBox(Box& out) const {
  std::shared_lock lock(mutex_);
  if (has_insert_box_) out = insert_box_;
  return has_insert_box_;
}

// Called with the map's unique lock held, by integrate() and the projective path.
void OccupancyMap::limitToInsertBox(std::vector<KeyUpdate>& updates, InsertStats& stats) const {
  if (!has_insert_box_) return;
  std::size_t kept = 0, free_kept = 0;
  for (std::size_t i = 0; i < updates.size(); ++i) {
    const OcTreeKey& k = updates[i].key;
    bool inside = true;
    for (int a = 0; a < 3 && inside; ++a) inside = k[a] >= insert_lo_[a] && k[a] <= insert_hi_[a];
    if (!inside) continue;
    if (i < stats.free_voxels) ++free_kept;
    updates[kept++] = updates[i];
  }
  updates.resize(kept);
  stats.occupied_voxels = kept - free_kept;
  stats.free_voxels = free_kept;
}

}  // namespace octofuse
