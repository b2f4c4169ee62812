// Colour maps (OctoMap's ColorOcTree): coloured point clouds and depth images, colour
// queries and coloured leaves.
//
// The order is that of a ColorOcTree user: the occupancy update of the whole cloud or image
// first (insertPointCloud), then ColorOcTree::integrateNodeColor(point, r, g, b) for each
// point in the input's order, into the node holding it; updateInnerOccupancy() (inner nodes'
// colours: the average of their children's) before the tree is written (fullBytes).
#include <algorithm>
#include <cmath>
#include <cstring>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "octofuse/occupancy_map.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/vector_kernels.hpp"
#include "octofuse/tree/sharded_update.hpp"

namespace octofuse {

namespace {

using octomap::OcTreeKey;
using octomap::point3d;

const octomap::ColorOcTreeNode::Color kNoColor(255, 255, 255);

}  // namespace

thread_local ColorBatch* OccupancyMap::pending_colors_ = nullptr;

namespace {

using Node = octomap::ColorOcTreeNode;

// OctoMap's search(key) on a tree that does not change, for keys in a row that mostly share
// their path from the root: each starts from the deepest node its path shares with the
// previous key's, and a key whose path agrees with the previous one down to where that one
// stopped has its answer.
class PathSearch {
 public:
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

// One node's colour points: a list linked through the batch's points, in input order.
struct Chain {
  Node* node;
  std::uint32_t head, tail;
  std::uint32_t segment;  ///< the last segment that added points
  std::uint32_t before;   ///< the last point before that segment's (kLast: none)
};

// A node's occupancy (getOccupancy: an exp of its log-odds), once per distinct log-odds value
// (a map's nodes share a few: sums of the model's log-odds, and the clamps).
class OccupancyOf {
 public:
  double operator()(const Node* node) {
    const float value = node->getLogOdds();
    std::uint32_t bits;
    std::memcpy(&bits, &value, sizeof bits);
    Slot& slot = slots_[(bits * 0x9E3779B1u) >> (32 - kBits)];
    if (slot.bits != bits || !slot.used) slot = Slot{bits, true, node->getOccupancy()};
    return slot.p;
  }

