#include "octofuse/tree/sharded_update.hpp"
#include "octofuse/util/large_array.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/stopwatch.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <system_error>
#include <thread>
#include <type_traits>
#include <unordered_set>

namespace octofuse {

namespace {

using octomap::OcTree;
using octomap::OcTreeKey;
using octomap::OcTreeNode;

// OctoMap's node counter and root are protected members. Pointers to them,
// formed in the scope of a derived class, may be applied to any tree of that type (the access
// check is on the name); nothing of the classes below is ever instantiated.
template <class Tree>
struct AccessOf : Tree {
  using Node = typename Tree::NodeType;
  static std::size_t& size(Tree& t) { return t.*(&AccessOf::tree_size); }
  static bool& sizeChanged(Tree& t) { return t.*(&AccessOf::size_changed); }
  static Node*& rootOf(Tree& t) { return t.*(&AccessOf::root); }
};
using Access = AccessOf<OcTree>;

// A scratch tree for one thread of a shard update: the tree's type and clamping (and, for a
// stamped tree, the stamp its updates write).
template <class Tree>
std::unique_ptr<Tree> scratchOf(const Tree& tree) {
  auto own = std::make_unique<Tree>(tree.getResolution());
  own->setClampingThresMin(tree.getClampingThresMin());
  own->setClampingThresMax(tree.getClampingThresMax());
  if constexpr (std::is_same_v<Tree, StampedTree>) own->stamp = tree.stamp;
  return own;
}

// The same for a node's child array (protected; OcTreeBaseImpl, a friend, manages it).
struct NodeAccess : OcTreeNode {
  static octomap::AbstractOcTreeNode**& childrenOf(OcTreeNode& n) {
    return n.*(&NodeAccess::children);
  }
};

// Below this many updates the serial loop is as fast (above, the shards are faster even on one
// thread: each update starts at its shard, and the shards' nodes stay in cache).
constexpr std::size_t kMinParallelUpdates = 4096;

std::uint64_t shardCode(const OcTreeKey& key, unsigned levels) {
  return (static_cast<std::uint64_t>(key[0] >> levels) << 32) |
         (static_cast<std::uint64_t>(key[1] >> levels) << 16) |
         static_cast<std::uint64_t>(key[2] >> levels);
}

// The early abort of OccupancyOcTreeBase::updateNode: nothing changes when the key's node
// (the deepest existing one, `leaf`, as search() finds it) is already clamped in the
// update's direction.
template <class Tree, class Node>
bool aborts(const Tree& tree, const Node* leaf, float log_odds) {
  return leaf && ((log_odds >= 0 && leaf->getLogOdds() >= tree.getClampingThresMaxLog()) ||
                  (log_odds <= 0 && leaf->getLogOdds() <= tree.getClampingThresMinLog()));
}

// One step of updateNodeRecurs down a key's path: node's child `pos`, a missing one created,
// or, when node is a pruned leaf (no children, and not made by this path: `created`), node
// expanded first. `created` becomes whether the child was made here. The node counts go to
// `counter` (the tree, or a thread's scratch tree of its type).
template <class Tree>
typename Tree::NodeType* stepDown(Tree& counter, typename Tree::NodeType* node, unsigned pos,
                                  bool& created) {
  bool made = false;
  if (!counter.nodeChildExists(node, pos)) {
    if (!counter.nodeHasChildren(node) && !created) {
      counter.expandNode(node);  // a pruned node
    } else {
      counter.createNodeChild(node, pos);
      made = true;
    }
  }
  created = made;
  return counter.getNodeChild(node, pos);
}

template <class Node>
struct Shard {
  Node* root = nullptr;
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

std::vector<KeyUpdate> freeUpdates(const std::vector<FlatKeySet>& sets, const FlatKeySet& occupied,
                                   float log_odds, int threads) {
  // chunks of the sets' slot arrays; a key of set t is kept unless occupied or in a set
  // before t (read-only lookups, so chunks run in parallel)
  constexpr std::size_t kChunk = std::size_t{1} << 16;
  struct Chunk {
    std::size_t set, begin, end;
  };
  std::vector<Chunk> chunks;
  for (std::size_t t = 0; t < sets.size(); ++t)
    for (std::size_t b = 0; b < sets[t].slots().size(); b += kChunk)
      chunks.push_back(Chunk{t, b, std::min(sets[t].slots().size(), b + kChunk)});
  std::vector<std::vector<KeyUpdate>> parts(chunks.size());
  std::atomic<std::size_t> next{0};
  const std::size_t workers = std::max<std::size_t>(
      1, std::min<std::size_t>(static_cast<std::size_t>(std::max(threads, 1)), chunks.size()));
  runParallel(workers, [&](std::size_t) {
    for (std::size_t c = next++; c < chunks.size(); c = next++) {
      const Chunk& chunk = chunks[c];
      const auto& slots = sets[chunk.set].slots();
      std::vector<KeyUpdate>& out = parts[c];
      for (std::size_t i = chunk.begin; i < chunk.end; ++i) {
        const std::uint64_t packed = slots[i].packed;
        if (packed == FlatKeySet::Table::kEmpty || occupied.containsPacked(packed)) continue;
        bool earlier = false;
        for (std::size_t s = 0; s < chunk.set && !earlier; ++s)
          earlier = sets[s].containsPacked(packed);
        if (!earlier) out.push_back(KeyUpdate{unpackKey(packed), log_odds});
      }
    }
  });
  std::size_t total = 0;
  for (const auto& part : parts) total += part.size();
  std::vector<KeyUpdate> updates;
  updates.reserve(total + occupied.size());
  for (const auto& part : parts) updates.insert(updates.end(), part.begin(), part.end());
  return updates;
}

unsigned shardLevels(double resolution) {
  // shards about 1 m wide: 2^levels voxels; at least 2 levels, and below the root's children
  const double voxels = 1.0 / resolution;
  const int levels = static_cast<int>(std::lround(std::log2(std::max(voxels, 1.0))));
  return static_cast<unsigned>(std::clamp(levels, 2, 14));
}

namespace {

template <class Tree>
void applyUpdatesTo(Tree& tree, std::vector<KeyUpdate>& updates, int threads,
                    UpdateTimes* times) {
  using Node = typename Tree::NodeType;
  using TreeAccess = AccessOf<Tree>;
  UpdateTimes unused;
  UpdateTimes& time = times ? *times : unused;
  Stopwatch clock;
  if (updates.size() < kMinParallelUpdates) {
    for (const KeyUpdate& u : updates) tree.updateNode(u.key, u.log_odds, false);
    time.update_ms += clock.lap();
    return;
  }
  const unsigned depth_max = tree.getTreeDepth();
  const unsigned levels = shardLevels(tree.getResolution());
  const unsigned shard_depth = depth_max - levels;
  const std::size_t n = updates.size();

  // 1. every update into its shard's bucket: the shards' codes and their range (in
  // parallel), then, where the shard cells of that range are few, a counting sort over them
  // (each block of updates counted, then placed, in parallel), else a table of the codes
  std::vector<Shard<Node>> shards;
  LargeArray<KeyUpdate> bucketed(n);
  // blocks of at least 16384 updates, and a few per thread (each holds a counter per cell)
  const std::size_t block =
      std::max<std::size_t>(16384, (n + 4 * threads - 1) / (4 * std::max(threads, 1)));
  const std::size_t blocks = (n + block - 1) / block;
  std::vector<std::array<unsigned, 6>> ranges(blocks);  // per block: lo and hi shard cell
  forBlocks(n, threads, block, [&](std::size_t from, std::size_t to) {
    std::array<unsigned, 6> r = {~0u, ~0u, ~0u, 0u, 0u, 0u};
    for (std::size_t i = from; i < to; ++i)
      for (int a = 0; a < 3; ++a) {
        const unsigned c = updates[i].key[a] >> levels;
        r[a] = std::min(r[a], c);
        r[3 + a] = std::max(r[3 + a], c);
      }
    ranges[from / block] = r;
  });
  std::array<unsigned, 6> range = ranges[0];
  for (const auto& r : ranges)
    for (int a = 0; a < 3; ++a) {
      range[a] = std::min(range[a], r[a]);
      range[3 + a] = std::max(range[3 + a], r[3 + a]);
    }
  const std::size_t cells_x = range[3] - range[0] + 1, cells_y = range[4] - range[1] + 1,
                    cells_z = range[5] - range[2] + 1;
  const double cells = static_cast<double>(cells_x) * cells_y * cells_z;
  // (at most a cell per 4 updates, 2^23 counters in all, 32-bit places)
  if (cells <= static_cast<double>(n) / 4 + 1 && cells * blocks <= double(1 << 23) &&
      n < (std::size_t{1} << 32)) {
    const std::size_t n_cells = static_cast<std::size_t>(cells);
    auto cellOf = [&](const OcTreeKey& key) {
      return ((static_cast<std::size_t>(key[0] >> levels) - range[0]) * cells_y +
              (static_cast<std::size_t>(key[1] >> levels) - range[1])) * cells_z +
             (static_cast<std::size_t>(key[2] >> levels) - range[2]);
    };
    std::vector<std::uint32_t> counts(blocks * n_cells, 0);  // block-major
    forBlocks(n, threads, block, [&](std::size_t from, std::size_t to) {
      std::uint32_t* count = counts.data() + from / block * n_cells;
      for (std::size_t i = from; i < to; ++i) ++count[cellOf(updates[i].key)];
    });
    // each cell's place, and in it each block's: cells in order, blocks in order
    std::vector<std::size_t> cell_begin(n_cells + 1, 0);
    std::size_t offset = 0;
    for (std::size_t c = 0; c < n_cells; ++c) {
      cell_begin[c] = offset;
      for (std::size_t b = 0; b < blocks; ++b) {
        const std::size_t k = counts[b * n_cells + c];
        counts[b * n_cells + c] = static_cast<std::uint32_t>(offset);
        offset += k;
      }
    }
    cell_begin[n_cells] = offset;
    forBlocks(n, threads, block, [&](std::size_t from, std::size_t to) {
      std::uint32_t* place = counts.data() + from / block * n_cells;
      for (std::size_t i = from; i < to; ++i) bucketed[place[cellOf(updates[i].key)]++] = updates[i];
    });
    for (std::size_t c = 0; c < n_cells; ++c)
      if (cell_begin[c + 1] > cell_begin[c]) {
        shards.emplace_back();
        shards.back().begin = cell_begin[c];
        shards.back().end = cell_begin[c + 1];
      }
  } else {
    std::vector<std::uint64_t> codes(n);
    forBlocks(n, threads, block, [&](std::size_t from, std::size_t to) {
      for (std::size_t i = from; i < to; ++i) codes[i] = shardCode(updates[i].key, levels);
    });
    struct ShardId {
      std::size_t id;
    };
    FlatTable<ShardId> index;
    std::vector<std::size_t> shard_of(n);
    std::uint64_t last_code = ~std::uint64_t{0};  // no shard's: codes use 48 bits
    std::size_t last_shard = 0;  // neighbouring updates often share a shard: no lookup
    for (std::size_t i = 0; i < n; ++i) {
      if (codes[i] != last_code) {
        auto [shard, inserted] = index.emplace(codes[i]);
        if (inserted) {
          shard->id = shards.size();
          shards.emplace_back();
        }
        last_code = codes[i];
        last_shard = shard->id;
      }
      shard_of[i] = last_shard;
      ++shards[last_shard].end;  // a count for now
    }
    std::size_t offset = 0;
    for (Shard<Node>& s : shards) {
      s.begin = offset;
      offset += s.end;
      s.end = s.begin;
    }
    for (std::size_t i = 0; i < n; ++i) bucketed[shards[shard_of[i]].end++] = updates[i];
  }

  // 2. which updates change anything: updateNode's early abort, from the node search()
  // finds for the key, before any update (read-only; shards in parallel, each searched
  // from its own node down). The others leave their buckets.
  {
    const Node* root = tree.getRoot();
    std::atomic<std::size_t> next{0};
    runOnThreads(threads, [&](int) {
      for (std::size_t i = next++; i < shards.size(); i = next++) {
        Shard<Node>& s = shards[i];
        if (root == nullptr) continue;  // nothing aborts
        // search()'s descent: the deepest node on the key's path, or none when the path
        // ends at an inner node
        auto descend = [&](const Node* node, const OcTreeKey& key, unsigned from,
                           unsigned to) -> const Node* {
          for (unsigned depth = from; depth < to; ++depth) {
            const unsigned pos = octomap::computeChildIdx(key, depth_max - 1 - depth);
            if (!tree.nodeChildExists(node, pos)) return tree.nodeHasChildren(node) ? nullptr : node;
            node = tree.getNodeChild(node, pos);
          }
          return node;
        };
        // the shard's node, or a leaf above it (whose descent below stops at once), shared
        // by the shard's keys
        const Node* base = descend(root, bucketed[s.begin].key, 0, shard_depth);
        if (base == nullptr) continue;  // every key's path ends at an inner node: none aborts
        std::size_t kept = s.begin;
        for (std::size_t u = s.begin; u < s.end; ++u) {
          const KeyUpdate& update = bucketed[u];
          if (!aborts(tree, descend(base, update.key, shard_depth, depth_max), update.log_odds))
            bucketed[kept++] = update;
        }
        s.end = kept;
      }
    });
  }
  shards.erase(std::remove_if(shards.begin(), shards.end(),
                              [](const Shard<Node>& s) { return s.end == s.begin; }),
               shards.end());
  if (shards.empty()) {
    time.partition_ms += clock.lap();
    return;
  }
  std::vector<OcTreeKey> first_key(shards.size());
  for (std::size_t i = 0; i < shards.size(); ++i) first_key[i] = bucketed[shards[i].begin].key;
  time.partition_ms += clock.lap();

  // 2. the paths from the root to every shard, made as updateNodeRecurs makes them
  std::vector<std::vector<Node*>> above(shard_depth);
  Node*& root = TreeAccess::rootOf(tree);
  bool root_created = false;
  if (root == nullptr) {
    root = new Node();
    ++TreeAccess::size(tree);
    root_created = true;
  }
  for (std::size_t s = 0; s < shards.size(); ++s) {
    const OcTreeKey& key = first_key[s];
    Node* node = root;
    bool created = root_created && s == 0;
    for (unsigned depth = 0; depth < shard_depth; ++depth) {
      above[depth].push_back(node);
      node = stepDown(tree, node, octomap::computeChildIdx(key, depth_max - 1 - depth), created);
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
  std::vector<std::unique_ptr<Tree>> scratch;
  for (int t = 0; t < workers; ++t) scratch.push_back(scratchOf(tree));
  {
    std::atomic<std::size_t> next{0};
    runOnThreads(workers, [&](int t) {
      Tree& own = *scratch[t];
      // A shard's updates as updateNodeRecurs makes them, with each inner node settled once,
      // after the last update through it, instead of after every update: the leaves are
      // updated on their paths (a missing child created, a pruned node expanded, as the
      // recursion does on its way down), then the inner nodes the paths passed are settled
      // deepest first (pruned if their children are equal leaves, else given their maximum).
      // The tree is the same: each node ends as the last update through it leaves it, and an
      // update's path depends on no earlier settling (a node pruned on the way and expanded
      // by a later update gets back the children it had).
      std::vector<std::vector<Node*>> passed(levels);
      for (std::size_t i = next++; i < order.size(); i = next++) {
        const Shard<Node>& s = shards[order[i]];
        for (auto& level : passed) level.clear();
        bool just_created = s.just_created;
        for (std::size_t u = s.begin; u < s.end; ++u) {
          const KeyUpdate& update = bucketed[u];
          Node* node = s.root;
          bool created = just_created;
          for (unsigned level = 0; level < levels; ++level) {
            std::vector<Node*>& at = passed[level];
            if (at.empty() || at.back() != node) at.push_back(node);
            node = stepDown(
                own, node,
                octomap::computeChildIdx(update.key, depth_max - 1 - (shard_depth + level)),
                created);
          }
          own.updateNodeLogOdds(node, update.log_odds);  // (a stamped tree stamps it)
          just_created = false;
        }
        for (unsigned level = levels; level-- > 0;)
          for (Node* node : passed[level]) {
            if (!own.nodeHasChildren(node)) continue;  // pruned already (a second entry)
            if (!own.pruneNode(node)) node->updateOccupancyChildren();
          }
      }
    });
  }
  std::size_t delta = 0;  // modulo 2^64: scratch counts go below zero when nodes are pruned
  for (auto& s : scratch) delta += TreeAccess::size(*s);
  TreeAccess::size(tree) += delta;
  TreeAccess::sizeChanged(tree) = true;
  time.update_ms += clock.lap();

  // 4. the nodes above the shards, deepest first, as the recursion leaves them
  for (unsigned depth = shard_depth; depth-- > 0;) {
    std::vector<Node*>& nodes = above[depth];
    std::sort(nodes.begin(), nodes.end());
    nodes.erase(std::unique(nodes.begin(), nodes.end()), nodes.end());
    for (Node* node : nodes)
      if (!tree.pruneNode(node)) node->updateOccupancyChildren();
  }
  time.compose_ms += clock.lap();
}

}  // namespace

void applyUpdates(OcTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times) {
  applyUpdatesTo(tree, updates, threads, times);
}
void applyUpdates(octomap::ColorOcTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times) {
  applyUpdatesTo(tree, updates, threads, times);
}
void applyUpdates(StampedTree& tree, std::vector<KeyUpdate>& updates, int threads,
                  UpdateTimes* times) {
  applyUpdatesTo(tree, updates, threads, times);
}

// Why composing is exact: a part's tree holds only the keys of its own shards, so below the
// shard depth its subtrees are the serial tree's (each subtree's state depends only on the
// updates to keys inside it, in order). A node of a part that is a leaf at or above the
// shard depth covers only that part's shards (a node is pruned only when all eight children
// exist, and a child exists only where an update of the part passed or a pruned node was
// expanded), so it moves as a whole. Above the shards each node of the serial tree ends as
// the last update through it left it: pruned when its children are equal leaves, else the
// maximum of its children — the settling below.
void composeShards(std::vector<OcTree*>& parts, unsigned shard_levels, OcTree& out) {
  const unsigned depth_max = out.getTreeDepth();
  const unsigned shard_depth = depth_max - std::min(shard_levels, depth_max);
  if (out.getRoot() != nullptr) throw std::logic_error("the tree to compose into is not empty");
  for (OcTree* part : parts)
    if (part->getResolution() != out.getResolution() ||
        part->getTreeDepth() != out.getTreeDepth())
      throw std::logic_error("the maps have different resolutions");

  // 1. what moves (read-only): each part's nodes at the shard depth, or leaves above it
  struct Graft {
    OcTree* owner;
    OcTreeNode* node;
    OcTreeNode* parent;  // in the part; nullptr for its root
    unsigned pos, depth;
    OcTreeKey key;
  };
  std::vector<Graft> grafts;
  auto collect = [&](auto&& self, OcTree& part, OcTreeNode* node, OcTreeNode* parent,
                     unsigned pos, unsigned depth, OcTreeKey key) -> void {
    if (depth == shard_depth || !part.nodeHasChildren(node)) {
      grafts.push_back(Graft{&part, node, parent, pos, depth, key});
      return;
    }
    const unsigned bit = depth_max - 1 - depth;
    for (unsigned child = 0; child < 8; ++child) {
      if (!part.nodeChildExists(node, child)) continue;
      OcTreeKey child_key = key;
      for (unsigned a = 0; a < 3; ++a)
        if (child & (1u << a)) child_key[a] |= static_cast<octomap::key_type>(1u << bit);
      self(self, part, part.getNodeChild(node, child), node, child, depth + 1, child_key);
    }
  };
  for (OcTree* part : parts)
    if (part->getRoot() != nullptr)
      collect(collect, *part, Access::rootOf(*part), nullptr, 0, 0, OcTreeKey(0, 0, 0));
  // no two grafts may overlap: none at or below another
  {
    auto code = [&](const OcTreeKey& key, unsigned depth) {
      const unsigned shift = depth_max - depth;
      auto part = [&](unsigned a) {
        return shift >= 16 ? 0ull : static_cast<std::uint64_t>(key[a] >> shift);
      };
      return (static_cast<std::uint64_t>(depth) << 48) | (part(0) << 32) | (part(1) << 16) |
             part(2);
    };
    std::unordered_set<std::uint64_t> points, ancestors;
    for (const Graft& g : grafts) {
      if (ancestors.count(code(g.key, g.depth)))
        throw std::logic_error("two maps hold nodes of the same shard");
      for (unsigned d = 0; d <= g.depth; ++d)
        if (points.count(code(g.key, d)))
          throw std::logic_error("two maps hold nodes of the same shard");
      points.insert(code(g.key, g.depth));
      for (unsigned d = 0; d < g.depth; ++d) ancestors.insert(code(g.key, d));
    }
  }

  // 2. the moves: detach from the part, attach at the same place in `out`
  std::vector<std::vector<OcTreeNode*>> above(shard_depth + 1);
  OcTreeNode*& root = Access::rootOf(out);
  for (const Graft& g : grafts) {
    if (g.parent != nullptr)
      NodeAccess::childrenOf(*g.parent)[g.pos] = nullptr;
    else
      Access::rootOf(*g.owner) = nullptr;  // its root moves as a whole
    if (g.depth == 0) {
      root = g.node;
      continue;
    }
    if (root == nullptr) root = new OcTreeNode();
    OcTreeNode* at = root;
    for (unsigned d = 0; d + 1 < g.depth; ++d) {
      above[d].push_back(at);
      const unsigned pos = octomap::computeChildIdx(g.key, depth_max - 1 - d);
      if (!out.nodeChildExists(at, pos)) out.createNodeChild(at, pos);
      at = out.getNodeChild(at, pos);
    }
    above[g.depth - 1].push_back(at);
    auto& children = NodeAccess::childrenOf(*at);
    if (children == nullptr) {
      children = new octomap::AbstractOcTreeNode*[8];
      for (unsigned i = 0; i < 8; ++i) children[i] = nullptr;
    }
    children[octomap::computeChildIdx(g.key, depth_max - g.depth)] = g.node;
  }
  for (OcTree* part : parts) part->clear();

  // 3. the nodes above the shards, deepest first
  for (unsigned depth = shard_depth + 1; depth-- > 0;) {
    std::vector<OcTreeNode*>& nodes = above[depth];
    std::sort(nodes.begin(), nodes.end());
    nodes.erase(std::unique(nodes.begin(), nodes.end()), nodes.end());
    for (OcTreeNode* node : nodes)
      if (!out.pruneNode(node)) node->updateOccupancyChildren();
  }
  Access::size(out) = out.calcNumNodes();
  Access::sizeChanged(out) = true;
}

}  // namespace octofuse
