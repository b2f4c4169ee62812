// Maps combined: merge (log-odds added and clamped, or the larger) and compare
// (OctoMap's compare_octrees KLD, agreement of states).
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/parity_detail.hpp"
#include "octofuse/ops/pruned_ops.hpp"

#include <cmath>
#include <cstdint>
#include <iomanip>
#include <sstream>
#include <mutex>
#include <type_traits>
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

// merge() on pruned leaves, into one of this map's trees (plain, colour or stamped): the tree
// OctoMap's per-voxel calls give (ADD: updateNode(key, value, false), with its early abort at
// the clamping bounds; MAX: setNodeValue where the voxel is unknown or lower), without
// visiting a leaf's voxels. A source leaf over unknown space becomes one node; a pruned leaf
// here is expanded (OctoMap's expandNode) only down to where the source's detail ends, and
// only when a voxel below changes; every node on an update's path is settled as OctoMap
// settles it (pruned if its children are equal leaves, else given their maximum).
template <class Tree, class Source>
class PrunedMerge {
 public:
  using Node = typename Tree::NodeType;
  using SourceNode = typename Source::NodeType;

  PrunedMerge(Tree& dst, const Source& src, MergeMode mode)
      : dst_(dst), src_(src), add_(mode == MergeMode::kAdd),
        min_(dst.getClampingThresMinLog()), max_(dst.getClampingThresMaxLog()) {}

  /// Merges; returns the finest voxels unknown here before.
  std::uint64_t run() {
    const SourceNode* s = src_.getRoot();
    if (!s) return 0;
    if (Node* root = dst_.getRoot())
      into(root, s, leaf(s), 0);
    else
      fill(detail::TreeAccess<Tree>::makeRoot(dst_), s, leaf(s), 0);
    return added_;
  }

 private:
  bool leaf(const SourceNode* s) const { return !src_.nodeHasChildren(s); }

  // Does a voxel of value u change under a source voxel of value v (updateNode's early
  // abort, or max's comparison)?
  bool changes(float u, float v) const {
    if (add_) return !((v >= 0 && u >= max_) || (v <= 0 && u <= min_));
    return v > u;
  }
  void write(Node* node, float v) const {
    if (add_)
      dst_.updateNodeLogOdds(node, v);  // a new node holds 0: 0 + v, clamped
    else
      node->setLogOdds(std::min(std::max(v, min_), max_));  // setNodeValue's clamp
  }
  bool anyChanges(const SourceNode* s, float u) const {
    if (leaf(s)) return changes(u, s->getLogOdds());
    for (unsigned i = 0; i < 8; ++i)
      if (src_.nodeChildExists(s, i) && anyChanges(src_.getNodeChild(s, i), u)) return true;
    return false;
  }
  // The source node s (with s_leaf: the leaf, or the part of it, holding this place) into
  // this tree's node d of depth `depth` at the same place. True if a voxel below changed.
  bool into(Node* d, const SourceNode* s, bool s_leaf, unsigned depth) {
    if (!dst_.nodeHasChildren(d)) {
      const float u = d->getLogOdds();
      if (s_leaf) {
        if (!changes(u, s->getLogOdds())) return false;
        write(d, s->getLogOdds());
        return true;
      }
      if (!anyChanges(s, u)) return false;
      dst_.expandNode(d);
    }
    bool touched = false;
    for (unsigned i = 0; i < 8; ++i) {
      const SourceNode* child = s;
      bool child_leaf = true;
      if (!s_leaf) {
        if (!src_.nodeChildExists(s, i)) continue;
        child = src_.getNodeChild(s, i);
        child_leaf = leaf(child);
      }
      if (dst_.nodeChildExists(d, i)) {
        touched |= into(dst_.getNodeChild(d, i), child, child_leaf, depth + 1);
      } else {
        fill(dst_.createNodeChild(d, i), child, child_leaf, depth + 1);
        touched = true;
      }
    }
    if (touched) detail::settle(dst_, d);
    return touched;
  }
  // The source node s into the new node d of depth `depth` (unknown space here).
  void fill(Node* d, const SourceNode* s, bool s_leaf, unsigned depth) {
    if (s_leaf) {
      write(d, s->getLogOdds());
      added_ += detail::voxelsAt(depth);
      return;
    }
    for (unsigned i = 0; i < 8; ++i)
      if (src_.nodeChildExists(s, i)) {
        const SourceNode* child = src_.getNodeChild(s, i);
        fill(dst_.createNodeChild(d, i), child, leaf(child), depth + 1);
      }
    detail::settle(dst_, d);
  }

  Tree& dst_;
  const Source& src_;
  bool add_;
  float min_, max_;
  std::uint64_t added_ = 0;
};

// compare() on pruned leaves: both trees walked together, a pair of leaves (or of parts of
// leaves) weighted by the finest voxels they share. The trees may be of different kinds.
template <class A, class B>
class PrunedCompare {
 public:
  PrunedCompare(const A& a, const B& b, CompareStats& s) : a_(a), b_(b), s_(s) {}

  void run() { visit(side(a_, a_.getRoot()), side(b_, b_.getRoot()), 0); }

