// Helpers shared by the operations on trees (regions, combine, unknown, multires): the finest keys
// under a leaf, a key range test. Internal to the core.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/occupancy_map.hpp"

#include <algorithm>
#include <cstdint>

namespace octofuse::detail {

constexpr unsigned kTreeDepth = 16;

/// Appends the leaf at `it` (any of OctoMap's leaf iterators) to `out` if `filter` keeps it.
template <typename Iterator>
void appendLeaf(const octomap::AbstractOccupancyOcTree& tree, const Iterator& it, LeafFilter filter,
                Leaves& out) {
  const bool occupied = tree.isNodeOccupied(*it);
  if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
    return;
  const octomap::point3d c = it.getCoordinate();
  out.centers.insert(out.centers.end(), {c.x(), c.y(), c.z()});
  out.sizes.push_back(it.getSize());
  out.log_odds.push_back(it->getLogOdds());
}

/// The finest keys a node at `depth` with key `key` covers: [first, first + count) per axis.
inline void leafKeyRange(const octomap::OcTreeKey& key, unsigned depth, unsigned first[3],
                         unsigned& count) {
  const unsigned half = depth < kTreeDepth ? (1u << (kTreeDepth - depth - 1)) : 0u;
  count = 1u << (kTreeDepth - depth);
  for (int i = 0; i < 3; ++i) first[i] = static_cast<unsigned>(key[i]) - half;
}

/// Calls visit(key) for every finest key under the node (key, depth) inside [lo, hi].
template <typename Visit>
void forEachFinestKey(const octomap::OcTreeKey& key, unsigned depth, const octomap::OcTreeKey& lo,
                      const octomap::OcTreeKey& hi, Visit visit) {
  unsigned first[3], count;
  leafKeyRange(key, depth, first, count);
  unsigned from[3], to[3];  // inclusive
  for (int i = 0; i < 3; ++i) {
    from[i] = std::max<unsigned>(first[i], lo[i]);
    to[i] = std::min<unsigned>(first[i] + count - 1, hi[i]);
    if (from[i] > to[i]) return;
  }
  octomap::OcTreeKey k;
  for (unsigned x = from[0]; x <= to[0]; ++x)
    for (unsigned y = from[1]; y <= to[1]; ++y)
      for (unsigned z = from[2]; z <= to[2]; ++z) {
        k[0] = static_cast<octomap::key_type>(x);
        k[1] = static_cast<octomap::key_type>(y);
        k[2] = static_cast<octomap::key_type>(z);
        visit(k);
      }
}

inline const octomap::OcTreeKey kAllLo(0, 0, 0);
inline const octomap::OcTreeKey kAllHi(65535, 65535, 65535);

}  // namespace octofuse::detail
