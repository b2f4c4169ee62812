// Unknown space: unknown voxels in a box (OctoMap's getUnknownLeafCenters) and
// frontiers (free voxels with an unknown face neighbour).
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"

#include <mutex>

namespace octofuse {

using octomap::OcTreeKey;

namespace {

constexpr double kMaxBoxCells = 2e8;  // refuse boxes whose cell count would exhaust memory

unsigned checkDepth(int depth) {
  if (depth < 0 || depth > static_cast<int>(detail::kTreeDepth))
    throw InvalidArgument("depth must lie in 0..16 (0: the finest), got " + std::to_string(depth));
  return depth == 0 ? detail::kTreeDepth : static_cast<unsigned>(depth);
}

}  // namespace

std::vector<double> OccupancyMap::unknownCenters(const Box& box, int depth_in) const {
  const unsigned depth = checkDepth(depth_in);
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  lo = tree_->adjustKeyAtDepth(lo, depth);
  hi = tree_->adjustKeyAtDepth(hi, depth);
  const unsigned step = 1u << (detail::kTreeDepth - depth);
  double cells = 1.0;
  for (int i = 0; i < 3; ++i) cells *= (hi[i] - lo[i]) / step + 1.0;
  if (cells > kMaxBoxCells)
    throw InvalidArgument("the box holds " + std::to_string(cells) +
                          " cells at this depth; query a smaller box or a coarser depth");
  std::vector<double> out;
  OcTreeKey k;
  for (unsigned x = lo[0]; x <= hi[0]; x += step)
    for (unsigned y = lo[1]; y <= hi[1]; y += step)
      for (unsigned z = lo[2]; z <= hi[2]; z += step) {
        k[0] = static_cast<octomap::key_type>(x);
        k[1] = static_cast<octomap::key_type>(y);
        k[2] = static_cast<octomap::key_type>(z);
        if (tree_->search(k, depth)) continue;
        const octomap::point3d c = tree_->keyToCoord(k, depth);
        out.insert(out.end(), {c.x(), c.y(), c.z()});
      }
  return out;
}

std::vector<double> OccupancyMap::frontiers(const Box* box) const {
  std::shared_lock lock(mutex_);
  OcTreeKey lo = detail::kAllLo, hi = detail::kAllHi;
  if (box) checkBox(*box, lo, hi);
  std::vector<double> out;
  auto visitLeaf = [&](const OcTreeKey& key, unsigned depth) {
    unsigned first[3], count;
    detail::leafKeyRange(key, depth, first, count);
    detail::forEachFinestKey(key, depth, lo, hi, [&](const OcTreeKey& k) {
      // a key inside a pruned leaf has only known neighbours on the leaf's inner faces
      bool boundary = false;
      for (int i = 0; i < 3 && !boundary; ++i)
        boundary = k[i] == first[i] || k[i] == first[i] + count - 1;
      if (!boundary) return;
      for (int axis = 0; axis < 3; ++axis)
        for (int dir = -1; dir <= 1; dir += 2) {
          const int v = static_cast<int>(k[axis]) + dir;
          if (v < 0 || v > 65535) continue;
          OcTreeKey n = k;
          n[axis] = static_cast<octomap::key_type>(v);
          if (!tree_->search(n)) {
            const octomap::point3d c = tree_->keyToCoord(k);
            out.insert(out.end(), {c.x(), c.y(), c.z()});
            return;
          }
        }
    });
  };
  if (box) {
    for (auto it = tree_->begin_leafs_bbx(lo, hi), end = tree_->end_leafs_bbx(); it != end; ++it)
      if (!tree_->isNodeOccupied(*it)) visitLeaf(it.getKey(), it.getDepth());
  } else {
    for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it)
      if (!tree_->isNodeOccupied(*it)) visitLeaf(it.getKey(), it.getDepth());
  }
  return out;
}

namespace {

// The occupied finest voxels with no occupied voxel among their 26 neighbours.
std::vector<OcTreeKey> speckleKeys(const octomap::OcTree& tree) {
  std::vector<OcTreeKey> found;
  for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it) {
    if (it.getDepth() != detail::kTreeDepth || !tree.isNodeOccupied(*it)) continue;
    const OcTreeKey k = it.getKey();
    bool neighbour = false;
    for (int dx = -1; dx <= 1 && !neighbour; ++dx)
      for (int dy = -1; dy <= 1 && !neighbour; ++dy)
        for (int dz = -1; dz <= 1 && !neighbour; ++dz) {
          if (!dx && !dy && !dz) continue;
          const int x = k[0] + dx, y = k[1] + dy, z = k[2] + dz;
          if (x < 0 || y < 0 || z < 0 || x > 65535 || y > 65535 || z > 65535) continue;
          const octomap::OcTreeNode* n = tree.search(OcTreeKey(x, y, z));
          neighbour = n && tree.isNodeOccupied(n);
        }
    if (!neighbour) found.push_back(k);
  }
  return found;
}

// A node's child array, which OctoMap's nodes keep to their tree classes.
template <typename Node>
struct NodeAccess : Node {
  static octomap::AbstractOcTreeNode**& childArray(Node& node) {
    return node.*(&NodeAccess::children);
  }
};

// OctoMap's deleteNode(key) for a finest leaf, as its deleteNodeRecurs does it in a release
// build: the leaf goes, then each ancestor left without children (its empty child array
// freed first: 1.9.7 leaks it, and asserts on it in a debug build); the first ancestor that
// keeps children takes the max of them (updateOccupancyChildren), the ones above are left as
// they are. A root left without children is cleared (1.9.7 would keep it as a leaf with its
// old value, standing for the whole key space).
template <typename Tree>
void deleteFinestLeaf(Tree& tree, const OcTreeKey& key) {
  using Node = typename Tree::NodeType;
  Node* path[detail::kTreeDepth + 1];
  unsigned pos[detail::kTreeDepth];
  path[0] = tree.getRoot();
  for (unsigned d = 0; d < detail::kTreeDepth; ++d) {
    pos[d] = octomap::computeChildIdx(key, detail::kTreeDepth - 1 - d);
    path[d + 1] = tree.getNodeChild(path[d], pos[d]);
  }
  for (unsigned d = detail::kTreeDepth; d-- > 0;) {
    Node* child = path[d + 1];
    octomap::AbstractOcTreeNode**& grandchildren = NodeAccess<Node>::childArray(*child);
    if (grandchildren != nullptr) {  // emptied below: all entries null
      delete[] grandchildren;
      grandchildren = nullptr;
    }
    tree.deleteNodeChild(path[d], pos[d]);
    if (tree.nodeHasChildren(path[d])) {
      path[d]->updateOccupancyChildren();
      return;
    }
  }
  tree.clear();
}

}  // namespace

std::vector<double> OccupancyMap::speckles() const {
  std::shared_lock lock(mutex_);
  std::vector<double> out;
  for (const OcTreeKey& k : speckleKeys(*tree_)) {
    const octomap::point3d c = tree_->keyToCoord(k);
    out.insert(out.end(), {c.x(), c.y(), c.z()});
  }
  return out;
}

std::size_t OccupancyMap::deleteSpeckles() {
  std::unique_lock lock(mutex_);
  const std::vector<OcTreeKey> keys = speckleKeys(*tree_);
  for (const OcTreeKey& k : keys) {
    forEachTree([&](auto& tree) { deleteFinestLeaf(tree, k); });
    markChanged(k);
    markUpdated(k);
  }
  return keys.size();
}

}  // namespace octofuse
