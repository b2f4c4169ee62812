// Issue 16, multi-resolution: queries and leaves at a tree depth (OctoMap's search(key,
// depth), begin_leafs(depth)), and coarsened maps.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/parity_detail.hpp"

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
  const unsigned depth = detail::kTreeDepth - static_cast<unsigned>(levels);
  const double coarse = tree_->getResolution() * std::ldexp(1.0, levels);
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(coarse, model_, threads_));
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
  return out;
}

}  // namespace octofuse
