// Unknown space: unknown voxels in a box (OctoMap's getUnknownLeafCenters) and
// frontiers (free voxels with an unknown face neighbour).
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"
#include "octofuse/ops/pruned_ops.hpp"

#include <algorithm>
#include <iomanip>
#include <limits>
#include <mutex>
#include <sstream>

namespace octofuse {

using octomap::OcTreeKey;

namespace {

using detail::Cube;
using detail::KeyBox;

unsigned checkDepth(int depth) {
  if (depth < 0 || depth > static_cast<int>(detail::kTreeDepth))
    throw InvalidArgument("depth must lie in 0..16 (0: the finest), got " + std::to_string(depth));
  return depth == 0 ? detail::kTreeDepth : static_cast<unsigned>(depth);
}

std::string count(double n) {
  std::ostringstream s;
  s << std::setprecision(3) << n;
  return s.str();
}

// Calls unknown(part) for the parts of `query` no node of the tree covers down to `depth`
// (a missing child on the way; a leaf, or a node at `depth`, is known): disjoint boxes,
// found on the tree's nodes, never voxel by voxel.
template <typename Tree, typename Unknown>
void unknownParts(const Tree& tree, const typename Tree::NodeType* node, const Cube& cube,
                  unsigned node_depth, unsigned depth, const KeyBox& query, Unknown unknown) {
  if (node_depth >= depth || !tree.nodeHasChildren(node)) return;
  for (unsigned i = 0; i < 8; ++i) {
    const Cube c = cube.child(i);
    if (!query.overlaps(c)) continue;
    if (!tree.nodeChildExists(node, i)) {
      KeyBox part;
      for (int a = 0; a < 3; ++a) {
        part.lo[a] = std::max(c.first[a], query.lo[a]);
        part.hi[a] = std::min(c.last(a), query.hi[a]);
      }
      unknown(part);
    } else {
      unknownParts(tree, tree.getNodeChild(node, i), c, node_depth + 1, depth, query, unknown);
    }
  }
}

template <typename Tree, typename Unknown>
void forUnknownParts(const Tree& tree, unsigned depth, const KeyBox& query, Unknown unknown) {
  if (const auto* root = tree.getRoot())
    unknownParts(tree, root, detail::rootCube(), 0, depth, query, unknown);
  else
    unknown(query);
}

}  // namespace

std::vector<double> OccupancyMap::unknownCenters(const Box& box, int depth_in,
                                                 double max_voxels) const {
  const unsigned depth = checkDepth(depth_in);
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  // the cells of this depth the box overlaps, in finest keys
  const unsigned shift = detail::kTreeDepth - depth, step = 1u << shift;
  KeyBox cells;
  for (int a = 0; a < 3; ++a) {
    cells.lo[a] = (static_cast<unsigned>(lo[a]) >> shift) << shift;
    cells.hi[a] = ((static_cast<unsigned>(hi[a]) >> shift) << shift) + step - 1;
  }
  std::vector<KeyBox> parts;
  double found = 0.0;
  withTree([&](const auto& tree) {
    forUnknownParts(tree, depth, cells, [&](const KeyBox& part) {
      parts.push_back(part);
      found += part.voxels() / (static_cast<double>(step) * step * step);
    });
  });
  if (!(found <= max_voxels))
    throw InvalidArgument("the box holds " + count(found) + " unknown cells at depth " +
                          std::to_string(depth) + ", more than the limit of " +
                          count(max_voxels) + " (max_voxels): query a smaller box or a coarser "
                          "depth, or raise max_voxels");
  std::vector<double> out;
  out.reserve(static_cast<std::size_t>(3 * found));
  const unsigned half = step / 2;  // a cell's key: its centre (OctoMap's adjustKeyAtDepth)
  OcTreeKey k;
  for (const KeyBox& part : parts)
    for (unsigned x = part.lo[0]; x <= part.hi[0]; x += step)
      for (unsigned y = part.lo[1]; y <= part.hi[1]; y += step)
        for (unsigned z = part.lo[2]; z <= part.hi[2]; z += step) {
          k[0] = static_cast<octomap::key_type>(x + half);
          k[1] = static_cast<octomap::key_type>(y + half);
          k[2] = static_cast<octomap::key_type>(z + half);
          const octomap::point3d c = keyMath().keyToCoord(k, depth);
          out.insert(out.end(), {c.x(), c.y(), c.z()});
        }
  return out;
}

namespace {

// The frontier voxels on one face of a free leaf: the face's voxels (in the box) whose
// neighbours across the face are unknown, as a box one voxel thick.
struct FaceRun {
  KeyBox voxels;
  Cube leaf;
  int face;  ///< 2 * axis + (0: the min side, 1: the max side)
};

}  // namespace

std::vector<double> OccupancyMap::frontiers(const Box* box, double max_voxels) const {
  std::shared_lock lock(mutex_);
  return withTree([&](const auto& tree) -> std::vector<double> {
    OcTreeKey lo = detail::kAllLo, hi = detail::kAllHi;
    if (box) checkBox(*box, lo, hi);
    const KeyBox keys = detail::keyBox(lo, hi);
    auto unknownAt = [&](const OcTreeKey& k, int axis, int dir) {
      const int v = static_cast<int>(k[axis]) + dir;
      if (v < 0 || v > 65535) return false;  // beyond the key range: nothing to explore
      OcTreeKey n = k;
      n[axis] = static_cast<octomap::key_type>(v);
      return tree.search(n) == nullptr;
    };
    // Finest leaves: their six neighbours looked up. Larger leaves: only their faces can have
    // unknown neighbours, found per face on the tree's nodes (a face of a leaf near the root
    // holds 2^30 voxels).
    std::vector<OcTreeKey> single;
    std::vector<FaceRun> runs;
    double found = 0.0;
    auto visitLeaf = [&](const OcTreeKey& key, unsigned depth) {
      if (depth == detail::kTreeDepth) {
        for (int face = 0; face < 6; ++face)
          if (unknownAt(key, face / 2, face % 2 ? 1 : -1)) {
            single.push_back(key);
            found += 1;
            return;
          }
        return;
      }
      const Cube leaf = detail::cubeOf(key, depth);
      KeyBox inside;  // the leaf's voxels in the box
      for (int a = 0; a < 3; ++a) {
        inside.lo[a] = std::max(leaf.first[a], keys.lo[a]);
        inside.hi[a] = std::min(leaf.last(a), keys.hi[a]);
      }
      for (int face = 0; face < 6; ++face) {
        const int axis = face / 2, dir = face % 2 ? 1 : -1;
        const unsigned plane = dir < 0 ? leaf.first[axis] : leaf.last(axis);
        const int beyond = static_cast<int>(plane) + dir;
        if (plane < inside.lo[axis] || plane > inside.hi[axis] || beyond < 0 || beyond > 65535)
          continue;
        KeyBox across = inside;
        across.lo[axis] = across.hi[axis] = static_cast<unsigned>(beyond);
        forUnknownParts(tree, detail::kTreeDepth, across, [&](KeyBox part) {
          part.lo[axis] = part.hi[axis] = plane;
          runs.push_back({part, leaf, face});
          found += part.voxels();
        });
      }
    };
    if (box) {
      for (auto it = tree.begin_leafs_bbx(lo, hi), end = tree.end_leafs_bbx(); it != end; ++it)
        if (!tree.isNodeOccupied(*it)) visitLeaf(it.getKey(), it.getDepth());
    } else {
      for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it)
        if (!tree.isNodeOccupied(*it)) visitLeaf(it.getKey(), it.getDepth());
    }
    // A voxel on an edge or corner of a leaf lies on several faces: it is the frontier voxel
    // of the first of them with an unknown neighbour.
    auto firstFace = [&](const OcTreeKey& k, const FaceRun& run) {
      for (int face = 0; face < run.face; ++face) {
        const int axis = face / 2, dir = face % 2 ? 1 : -1;
        const unsigned plane = dir < 0 ? run.leaf.first[axis] : run.leaf.last(axis);
        if (k[axis] == plane && unknownAt(k, axis, dir)) return false;
      }
      return true;
    };
    // Visits the frontier voxels of the runs; stops (false) once `limit` are passed.
    auto forEachRunVoxel = [&](double limit, auto visit) {
      double n = static_cast<double>(single.size());
      if (n > limit) return false;
      OcTreeKey k;
      for (const FaceRun& run : runs)
        for (unsigned x = run.voxels.lo[0]; x <= run.voxels.hi[0]; ++x)
          for (unsigned y = run.voxels.lo[1]; y <= run.voxels.hi[1]; ++y)
            for (unsigned z = run.voxels.lo[2]; z <= run.voxels.hi[2]; ++z) {
              k[0] = static_cast<octomap::key_type>(x);
              k[1] = static_cast<octomap::key_type>(y);
              k[2] = static_cast<octomap::key_type>(z);
              if (!firstFace(k, run)) continue;
              if (++n > limit) return false;
              visit(k);
            }
      return true;
    };
    // `found` counts edge voxels once per face: when it is above the limit, count exactly
    if (!(found <= max_voxels) && !forEachRunVoxel(max_voxels, [](const OcTreeKey&) {}))
      throw InvalidArgument("the map has about " + count(found) + " frontier voxels" +
                            (box ? " in the box" : "") + ", more than the limit of " +
                            count(max_voxels) + " (max_voxels): query a box, or raise max_voxels");
    std::vector<double> out;
    out.reserve(static_cast<std::size_t>(3 * std::min(found, max_voxels)));
    auto add = [&](const OcTreeKey& k) {
      const octomap::point3d c = tree.keyToCoord(k);
      out.insert(out.end(), {c.x(), c.y(), c.z()});
    };
    for (const OcTreeKey& k : single) add(k);
    forEachRunVoxel(std::numeric_limits<double>::infinity(), add);
    return out;
  });
}

namespace {

// The occupied finest voxels with no occupied voxel among their 26 neighbours.
template <typename Tree>
std::vector<OcTreeKey> speckleKeys(const Tree& tree) {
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
  const std::vector<OcTreeKey> found =
      withTree([](const auto& tree) { return speckleKeys(tree); });
  for (const OcTreeKey& k : found) {
    const octomap::point3d c = keyMath().keyToCoord(k);
    out.insert(out.end(), {c.x(), c.y(), c.z()});
  }
  return out;
}

std::size_t OccupancyMap::deleteSpeckles() {
  std::unique_lock lock(mutex_);
  return withTree([&](auto& tree) {
    const std::vector<OcTreeKey> found = speckleKeys(tree);
    for (const OcTreeKey& k : found) {
      deleteFinestLeaf(tree, k);
      markChanged(k);
      markUpdated(k);
    }
    return found.size();
  });
}

}  // namespace octofuse
