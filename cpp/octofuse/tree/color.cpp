// Colour maps (OctoMap's ColorOcTree): coloured point clouds and depth images, colour
// queries and coloured leaves.
//
// The order is that of a ColorOcTree user: the occupancy update of the whole cloud or image
// first (insertPointCloud), then ColorOcTree::integrateNodeColor(point, r, g, b) for each
// point in the input's order, into the node holding it; updateInnerOccupancy() (inner nodes'
// colours: the average of their children's) before the tree is written (fullBytes).
#include <algorithm>
#include <atomic>
#include <cmath>

#include "octofuse/occupancy_map.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/large_array.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/tree/sharded_update.hpp"

namespace octofuse {

namespace {

using octomap::OcTreeKey;
using octomap::point3d;

const octomap::ColorOcTreeNode::Color kNoColor(255, 255, 255);

}  // namespace

thread_local const ColorBatch* OccupancyMap::pending_colors_ = nullptr;

namespace {

// A point of the colour pass: its node and its colour's index.
struct ColorPoint {
  octomap::ColorOcTreeNode* node;
  std::uint32_t pixel;
};

// The colour pass's scratch a thread keeps between inserts: 16 bytes a point, ~5 MB for a
// Kinect frame.
constexpr std::size_t kKeptColorPoints = std::size_t{1} << 19;

// OctoMap's search(key) on a tree that does not change, for keys in a row that mostly share
// their path from the root: each starts from the deepest node its path shares with the
// previous key's, and a key whose path agrees with the previous one down to where that one
// stopped has its answer.
class PathSearch {
 public:
  using Node = octomap::ColorOcTreeNode;
  explicit PathSearch(const octomap::ColorOcTree& tree) : tree_(tree) {}

  Node* find(const OcTreeKey& key) {
    unsigned depth = 0;
    if (used_ > 0) {
      const unsigned diff = (key[0] ^ last_[0]) | (key[1] ^ last_[1]) | (key[2] ^ last_[2]);
      const unsigned common = diff == 0 ? 16u : static_cast<unsigned>(__builtin_clz(diff)) - 16u;
      if (common >= used_) return found_;
      depth = common;
    } else {
      path_[0] = const_cast<Node*>(tree_.getRoot());
      if (path_[0] == nullptr) return nullptr;
    }
    last_ = key;
    Node* node = path_[depth];
    for (; depth < 16; ++depth) {
      const unsigned pos = octomap::computeChildIdx(key, 15 - static_cast<int>(depth));
      if (!tree_.nodeChildExists(node, pos)) {  // a pruned leaf holds the key, or nothing
        used_ = depth + 1;
        return found_ = tree_.nodeHasChildren(node) ? nullptr : node;
      }
      node = path_[depth + 1] = tree_.getNodeChild(node, pos);
    }
    used_ = 16;
    return found_ = node;
  }