 private:
  struct Slot {
    std::uint32_t bits = 0;
    bool used = false;
    double p = 0.0;
  };
  static constexpr unsigned kBits = 8;
  Slot slots_[std::size_t{1} << kBits];
};

constexpr std::uint32_t kLast = ColorPoint::kLast;
// The voxels from which the colour pass finds their nodes on the workers.
constexpr std::size_t kMinParallelSearch = std::size_t{1} << 15;

// ColorOcTree::integrateNodeColor's step for one point of colour c (r | g << 8 | b << 16) on
// a node of occupancy p (q = 0.99 - p) whose colour is r, g, b: !isColorSet() (white) takes
// the point's colour; otherwise prev * p + c * (0.99 - p) in double, truncated to 8 bits.
inline void blendStep(unsigned& r, unsigned& g, unsigned& b, std::uint32_t c, double p, double q) {
  const unsigned cr = c & 255u, cg = (c >> 8) & 255u, cb = (c >> 16) & 255u;
  if (r == 255 && g == 255 && b == 255) {
    r = cr;
    g = cg;
    b = cb;
    return;
  }
  r = static_cast<std::uint8_t>(static_cast<double>(r) * p + static_cast<double>(cr) * q);
  g = static_cast<std::uint8_t>(static_cast<double>(g) * p + static_cast<double>(cg) * q);
  b = static_cast<std::uint8_t>(static_cast<double>(b) * p + static_cast<double>(cb) * q);
}

// Chains [from, to), one after the other.
void blendChains(const Chain* from, const Chain* to, const ColorPoint* points,
                 OccupancyOf& occupancy) {
  for (const Chain* c = from; c != to; ++c) {
    const double p = occupancy(c->node), q = 0.99 - p;
    const octomap::ColorOcTreeNode::Color now = c->node->getColor();
    unsigned r = now.r, g = now.g, b = now.b;
    for (std::uint32_t k = c->head; k != kLast; k = points[k].next)
      blendStep(r, g, b, points[k].color, p, q);
    c->node->setColor(static_cast<std::uint8_t>(r), static_cast<std::uint8_t>(g),
                      static_cast<std::uint8_t>(b));
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#define OCTOFUSE_AVX512_COLORS 1
#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx2")
// (GCC 12 sees the intrinsics' undefined pass-through operands as uninitialised)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

// Eight chains side by side, one in each AVX-512 lane: a node's steps form one chain of
// dependent double operations (the same as blendStep's, lane by lane), each step waiting on
// the gather of its point (which gives the next point's place). A lane whose chain ends
// writes its node's colour and takes the next chain from `next`.
class EightChains {
 public:
  EightChains(const Chain*& next, const Chain* to, const ColorPoint* points,
              OccupancyOf& occupancy)
      : next_(next), to_(to), base_(reinterpret_cast<const long long*>(points)),
        occupancy_(occupancy) {
    for (int k = 0; k < 8; ++k) take(k);
    load();
  }
  /// One step of every lane; false once every lane idles.
  [[gnu::always_inline]] bool step() {
    const __mmask8 active = _mm256_cmpneq_epi32_mask(Pos_, _mm256_set1_epi32(-1));
    if (active == 0) return false;
    // each lane's point: its colour (low half) and the next point's place (high half)
    const __m512i word =
        _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), active, Pos_, base_, 8);
    const __m256i w = _mm512_cvtepi64_epi32(word);
    const __m256i byte = _mm256_set1_epi32(255);
    const __m512d cr = _mm512_cvtepi32_pd(_mm256_and_si256(w, byte));
    const __m512d cg = _mm512_cvtepi32_pd(_mm256_and_si256(_mm256_srli_epi32(w, 8), byte));
    const __m512d cb = _mm512_cvtepi32_pd(_mm256_and_si256(_mm256_srli_epi32(w, 16), byte));
    const __m512d white = _mm512_set1_pd(255.0);
    const __mmask8 unset = _mm512_cmpeq_pd_mask(R_, white) & _mm512_cmpeq_pd_mask(G_, white) &
                           _mm512_cmpeq_pd_mask(B_, white);
    constexpr int kTruncate = _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC;
    const __m512d nr = _mm512_roundscale_pd(
        _mm512_add_pd(_mm512_mul_pd(R_, P_), _mm512_mul_pd(cr, Q_)), kTruncate);
    const __m512d ng = _mm512_roundscale_pd(
        _mm512_add_pd(_mm512_mul_pd(G_, P_), _mm512_mul_pd(cg, Q_)), kTruncate);
    const __m512d nb = _mm512_roundscale_pd(
        _mm512_add_pd(_mm512_mul_pd(B_, P_), _mm512_mul_pd(cb, Q_)), kTruncate);
    R_ = _mm512_mask_mov_pd(R_, active, _mm512_mask_mov_pd(nr, unset, cr));
    G_ = _mm512_mask_mov_pd(G_, active, _mm512_mask_mov_pd(ng, unset, cg));
    B_ = _mm512_mask_mov_pd(B_, active, _mm512_mask_mov_pd(nb, unset, cb));
    Pos_ = _mm256_mask_mov_epi32(Pos_, active,
                                 _mm512_cvtepi64_epi32(_mm512_srli_epi64(word, 32)));
    const __mmask8 done = _mm256_mask_cmpeq_epi32_mask(active, Pos_, _mm256_set1_epi32(-1));
    if (done != 0) refill(done);
    return true;
  }

 private:
  void take(int k) {  // lane k's next chain, or the lane idles
    if (next_ == to_) {
      node_[k] = nullptr;
      pos_[k] = kLast;
      r_[k] = g_[k] = b_[k] = p_[k] = q_[k] = 0.0;
      return;
    }
    const Chain& c = *next_++;
    node_[k] = c.node;
    p_[k] = occupancy_(c.node);
    q_[k] = 0.99 - p_[k];
    const octomap::ColorOcTreeNode::Color now = c.node->getColor();
    r_[k] = now.r;
    g_[k] = now.g;
    b_[k] = now.b;
    pos_[k] = c.head;
  }
  void load() {
    R_ = _mm512_load_pd(r_);
    G_ = _mm512_load_pd(g_);
    B_ = _mm512_load_pd(b_);
    P_ = _mm512_load_pd(p_);
    Q_ = _mm512_load_pd(q_);
    Pos_ = _mm256_load_si256(reinterpret_cast<const __m256i*>(pos_));
  }
  [[gnu::noinline]] void refill(__mmask8 done) {
    _mm512_store_pd(r_, R_);
    _mm512_store_pd(g_, G_);
    _mm512_store_pd(b_, B_);
    _mm512_store_pd(p_, P_);
    _mm512_store_pd(q_, Q_);
    _mm256_store_si256(reinterpret_cast<__m256i*>(pos_), Pos_);
    for (unsigned bits = done; bits != 0; bits &= bits - 1) {
      const int k = __builtin_ctz(bits);
      node_[k]->setColor(static_cast<std::uint8_t>(r_[k]), static_cast<std::uint8_t>(g_[k]),
                         static_cast<std::uint8_t>(b_[k]));
      take(k);
    }
    load();
  }

  alignas(64) double r_[8], g_[8], b_[8], p_[8], q_[8];
  alignas(32) std::uint32_t pos_[8];
  Node* node_[8];
  __m512d R_, G_, B_, P_, Q_;
  __m256i Pos_;
  const Chain*& next_;
  const Chain* to_;
  const long long* base_;
  OccupancyOf& occupancy_;
};

// Chains [from, to) 24 side by side: three groups of eight lanes, so that one group's
// arithmetic runs while the others' gathers wait (three groups: 8% faster than two at
// 0.05 m, the same at 0.1 m).
void blendChains24(const Chain* from, const Chain* to, const ColorPoint* points,
                   OccupancyOf& occupancy) {
  const Chain* next = from;
  EightChains a(next, to, points, occupancy), b(next, to, points, occupancy),
      c(next, to, points, occupancy);
  for (;;) {
    const bool more_a = a.step();
    const bool more_b = b.step();
    const bool more_c = c.step();
    if (!more_a && !more_b && !more_c) break;
  }
}

#pragma GCC diagnostic pop
#pragma GCC pop_options
#endif

// The eight-lane blend where the CPU runs the AVX-512 kernels (util/vector_kernels.hpp;
// OCTOFUSE_TRACE=scalar or =avx2 take the one-chain-at-a-time blend: the tests check both).
bool eightLaneColors() { return vectorKernels() == VectorKernels::kAvx512; }

// A node's points from one segment that came in several lists (a pruned node holds several
// voxels): the part of `chain` after `chain.before`, relinked in input order (places grow
// with input order within a segment).
void relinkInOrder(Chain& chain, ColorPoint* points, std::vector<std::uint32_t>& places) {
  places.clear();
  const std::uint32_t start = chain.before == kLast ? chain.head : points[chain.before].next;
  for (std::uint32_t k = start; k != kLast; k = points[k].next) places.push_back(k);
  std::sort(places.begin(), places.end());
  for (std::size_t i = 0; i + 1 < places.size(); ++i) points[places[i]].next = places[i + 1];
  points[places.back()].next = kLast;
  if (chain.before == kLast) chain.head = places.front();
  else points[chain.before].next = places.front();
  chain.tail = places.back();
}

// The colour pass's scratch the inserting thread keeps between inserts.
struct ColorScratch {
  std::vector<std::vector<Node*>> nodes;  // each segment's voxels' nodes
  std::vector<Chain> chains;
  std::vector<std::uint32_t> mixed, places;
};

}  // namespace

// Called by commit() under the exclusive lock, after the occupancy update: for each colour
// point in input order, ColorOcTree::integrateNodeColor into the node holding it. Colours
// change no node's occupancy or the tree's structure, and each node's colour depends only on
// its own points, in their order. The ray sources linked each voxel's points in input order;
// here each segment's voxels' nodes are found (in parallel, once per voxel a segment saw);
// each node's voxels' lists are joined into the node's chain in input order (segments in
// order; a pruned node's several voxels of one segment relinked by place); then the chains
// are blended on the workers, split by points, each chain on one lane of one worker.
void OccupancyMap::integrateColors(ColorBatch& batch) {
  std::vector<ColorSegment>& segments = batch.segments();
  const std::size_t n_segments = segments.size();
  std::size_t voxels = 0;
  for (const ColorSegment& segment : segments) voxels += segment.keys.size();
  if (voxels == 0) return;
  // (a reference: the workers must see this thread's scratch, not their own thread_local's)
  static thread_local ColorScratch kept;
  ColorScratch& scratch = kept;
  struct Release {  // (kept up to 2^18 voxels' worth, ~10 MB)
    ColorScratch& s;
    ~Release() {
      std::size_t voxels = s.chains.capacity() + s.places.capacity();
      for (const auto& nodes : s.nodes) voxels += nodes.capacity();
      if (voxels > (std::size_t{1} << 18)) s = ColorScratch();
    }
  } release{scratch};
  scratch.nodes.resize(n_segments);
  ColorPoint* points = batch.points();
  // the nodes of each segment's voxels (on the workers for many voxels only: a Kinect
  // frame's ~2k-8k take 0.03-0.2 ms, less than waking a worker can cost)
  auto search = [&](std::size_t s) {
    const std::vector<OcTreeKey>& keys = segments[s].keys;
    std::vector<Node*>& nodes = scratch.nodes[s];
    nodes.resize(keys.size());
    PathSearch path(*color_);
    for (std::size_t v = 0; v < keys.size(); ++v) nodes[v] = path.find(keys[v]);
  };
  if (voxels < kMinParallelSearch) {
    for (std::size_t s = 0; s < n_segments; ++s) search(s);
  } else {
    runParallel(n_segments, search);
  }
  // the nodes' chains, in order of first sight
  struct Id {
    std::uint32_t chain;
  };
  FlatTable<Id> chain_of(voxels);
  std::vector<Chain>& chains = scratch.chains;
  chains.clear();
  for (std::size_t s = 0; s < n_segments; ++s) {
    const ColorSegment& in = segments[s];
    const std::vector<Node*>& nodes = scratch.nodes[s];
    const std::uint32_t segment = static_cast<std::uint32_t>(s);
    scratch.mixed.clear();
    for (std::size_t v = 0; v < nodes.size(); ++v) {
      Node* node = nodes[v];
      if (node == nullptr) continue;  // (outside an insert box: the key has no node)
      const std::uint32_t head = in.head[v], tail = in.tail[v];
      const auto [id, fresh] = chain_of.emplace(reinterpret_cast<std::uintptr_t>(node));
      if (fresh) {
        id->chain = static_cast<std::uint32_t>(chains.size());
        chains.push_back(Chain{node, head, tail, segment, kLast});
        continue;
      }
      Chain& chain = chains[id->chain];
      if (chain.segment != segment) {
        chain.segment = segment;
        chain.before = chain.tail;
      } else if (scratch.mixed.empty() || scratch.mixed.back() != id->chain) {
        scratch.mixed.push_back(id->chain);  // (a pruned node's second voxel in the segment)
      }
      points[chain.tail].next = head;
      chain.tail = tail;
    }
    std::sort(scratch.mixed.begin(), scratch.mixed.end());
    scratch.mixed.erase(std::unique(scratch.mixed.begin(), scratch.mixed.end()),
                        scratch.mixed.end());
    for (std::uint32_t c : scratch.mixed) relinkInOrder(chains[c], points, scratch.places);
  }
  // the chains on the workers, in blocks handed out to whichever asks next (chains differ
  // in length by hundreds of times)
  const int workers = batch.count() < 4096 ? 1 : threads_;
  const std::size_t block = std::max<std::size_t>(
      256, chains.size() / (8 * static_cast<std::size_t>(std::max(workers, 1))));
  const bool eight = eightLaneColors();
  forBlocks(chains.size(), workers, block, [&](std::size_t first, std::size_t last) {
    const Chain* from = chains.data() + first;
    const Chain* to = chains.data() + last;
    OccupancyOf occupancy;
#ifdef OCTOFUSE_AVX512_COLORS
    if (eight) {
      blendChains24(from, to, points, occupancy);
      return;
    }
#endif
    (void)eight;
    blendChains(from, to, points, occupancy);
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
