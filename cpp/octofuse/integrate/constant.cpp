#include "octofuse/util/flat_table.hpp"
#include "octofuse/integrate/dense_trace.hpp"
#include "octofuse/integrate/integrate.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/recent_keys.hpp"
#include "octofuse/util/stopwatch.hpp"

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>

namespace octofuse {

namespace {
using octomap::KeyRay;
using octomap::OcTreeKey;
using octomap::point3d;
// Rays are handed to threads in blocks: small enough to balance uneven ray lengths, large
// enough that neighbouring rays (sharing voxels) land in the same key set.
constexpr std::size_t kRayBlock = 2048;
// The dense key set's limits: at most 2^30 voxels in the box (128 MiB), and a box whose bits
// cost no more to clear and to read out than the visits they absorb.
constexpr std::uint64_t kMaxBoxVoxels = std::uint64_t{1} << 30;
constexpr std::uint64_t kBoxVoxelsPerVisit = 64;

// The constant model through dense key sets: the threads mark the voxels their rays cross as
// bits of the set's key box (integrate/dense_trace.hpp), each in its own set, the hits' end
// keys into one more bitmap; the sets are or-ed, the occupied keys taken out, and both read
// out. Nothing when a ray's traversal left the box.
std::optional<std::vector<KeyUpdate>> integrateDense(const KeySpace& space, const RaySet& set,
                                                     const KeyBox& box,
                                                     const OcTreeKey& origin_key,
                                                     LogOddsModel model, int threads,
                                                     InsertStats& stats) {
  const RayVector& rays = set.rays;
  const std::size_t blocks = (rays.size() + kRayBlock - 1) / kRayBlock;
  const std::size_t n_threads = std::max<std::size_t>(1, std::min<std::size_t>(threads, blocks));

  Stopwatch clock;
  // one set per thread where they fit (a thread's first visit of a voxel then writes a line
  // no other thread reads: no cache line moves between cores while tracing), or one shared
  // (or, for a small box on the 8-lane trace, each thread's bytes, folded into one set after)
  const bool bytes = ByteMarks::fit(box, n_threads);
  const bool own_sets = !bytes && n_threads > 1 && box.voxels() * n_threads <= kMaxBoxVoxels;
  std::vector<std::unique_ptr<KeyBitmap>> sets;
  for (std::size_t t = 0; t < (own_sets ? n_threads : 1); ++t)
    sets.push_back(std::make_unique<KeyBitmap>(box));
  std::optional<ByteMarks> marks;
  if (bytes) marks.emplace(box, n_threads);
  KeyBitmap occupied_bits(box);  // the hits' end keys, marked by every thread
  std::atomic<bool> inside{true};
  std::atomic<std::size_t> next_block{0};
  runParallel(n_threads, [&](std::size_t t) {
    HitKeys hits{occupied_bits};
    VisitSink sink{box};
    if (bytes) sink.bytes = marks->part(t);
    else sink.bits = sets[own_sets ? t : 0].get();
    for (std::size_t b = next_block++; b < blocks && inside; b = next_block++) {
      const std::size_t begin = b * kRayBlock, end = std::min(rays.size(), begin + kRayBlock);
      if (!markRayKeys(space, set, begin, end, origin_key, sink, hits)) inside = false;
    }
  });
  stats.trace_ms += clock.lap();
  if (!inside) return std::nullopt;  // (the marks are zeroed as they go)
  if (bytes) marks->fold(*sets[0], threads);
  // the threads' sets or-ed into the first, the occupied keys taken out (occupied wins), by
  // chunks of words in parallel
  KeyBitmap& free_bits = *sets[0];
  {
    constexpr std::size_t kOrWords = 1 << 14;
    std::uint64_t* out = free_bits.data();
    const std::uint64_t* hit = occupied_bits.data();
    forBlocks(free_bits.words(), threads, kOrWords, [&](std::size_t from, std::size_t to) {
      for (std::size_t s = 1; s < sets.size(); ++s) {
        const std::uint64_t* in = sets[s]->data();
        for (std::size_t w = from; w < to; ++w) out[w] |= in[w];
      }
      for (std::size_t w = from; w < to; ++w) out[w] &= ~hit[w];
    });
  }
  // read out in chunks of words, in parallel, in the bits' order: each chunk's bits counted
  // first, then written at its place in the update set (the free keys, then the occupied)
  constexpr std::size_t kChunkWords = 4096;
  const std::size_t words = free_bits.words();
  const std::uint64_t n_bits = free_bits.bits();
  const std::uint64_t* bitmaps[2] = {free_bits.data(), occupied_bits.data()};
  // (the last word holds the bits from 64 (words - 1) on: those at bits() and above, the
  // vector trace's sink among them, are no keys)
  free_bits.data()[words - 1] &= (std::uint64_t{1} << (n_bits % 64)) - 1;
  occupied_bits.data()[words - 1] &= (std::uint64_t{1} << (n_bits % 64)) - 1;
  const std::size_t chunks = (words + kChunkWords - 1) / kChunkWords;
  std::vector<std::size_t> first(2 * chunks + 1, 0);  // each chunk's first update
  for (int m = 0; m < 2; ++m)
    forBlocks(words, threads, kChunkWords, [&](std::size_t from, std::size_t to) {
      std::size_t bits = 0;
      for (std::size_t w = from; w < to; ++w)
        bits += static_cast<std::size_t>(__builtin_popcountll(bitmaps[m][w]));
      first[m * chunks + from / kChunkWords + 1] = bits;
    });
  for (std::size_t c = 0; c < 2 * chunks; ++c) first[c + 1] += first[c];
  const std::size_t n_free = first[chunks];
  std::vector<KeyUpdate> updates(first[2 * chunks]);
  for (int m = 0; m < 2; ++m) {
    const float log_odds = m == 0 ? model.miss : model.hit;
    forBlocks(words, threads, kChunkWords, [&](std::size_t from, std::size_t to) {
      KeyUpdate* out = updates.data() + first[m * chunks + from / kChunkWords];
      KeyBox::Walk walk(box);  // the keys of increasing bit indices, mostly without a division
      for (std::size_t w = from; w < to; ++w)
        for (std::uint64_t f = bitmaps[m][w]; f; f &= f - 1) {
          const std::uint64_t i = w * 64 + static_cast<unsigned>(__builtin_ctzll(f));
          *out++ = KeyUpdate{walk.to(i), log_odds};
        }
    });
  }
  stats.free_voxels = n_free;
  stats.occupied_voxels = updates.size() - n_free;
  stats.partition_ms += clock.lap();
  return updates;
}

// The same through hash sets, for rays too sparse for a box (a few long rays, a scattered
// cloud), and for a set whose traversal left its box.
std::vector<KeyUpdate> integrateHashed(const KeySpace& space, const RaySet& set,
                                       LogOddsModel model, int threads, InsertStats& stats) {
  const octomap::OcTree& tree = space.tree();
  const point3d origin = set.origin;
  const RayVector& rays = set.rays;
  const float hit_log = model.hit, miss_log = model.miss;
  const std::size_t blocks = (rays.size() + kRayBlock - 1) / kRayBlock;
  const std::size_t n_threads = std::max<std::size_t>(1, std::min<std::size_t>(threads, blocks));

  Stopwatch clock;
  std::vector<FlatKeySet> free_sets(n_threads), occupied_sets(n_threads);
  std::atomic<std::size_t> next_block{0};
  auto work = [&](std::size_t t) {
    // Thread-local sets, moved out at the end: the vectors' neighbouring set objects share
    // cache lines, and every insert writes to its set object.
    KeyRay key_ray;
    FlatKeySet free_cells, occupied_cells;
    RecentKeys recent;
    for (std::size_t b = next_block++; b < blocks; b = next_block++) {
      const std::size_t end = std::min(rays.size(), (b + 1) * kRayBlock);
      for (std::size_t i = b * kRayBlock; i < end; ++i) {
        const Ray& ray = rays[i];
        if (tree.computeRayKeys(origin, ray.end, key_ray)) {
          for (const OcTreeKey& key : key_ray)
            if (!recent.seen(key)) free_cells.insert(key);
        }
        if (ray.hit) {
          OcTreeKey key;
          if (space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), key)) occupied_cells.insert(key);
        }
      }
    }
    free_sets[t] = std::move(free_cells);
    occupied_sets[t] = std::move(occupied_cells);
  };
  runParallel(n_threads, work);
  stats.trace_ms += clock.lap();