 private:
  const octomap::ColorOcTree& tree_;
  Node* path_[17];
  OcTreeKey last_;
  unsigned used_ = 0;  ///< the key bits (from the root) the last answer depends on; 0: none yet
  Node* found_ = nullptr;
};

std::vector<std::vector<ColorPoint>>& colorScratch() {
  static thread_local std::vector<std::vector<ColorPoint>> lists;
  return lists;
}

}  // namespace

ColorBatch OccupancyMap::colorBatch(const RaySet& set, const std::uint8_t* rgb) const {
  const std::size_t n = set.rays.size();
  ColorBatch batch;
  batch.rgb = rgb;
  batch.keys.resize(n);
  batch.pixel.resize(n);
  forBlocks(n, threads_, 16384, [&](std::size_t from, std::size_t to) {
    for (std::size_t i = from; i < to; ++i) {
      const Ray& ray = set.rays[i];
      const point3d& p = ray.end;
      const bool colored =
          ray.hit && !(set.cut_range > 0.0 && (p - set.origin).norm() > set.cut_range) &&
          toKey(p.x(), p.y(), p.z(), batch.keys[i]);
      batch.pixel[i] = colored ? ray.index : ColorBatch::kNone;
    }
  });
  return batch;
}

// Called by commit() under the exclusive lock, after the occupancy update: for each point in
// order, ColorOcTree::integrateNodeColor into the node holding it. Colours change no node's
// occupancy or the tree's structure, so each point's node is found first, in parallel blocks
// (once per voxel a block sees), and handed to the worker its node's address picks; each
// worker then integrates its points block after block, in input order: each node's points in
// the serial loop's order.
void OccupancyMap::integrateColors(const ColorBatch& batch) {
  const std::size_t n = batch.keys.size();
  constexpr std::size_t kBlock = 16384, kMinParallelPoints = 4096;
  const std::size_t workers =
      n < kMinParallelPoints ? 1 : static_cast<std::size_t>(std::max(1, threads_));
  // each worker's nodes in kStreams streams, blended side by side: a node's blends form one
  // chain of dependent steps, and independent chains overlap in the processor
  constexpr std::size_t kStreams = 4;
  const std::size_t owners = workers * kStreams;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  // each block's points of each stream, block-major: kept by the inserting thread between
  // calls (fresh allocations of this size are page faults), up to a Kinect frame's
  // (a reference: the workers must see this thread's lists, not their own thread_local's)
  std::vector<std::vector<ColorPoint>>& lists = colorScratch();
  const KeptScratch<ColorPoint> release{lists, kKeptColorPoints};
  if (lists.size() < blocks * owners) lists.resize(blocks * owners);
  for (auto& list : lists) list.clear();
  forBlocks(n, threads_, kBlock, [&](std::size_t from, std::size_t to) {
    // the nodes found last, by key (neighbouring pixels mostly share voxels, or alternate
    // between a few), each with its stream; keys not held there searched from the path they
    // share with the last key searched
    constexpr unsigned kCacheBits = 10;
    struct Found {
      std::uint64_t key = ~std::uint64_t{0};  // no key's: keys use 48 bits
      octomap::ColorOcTreeNode* node = nullptr;
      std::size_t owner = 0;
    };
    std::vector<Found> cache(std::size_t{1} << kCacheBits);
    PathSearch search(*color_);
    std::vector<ColorPoint>* mine = &lists[from / kBlock * owners];
    for (std::size_t o = 0; o < owners; ++o) mine[o].reserve((to - from) / owners + 64);
    for (std::size_t i = from; i < to; ++i) {
      if (batch.pixel[i] == ColorBatch::kNone) continue;
      const std::uint64_t key = packKey(batch.keys[i]);
      Found& f = cache[(key * 0x9E3779B97F4A7C15ull) >> (64 - kCacheBits)];
      if (f.key != key) {
        octomap::ColorOcTreeNode* node = search.find(batch.keys[i]);
        // nodes sharing a cache line go to one worker (a multiply and a shift)
        const std::uint64_t line = reinterpret_cast<std::uintptr_t>(node) >> 6;
        f = Found{key, node,
                  static_cast<std::size_t>((((line * 0x9E3779B97F4A7C15ull) >> 32) * owners) >> 32)};
      }
      if (f.node != nullptr) mine[f.owner].push_back(ColorPoint{f.node, batch.pixel[i]});
    }
  });
  // (node addresses in one cache line give one owner, so one worker)
  runParallel(workers, [&](std::size_t t) {
    struct Occupancy {
      const octomap::ColorOcTreeNode* node = nullptr;
      double p = 0.0;
    };
    constexpr std::size_t kSlots = 4096;
    std::vector<Occupancy> occupancy(kSlots);
    // one stream: a run of points in one node is blended in registers, the node written when
    // the run ends
    struct Stream {
      octomap::ColorOcTreeNode* last = nullptr;
      double p = 0.0, q = 0.0;  // last's occupancy, and 0.99 minus it
      unsigned r = 0, g = 0, b = 0;  // last's colour so far
      void flush() const {
        if (last != nullptr)
          last->setColor(static_cast<std::uint8_t>(r), static_cast<std::uint8_t>(g),
                         static_cast<std::uint8_t>(b));
      }
      void step(const ColorPoint& point, const std::uint8_t* rgb, std::vector<Occupancy>& occ) {
        octomap::ColorOcTreeNode* node = point.node;
        if (node != last) {
          flush();
          last = node;
          // the node's occupancy (an exp), once per node: nodes alternate in runs of a few
          Occupancy& o = occ[(reinterpret_cast<std::uintptr_t>(node) >> 4) & (kSlots - 1)];
          if (o.node != node) o = Occupancy{node, node->getOccupancy()};
          p = o.p;
          q = 0.99 - p;
          const octomap::ColorOcTreeNode::Color now = node->getColor();
          r = now.r;
          g = now.g;
          b = now.b;
        }
        const std::uint8_t* c = rgb + 3 * std::size_t{point.pixel};
        if (r == 255 && g == 255 && b == 255) {  // !isColorSet(): the point's colour is set
          r = c[0];
          g = c[1];
          b = c[2];
          return;
        }
        // integrateNodeColor's blend, prev * p + c * (0.99 - p) in double, truncated
        r = static_cast<std::uint8_t>(static_cast<double>(r) * p + static_cast<double>(c[0]) * q);
        g = static_cast<std::uint8_t>(static_cast<double>(g) * p + static_cast<double>(c[1]) * q);
        b = static_cast<std::uint8_t>(static_cast<double>(b) * p + static_cast<double>(c[2]) * q);
      }
    };
    Stream streams[kStreams];
    for (std::size_t block = 0; block < blocks; ++block) {
      const std::vector<ColorPoint>* list = &lists[block * owners + t * kStreams];
      std::size_t common = list[0].size();
      for (std::size_t k = 1; k < kStreams; ++k) common = std::min(common, list[k].size());
      for (std::size_t i = 0; i < common; ++i)
        for (std::size_t k = 0; k < kStreams; ++k) streams[k].step(list[k][i], batch.rgb, occupancy);
      for (std::size_t k = 0; k < kStreams; ++k)
        for (std::size_t i = common; i < list[k].size(); ++i)
          streams[k].step(list[k][i], batch.rgb, occupancy);
    }
    for (const Stream& stream : streams) stream.flush();
  });
}

void OccupancyMap::colors(const double* xyz, std::size_t n, std::uint8_t* out) const {
  std::shared_lock lock(mutex_);
  if (!color_) throw InvalidArgument("colours need a colour map (color=True)");
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    const octomap::ColorOcTreeNode* node = nullptr;
    if (toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key)) node = color_->search(key);
    const octomap::ColorOcTreeNode::Color c = node ? node->getColor() : kNoColor;
    out[3 * i] = c.r;
    out[3 * i + 1] = c.g;
    out[3 * i + 2] = c.b;
  }
}

