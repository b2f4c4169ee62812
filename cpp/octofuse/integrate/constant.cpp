#include "octofuse/util/flat_table.hpp"
#include "octofuse/integrate/integrate.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/recent_keys.hpp"
#include "octofuse/util/stopwatch.hpp"

#include <algorithm>
#include <atomic>

namespace octofuse {

namespace {
using octomap::KeyRay;
using octomap::OcTreeKey;
using octomap::point3d;
// Rays are handed to threads in blocks: small enough to balance uneven ray lengths, large
// enough that neighbouring rays (sharing voxels) land in the same key set.
constexpr std::size_t kRayBlock = 2048;
}  // namespace

// OctoMap's computeUpdate + update loop, with the key sets built on several threads.
// The resulting tree does not depend on the order of the per-key updates (each key is
// updated once, pruning and inner values depend only on the final leaves), so it is
// byte-identical to OctoMap's single-threaded insertPointCloud.
std::vector<KeyUpdate> integrateConstant(const KeySpace& space, const RaySet& set,
                                         LogOddsModel model, int threads, InsertStats& stats) {
  const octomap::OcTree& tree = space.tree();
  const point3d origin = set.origin;
  const std::vector<Ray>& rays = set.rays;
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

}  // namespace octofuse
