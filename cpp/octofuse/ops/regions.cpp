// Regions: boxes, clear_box (octomap_server's clear_bbx), crop, leaves in a box.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"
#include "octofuse/tree/sharded_update.hpp"

#include <cmath>
#include <mutex>

namespace octofuse {

using octomap::OcTreeKey;

void OccupancyMap::checkBox(const Box& box, OcTreeKey& lo, OcTreeKey& hi) const {
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(box.min[i]) || !std::isfinite(box.max[i]))
      throw InvalidArgument("box corners must be finite");
    if (box.min[i] > box.max[i])
      throw InvalidArgument("box min must not exceed box max on any axis");
  }
  if (!tree_->coordToKeyChecked(box.min[0], box.min[1], box.min[2], lo) ||
      !tree_->coordToKeyChecked(box.max[0], box.max[1], box.max[2], hi))
    throw InvalidArgument("box corners must lie inside the map's key range");
}

std::size_t OccupancyMap::clearBox(const Box& box) {
  std::unique_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  std::vector<OcTreeKey> keys;
  for (auto it = tree_->begin_leafs_bbx(lo, hi), end = tree_->end_leafs_bbx(); it != end; ++it)
    detail::forEachFinestKey(it.getKey(), it.getDepth(), lo, hi,
                             [&](const OcTreeKey& k) { keys.push_back(k); });
  const float free_log = tree_->getClampingThresMinLog();
  if (stamped_) stamped_->stamp = currentStamp();
  beginNativeTracking();
  for (const OcTreeKey& k : keys) {
    forEachTree([&](auto& tree) { tree.setNodeValue(k, free_log, false); });
    markUpdated(k);
  }
  endNativeTracking();
  return keys.size();
}

std::unique_ptr<OccupancyMap> OccupancyMap::crop(const Box& box) const {
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  std::unique_ptr<OccupancyMap> out(
      new OccupancyMap(tree_->getResolution(), model_, threads_, kind_));
  octomap::OcTree& dst = *out->tree_;
  for (auto it = tree_->begin_leafs_bbx(lo, hi), end = tree_->end_leafs_bbx(); it != end; ++it) {
    const float value = it->getLogOdds();
    detail::forEachFinestKey(it.getKey(), it.getDepth(), lo, hi,
                             [&](const OcTreeKey& k) { dst.setNodeValue(k, value, false); });
  }
  out->copyExtrasFrom(*this, 0);
  return out;
}

Leaves OccupancyMap::leavesInBox(const Box& box, LeafFilter filter) const {
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  Leaves out;
  for (auto it = tree_->begin_leafs_bbx(lo, hi), end = tree_->end_leafs_bbx(); it != end; ++it) {
    detail::appendLeaf(*tree_, it, filter, out);
  }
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