  FlatKeySet& occupied = occupied_sets[0];
  for (std::size_t t = 1; t < n_threads; ++t) occupied.merge(occupied_sets[t]);
  stats.occupied_voxels = occupied.size();
  std::vector<KeyUpdate> updates = freeUpdates(free_sets, occupied, miss_log, threads);
  stats.free_voxels = updates.size();
  occupied.forEach([&](const OcTreeKey& key) { updates.push_back(KeyUpdate{key, hit_log}); });
  stats.partition_ms += clock.lap();
  return updates;
}

}  // namespace

// OctoMap's computeUpdate + update loop, with the key sets built on several threads.
// The resulting tree does not depend on the order of the per-key updates (each key is
// updated once, pruning and inner values depend only on the final leaves), so it is
// byte-identical to OctoMap's single-threaded insertPointCloud.
std::vector<KeyUpdate> integrateConstant(const KeySpace& space, const RaySet& set,
                                         LogOddsModel model, int threads, InsertStats& stats) {
  OcTreeKey origin_key;
  std::uint64_t visits = 0;
  const KeyBox box = keyBoxOf(space, set, origin_key, visits);
  if (box.voxels() <= kMaxBoxVoxels && box.voxels() <= kBoxVoxelsPerVisit * visits + 65536) {
    if (auto updates = integrateDense(space, set, box, origin_key, model, threads, stats))
      return std::move(*updates);
    // a ray's traversal left the box: traced again the other way
  }
  return integrateHashed(space, set, model, threads, stats);
}

}  // namespace octofuse