// leaves() on the colour tree (the same leaves, in the same order), with their colours.
Leaves OccupancyMap::coloredLeaves(LeafFilter filter, bool expand, double max_voxels) const {
  if (!color_) throw InvalidArgument("colours need a colour map (color=True)");
  // leaves() refuses, with the count, to expand beyond max_voxels
  if (expand && !(leafCount(filter, true) <= max_voxels)) leaves(filter, true, max_voxels);
  std::shared_lock lock(mutex_);
  Leaves out;
  const double res = color_->getResolution();
  const unsigned depth = color_->getTreeDepth();
  for (auto it = color_->begin_leafs(), end = color_->end_leafs(); it != end; ++it) {
    const bool occupied = color_->isNodeOccupied(*it);
    if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
      continue;
    const point3d c = it.getCoordinate();
    const double size = it.getSize();
    const octomap::ColorOcTreeNode::Color rgb = it->getColor();
    const int cells = expand ? 1 << (depth - it.getDepth()) : 1;
    const double step = cells == 1 ? size : res;
    for (int i = 0; i < cells; ++i)
      for (int j = 0; j < cells; ++j)
        for (int k = 0; k < cells; ++k) {
          if (cells == 1) {
            out.centers.insert(out.centers.end(), {c.x(), c.y(), c.z()});
          } else {
            out.centers.insert(out.centers.end(), {c.x() - size / 2 + (i + 0.5) * res,
                                                   c.y() - size / 2 + (j + 0.5) * res,
                                                   c.z() - size / 2 + (k + 0.5) * res});
          }
          out.sizes.push_back(step);
          out.log_odds.push_back(it->getLogOdds());
          out.colors.insert(out.colors.end(), {rgb.r, rgb.g, rgb.b});
        }
  }
  return out;
}

}  // namespace octofuse