 private:
  struct Side {
    const octomap::OcTreeNode* node;  ///< nullptr: unknown
    bool leaf;                        ///< node is the leaf holding this place
  };
  // (a Side's node is of its tree's node type)
  template <class T>
  static const typename T::NodeType* of(const octomap::OcTreeNode* n) {
    return static_cast<const typename T::NodeType*>(n);
  }
  template <class T>
  static Side side(const T& t, const typename T::NodeType* n) {
    return {n, n && !t.nodeHasChildren(n)};
  }
  template <class T>
  static Side child(const T& t, Side x, unsigned i) {
    if (!x.node || x.leaf) return x;
    const auto* n = of<T>(x.node);
    return side(t, t.nodeChildExists(n, i) ? t.getNodeChild(n, i) : nullptr);
  }
  template <class T>
  static std::uint64_t voxels(const T& t, Side x, unsigned depth) {
    if (x.leaf) return detail::voxelsAt(depth);
    std::uint64_t n = 0;
    for (unsigned i = 0; i < 8; ++i)
      if (t.nodeChildExists(of<T>(x.node), i)) n += voxels(t, child(t, x, i), depth + 1);
    return n;
  }
  void visit(Side x, Side y, unsigned depth) {
    if (!x.node && !y.node) return;
    if (!y.node) {
      s_.only_first += voxels(a_, x, depth);
      return;
    }
    if (!x.node) {
      s_.only_second += voxels(b_, y, depth);
      return;
    }
    if (x.leaf && y.leaf) {
      const std::uint64_t n = detail::voxelsAt(depth);
      s_.both += n;
      const bool occ_a = a_.isNodeOccupied(x.node), occ_b = b_.isNodeOccupied(y.node);
      if (occ_a == occ_b) s_.agree += n;
      else if (occ_a) s_.occupied_free += n;
      else s_.free_occupied += n;
      s_.kld += static_cast<double>(n) * kld(x.node->getOccupancy(), y.node->getOccupancy());
      s_.max_abs_log_odds =
          std::max(s_.max_abs_log_odds,
                   static_cast<double>(std::abs(x.node->getLogOdds() - y.node->getLogOdds())));
      return;
    }
    for (unsigned i = 0; i < 8; ++i) visit(child(a_, x, i), child(b_, y, i), depth + 1);
  }

  const A& a_;
  const B& b_;
  CompareStats& s_;
};

std::string count(double n) {
  std::ostringstream s;
  s << std::setprecision(3) << n;
  return s.str();
}

}  // namespace

MergeStats OccupancyMap::merge(const OccupancyMap& other, MergeMode mode, double max_voxels) {
  if (&other == this) {  // the source must not change under the walk: merge a copy
    std::unique_lock lock(mutex_);
    const std::unique_ptr<octomap::OcTree> copy = valueCopy();
    return mergeLocked(*copy, mode, max_voxels);
  }
  // both locks at once, in a fixed order: two merges in opposite directions cannot deadlock
  std::unique_lock lock(mutex_, std::defer_lock);
  std::shared_lock other_lock(other.mutex_, std::defer_lock);
  if (this < &other) {
    lock.lock();
    other_lock.lock();
  } else {
    other_lock.lock();
    lock.lock();
  }
  return other.withTree([&](const auto& src) { return mergeLocked(src, mode, max_voxels); });
}

template <typename SourceTree>
MergeStats OccupancyMap::mergeLocked(const SourceTree& src, MergeMode mode, double max_voxels) {
  checkSameResolution(resolution(), src.getResolution());
  const auto* root = src.getRoot();
  const double voxels =
      root ? detail::leafVoxels(src, root, detail::rootCube(), detail::kAllKeys) : 0.0;
  MergeStats stats;
  stats.voxels = static_cast<std::size_t>(voxels);
  if (stamped_) stamped_->stamp = currentStamp();
  if (!track_changes_ && !track_updates_) {
    withTree([&](auto& tree) {
      using Tree = std::remove_reference_t<decltype(tree)>;
      stats.added = static_cast<std::size_t>(PrunedMerge<Tree, SourceTree>(tree, src, mode).run());
    });
    return stats;
  }
  // Recording changes or updates: every finest voxel is recorded, so OctoMap's per-voxel
  // calls, after counting them.
  if (!(voxels <= max_voxels))
    throw InvalidArgument("the other map holds " + count(voxels) + " finest voxels, more than "
                          "the limit of " + count(max_voxels) + " (max_voxels) for a map "
                          "recording its changes or updates (each voxel is recorded): turn "
                          "the recording off, or raise max_voxels");
  std::vector<std::pair<OcTreeKey, float>> found;
  found.reserve(stats.voxels);
  for (auto it = src.begin_leafs(), end = src.end_leafs(); it != end; ++it) {
    const float value = it->getLogOdds();
    detail::forEachFinestKey(it.getKey(), it.getDepth(), detail::kAllLo, detail::kAllHi,
                             [&](const OcTreeKey& k) { found.emplace_back(k, value); });
  }
  beginNativeTracking();
  withTree([&](auto& tree) {
    for (const auto& [key, value] : found) {
      const octomap::OcTreeNode* node = tree.search(key);
      if (!node) ++stats.added;
      markUpdated(key);
      if (mode == MergeMode::kAdd)
        tree.updateNode(key, value, false);
      else if (!node || value > node->getLogOdds())
        tree.setNodeValue(key, value, false);
    }
  });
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
  checkSameResolution(resolution(), other.resolution());
  CompareStats s;
  withTree([&](const auto& a) {
    other.withTree([&](const auto& b) {
      using A = std::remove_cv_t<std::remove_reference_t<decltype(a)>>;
      using B = std::remove_cv_t<std::remove_reference_t<decltype(b)>>;
      PrunedCompare<A, B>(a, b, s).run();
    });
  });
  return s;
}

}  // namespace octofuse
