// The tree update of one insertion, on several threads, giving exactly the tree that serial
// OctoMap updateNode(key, log_odds, false) calls give.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/util/flat_table.hpp"
#include "octofuse/tree/tree_kinds.hpp"

#include <cstddef>
#include <vector>

namespace octofuse {

/// One key's log-odds change; an insertion's update set holds each key once.
struct KeyUpdate {
  octomap::OcTreeKey key;
  float log_odds;
};

/// The update set's free part: every key of `sets` once (the sets may share keys), except
/// those in `occupied` (occupied wins), each with `log_odds`; built on `threads` threads, in
/// an order fixed by the sets' contents.
std::vector<KeyUpdate> freeUpdates(const std::vector<FlatKeySet>& sets, const FlatKeySet& occupied,
                                   float log_odds, int threads);

/// Milliseconds spent in applyUpdates' stages, added to: the early aborts and the shards'
/// buckets; the paths to the shards and the shard updates (or the serial loop); the nodes
/// above the shards.
struct UpdateTimes {
  double partition_ms = 0, update_ms = 0, compose_ms = 0, color_ms = 0;
};

/// Applies `updates` (each key at most once) to `tree` as serial
/// `tree.updateNode(key, log_odds, false)` calls do, with the same resulting tree (values,
/// structure, pruning and node count) whatever their order and the thread count.
///
/// Why it is exact: an update's early abort (the key already clamped in its direction)
/// depends only on the key's value before the insertion; below a node, the final subtree
/// depends only on the updates to keys inside it; above, each node ends as the prune rule
/// or the max of its children makes it after the last update through it. So the key space
/// is cut into shards (subtrees at a fixed depth, ~1 m wide), the paths to the shards are
/// made serially as updateNode makes them, the shards are updated in parallel (each leaf on
/// its path as updateNodeRecurs goes down, then each inner node passed settled once, deepest
/// first; each thread on scratch trees that hold its node counts, so no counter is shared),
/// and the nodes above the shards are then settled bottom-up.
void applyUpdates(octomap::OcTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times = nullptr);
/// The same for a colour tree (ColorOcTree's pruning and node type) and a stamped one (each
/// updated leaf stamped with the tree's `stamp`), whose serial updateNode calls it matches
/// just as exactly.
void applyUpdates(octomap::ColorOcTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times = nullptr);
void applyUpdates(StampedTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times = nullptr);

/// Levels below a shard's root: shards 2^levels voxels wide (~1 m).
unsigned shardLevels(double resolution);

/// Moves the nodes of `parts` into the empty tree `out` (same resolution and clamping):
/// each part must hold only keys of its own shards (subtrees at depth
/// getTreeDepth() - shard_levels; no two parts share one), as trees updated with disjoint
/// slices of the same update sets are. The nodes above the shards are then settled as the
/// serial updates leave them, so `out` equals the tree that all the updates applied to one
/// tree give, node for node (sharded_update.cpp says why). The parts are left empty.
void composeShards(std::vector<octomap::OcTree*>& parts, unsigned shard_levels,
                   octomap::OcTree& out);

}  // namespace octofuse
