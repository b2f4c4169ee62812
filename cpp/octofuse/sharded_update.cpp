#include "octofuse/sharded_update.hpp"
#include "octofuse/parallel.hpp"
#include "octofuse/stopwatch.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <system_error>
#include <thread>
#include <unordered_map>

namespace octofuse {

namespace {

using octomap::OcTree;
using octomap::OcTreeKey;
using octomap::OcTreeNode;

// OctoMap's update recursion and node counter are protected members. Pointers to them,
// formed in the scope of a derived class, may be applied to any OcTree (the access check is
// on the name); nothing of the class below is ever instantiated.
struct Access : OcTree {
  static OcTreeNode* recurse(OcTree& t, OcTreeNode* node, bool just_created, const OcTreeKey& key,
                             unsigned depth, float log_odds) {
    return (t.*(&Access::updateNodeRecurs))(node, just_created, key, depth, log_odds, false);
  }
  static std::size_t& size(OcTree& t) { return t.*(&Access::tree_size); }
  static bool& sizeChanged(OcTree& t) { return t.*(&Access::size_changed); }
  static OcTreeNode*& rootOf(OcTree& t) { return t.*(&Access::root); }
};

// Below this many updates the serial loop is as fast.
constexpr std::size_t kMinParallelUpdates = 4096;

std::uint64_t shardCode(const OcTreeKey& key, unsigned levels) {
  return (static_cast<std::uint64_t>(key[0] >> levels) << 32) |
         (static_cast<std::uint64_t>(key[1] >> levels) << 16) |
         static_cast<std::uint64_t>(key[2] >> levels);
}

// The early abort of OccupancyOcTreeBase::updateNode: nothing changes when the key's node
// (the deepest existing one) is already clamped in the update's direction.
bool aborts(const OcTree& tree, const KeyUpdate& u) {
  const OcTreeNode* leaf = tree.search(u.key);
  return leaf && ((u.log_odds >= 0 && leaf->getLogOdds() >= tree.getClampingThresMaxLog()) ||
                  (u.log_odds <= 0 && leaf->getLogOdds() <= tree.getClampingThresMinLog()));
}

struct Shard {
  OcTreeNode* root = nullptr;
  bool just_created = false;
  std::size_t begin = 0, end = 0;  // its updates in the bucketed array
};

// fewer threads than asked when the system refuses some: the ones started and this one share
// the work; an exception in a worker (out of memory) reaches the caller after every join
template <typename Work>
void runOnThreads(int threads, Work work) {
  runParallel(static_cast<std::size_t>(std::max(threads, 1)),
              [&](std::size_t t) { work(static_cast<int>(t)); });
}

}  // namespace

unsigned shardLevels(double resolution) {
  // shards about 1 m wide: 2^levels voxels; at least 2 levels, and below the root's children
  const double voxels = 1.0 / resolution;
  const int levels = static_cast<int>(std::lround(std::log2(std::max(voxels, 1.0))));
  return static_cast<unsigned>(std::clamp(levels, 2, 14));
}

void applyUpdates(OcTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times) {
  UpdateTimes unused;
  UpdateTimes& time = times ? *times : unused;
  Stopwatch clock;
  if (threads <= 1 || updates.size() < kMinParallelUpdates) {
    for (const KeyUpdate& u : updates) tree.updateNode(u.key, u.log_odds, false);
    time.update_ms += clock.lap();
    return;
  }
  const unsigned depth_max = tree.getTreeDepth();
  const unsigned levels = shardLevels(tree.getResolution());
  const unsigned shard_depth = depth_max - levels;
  const std::size_t n = updates.size();

  // 1. which updates change anything (read-only, in parallel), and their shards
  std::vector<std::uint8_t> alive(n);
  std::vector<std::uint64_t> codes(n);
  {
    std::atomic<std::size_t> next{0};
    constexpr std::size_t block = 4096;
    runOnThreads(threads, [&](int) {
      for (std::size_t b = next.fetch_add(block); b < n; b = next.fetch_add(block))
        for (std::size_t i = b; i < std::min(n, b + block); ++i) {
          alive[i] = !aborts(tree, updates[i]);
          codes[i] = shardCode(updates[i].key, levels);
        }
    });
  }
  std::unordered_map<std::uint64_t, std::size_t> index;
  std::vector<Shard> shards;
  std::vector<std::size_t> shard_of(n);
  std::uint64_t last_code = ~std::uint64_t{0};  // no shard's: codes use 48 bits
  std::size_t last_shard = 0;  // neighbouring updates mostly share a shard: one map lookup
  for (std::size_t i = 0; i < n; ++i) {
    if (!alive[i]) continue;
    if (codes[i] != last_code) {
      auto [it, inserted] = index.try_emplace(codes[i], shards.size());
      if (inserted) shards.emplace_back();
      last_code = codes[i];
      last_shard = it->second;
    }
    shard_of[i] = last_shard;
    ++shards[last_shard].end;  // a count for now
  }
  if (shards.empty()) {
    time.partition_ms += clock.lap();
    return;
  }
  std::size_t offset = 0;
  for (Shard& s : shards) {
    s.begin = offset;
    offset += s.end;
    s.end = s.begin;
  }
  std::vector<KeyUpdate> bucketed(offset);
  std::vector<OcTreeKey> first_key(shards.size());
  for (std::size_t i = 0; i < n; ++i) {
    if (!alive[i]) continue;
    Shard& s = shards[shard_of[i]];
    if (s.end == s.begin) first_key[shard_of[i]] = updates[i].key;
    bucketed[s.end++] = updates[i];
  }

  time.partition_ms += clock.lap();

  // 2. the paths from the root to every shard, made as updateNodeRecurs makes them
  std::vector<std::vector<OcTreeNode*>> above(shard_depth);
  OcTreeNode*& root = Access::rootOf(tree);
  bool root_created = false;
  if (root == nullptr) {
    root = new OcTreeNode();
    ++Access::size(tree);
    root_created = true;
  }
  for (std::size_t s = 0; s < shards.size(); ++s) {
    const OcTreeKey& key = first_key[s];
    OcTreeNode* node = root;
    bool created = root_created && s == 0;
    for (unsigned depth = 0; depth < shard_depth; ++depth) {
      above[depth].push_back(node);
      const unsigned pos = octomap::computeChildIdx(key, depth_max - 1 - depth);
      bool created_child = false;
      if (!tree.nodeChildExists(node, pos)) {
        if (!tree.nodeHasChildren(node) && !created) {
          tree.expandNode(node);  // a pruned node
        } else {
          tree.createNodeChild(node, pos);
          created_child = true;
        }
      }
      node = tree.getNodeChild(node, pos);
      created = created_child;
    }
    shards[s].root = node;
    shards[s].just_created = created;
  }

  // 3. the shards, in parallel, largest first; each thread counts its node changes on its
  // own scratch tree (same clamping), so OctoMap's counter is never shared
  std::vector<std::size_t> order(shards.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return shards[a].end - shards[a].begin > shards[b].end - shards[b].begin;
  });
  const int workers = static_cast<int>(std::min<std::size_t>(threads, shards.size()));
  std::vector<std::unique_ptr<OcTree>> scratch;
  for (int t = 0; t < workers; ++t) {
    scratch.push_back(std::make_unique<OcTree>(tree.getResolution()));
    scratch.back()->setClampingThresMin(tree.getClampingThresMin());
    scratch.back()->setClampingThresMax(tree.getClampingThresMax());
  }
  {
    std::atomic<std::size_t> next{0};
    runOnThreads(workers, [&](int t) {
      OcTree& own = *scratch[t];
      for (std::size_t i = next++; i < order.size(); i = next++) {
        const Shard& s = shards[order[i]];
        bool just_created = s.just_created;
        for (std::size_t u = s.begin; u < s.end; ++u) {
          Access::recurse(own, s.root, just_created, bucketed[u].key, shard_depth,
                          bucketed[u].log_odds);
          just_created = false;
        }
      }
    });
  }
  std::size_t delta = 0;  // modulo 2^64: scratch counts go below zero when nodes are pruned
  for (auto& s : scratch) delta += Access::size(*s);
  Access::size(tree) += delta;
  Access::sizeChanged(tree) = true;
  time.update_ms += clock.lap();

  // 4. the nodes above the shards, deepest first, as the recursion leaves them
  for (unsigned depth = shard_depth; depth-- > 0;) {
    std::vector<OcTreeNode*>& nodes = above[depth];
    std::sort(nodes.begin(), nodes.end());
    nodes.erase(std::unique(nodes.begin(), nodes.end()), nodes.end());
    for (OcTreeNode* node : nodes)
      if (!tree.pruneNode(node)) node->updateOccupancyChildren();
  }
  time.compose_ms += clock.lap();
}

}  // namespace octofuse
