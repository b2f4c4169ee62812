// Maps combined: merge (log-odds added and clamped, or the larger) and compare
// (OctoMap's compare_octrees KLD, agreement of states).
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"

#include <cmath>
#include <mutex>
#include <utility>

namespace octofuse {

using octomap::OcTreeKey;

namespace {

void checkSameResolution(double a, double b) {
  if (std::abs(a - b) > 1e-9 * std::max(a, b))
    throw InvalidArgument("the maps have different resolutions (" + std::to_string(a) + " and " +
                          std::to_string(b) + " m)");
}

// compare_octrees' per-voxel KL(p1 || p2), with its cases for p1 near 0 and 1.
double kld(double p1, double p2) {
  if (p1 < 0.0001) return std::log((1 - p1) / (1 - p2)) * (1 - p1);
  if (p1 > 0.9999) return std::log(p1 / p2) * p1;
  return std::log(p1 / p2) * p1 + std::log((1 - p1) / (1 - p2)) * (1 - p1);
}

}  // namespace

MergeStats OccupancyMap::merge(const OccupancyMap& other, MergeMode mode) {
  // The other's voxels are read first, under its own lock: merging a map into itself works
  // and two merges in opposite directions cannot deadlock.
  std::vector<std::pair<OcTreeKey, float>> voxels;
  double other_resolution;
  {
    std::shared_lock lock(other.mutex_);
    other_resolution = other.tree_->getResolution();
    for (auto it = other.tree_->begin_leafs(), end = other.tree_->end_leafs(); it != end; ++it) {
      const float value = it->getLogOdds();
      detail::forEachFinestKey(it.getKey(), it.getDepth(), detail::kAllLo, detail::kAllHi,
                               [&](const OcTreeKey& k) { voxels.emplace_back(k, value); });
    }
  }
  std::unique_lock lock(mutex_);
  checkSameResolution(tree_->getResolution(), other_resolution);
  MergeStats stats;
  stats.voxels = voxels.size();
  if (stamped_) stamped_->stamp = currentStamp();
  beginNativeTracking();
  for (const auto& [key, value] : voxels) {
    const octomap::OcTreeNode* node = tree_->search(key);
    if (!node) ++stats.added;
    markUpdated(key);
    if (mode == MergeMode::kAdd)
      forEachTree([&](auto& tree) { tree.updateNode(key, value, false); });
    else if (!node || value > node->getLogOdds())
      forEachTree([&](auto& tree) { tree.setNodeValue(key, value, false); });
  }
  endNativeTracking();
  return stats;
}

CompareStats OccupancyMap::compare(const OccupancyMap& other) const {
  std::shared_lock lock(mutex_, std::defer_lock), other_lock(other.mutex_, std::defer_lock);
  if (&other == this) {
    lock.lock();
  } else {  // a fixed order: two compares in opposite directions cannot deadlock
    if (this < &other) { lock.lock(); other_lock.lock(); }
    else { other_lock.lock(); lock.lock(); }
  }
  checkSameResolution(tree_->getResolution(), other.tree_->getResolution());
  const octomap::OcTree& a = *tree_;
  const octomap::OcTree& b = *other.tree_;
  CompareStats s;
  for (auto it = a.begin_leafs(), end = a.end_leafs(); it != end; ++it) {
    const float la = it->getLogOdds();
    const double pa = it->getOccupancy();
    const bool occ_a = a.isNodeOccupied(*it);
    detail::forEachFinestKey(it.getKey(), it.getDepth(), detail::kAllLo, detail::kAllHi,
                             [&](const OcTreeKey& k) {
                               const octomap::OcTreeNode* n = b.search(k);
                               if (!n) {
                                 ++s.only_first;
                                 return;
                               }
                               ++s.both;
                               const bool occ_b = b.isNodeOccupied(n);
                               if (occ_a == occ_b) ++s.agree;
                               else if (occ_a) ++s.occupied_free;
                               else ++s.free_occupied;
                               s.kld += kld(pa, n->getOccupancy());
                               s.max_abs_log_odds = std::max(
                                   s.max_abs_log_odds,
                                   static_cast<double>(std::abs(la - n->getLogOdds())));
                             });
  }
  for (auto it = b.begin_leafs(), end = b.end_leafs(); it != end; ++it)
    detail::forEachFinestKey(it.getKey(), it.getDepth(), detail::kAllLo, detail::kAllHi,
                             [&](const OcTreeKey& k) {
                               if (!a.search(k)) ++s.only_second;
                             });
  return s;
}

}  // namespace octofuse
