// The OctoMap tree types a map can be besides the plain OcTree: ColorOcTree (a colour per
// voxel) and OcTreeStamped (a time stamp per voxel), and the change records of OctoMap's
// change detection. Internal to the core.
#pragma once

#include <octomap/ColorOcTree.h>
#include <octomap/OcTreeStamped.h>

#include <cstdint>

namespace octofuse {

/// Which OctoMap tree a map is: OcTree, ColorOcTree or OcTreeStamped.
enum class TreeKind { kPlain = 0, kColor = 1, kStamped = 2 };

/// OctoMap's OcTreeStamped, with the stamp its updateNodeLogOdds writes given (`stamp`)
/// instead of read from time(NULL) at each call, so one insertion stamps all its voxels alike
/// and recorded data can carry its own times. Everything else (node type, pruning, the .ot
/// id and bytes, degradeOutdatedNodes' rule) is OctoMap's. Inner nodes are stamped by
/// OctoMap's own code (time(NULL) in updateOccupancyChildren): they are neither saved nor
/// read by anything of octofuse.
class StampedTree : public octomap::OcTreeStamped {
 public:
  using octomap::OcTreeStamped::OcTreeStamped;

  void updateNodeLogOdds(octomap::OcTreeNodeStamped* node, const float& update) const override {
    octomap::OccupancyOcTreeBase<octomap::OcTreeNodeStamped>::updateNodeLogOdds(node, update);
    node->setTimestamp(stamp);
  }

  unsigned int stamp = 0;  ///< seconds, what updated leaves are stamped with
};

}  // namespace octofuse
