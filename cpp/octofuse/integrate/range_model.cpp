// The range-dependent inverse sensor model (opt-in per insert; docs/sensor_models.md).
//
// The constant model gives every hit the same log-odds L_hit and every free voxel L_miss.
// Here each ray carries its measurement's σ (metres, along the ray, from the sensor's noise
// model) and its evidence is weighted by what that σ says about the voxels it touches:
//  - its end voxel: L_hit · P_in, P_in = erf(res / (2·sqrt(2)·σ)), the chance that a return
//    N(r, σ²) along the ray falls within the voxel's width around the measured point
//    (eq. 13 along the ray);
//  - a voxel it crosses, which the ray leaves at distance t_exit from the origin:
//    L_miss · P_beyond, P_beyond = Φ((r − t_exit) / σ), the chance that the surface lies
//    beyond the voxel. Rays without return (beyond max range) clear with the full L_miss.
// Key-set rule (one update per voxel per insert, as OctoMap's): an occupied key takes the
// largest hit log-odds of its rays, a free key the most negative miss log-odds of its rays,
// a key in both is occupied. Updates of magnitude below kNegligible are not applied (a new
// node at log-odds 0 would read as occupied). With σ → 0 every weight is 1 and the tree is
// the constant model's.
#include <algorithm>
#include <mutex>
#include <atomic>
#include <cmath>
#include <limits>
#include <sstream>
#include <thread>
#include <vector>

#include "octofuse/util/stopwatch.hpp"
#include "octofuse/integrate/integrate.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/tree/sharded_update.hpp"

namespace octofuse {

namespace {

using octomap::KeyRay;
using octomap::OcTreeKey;
using octomap::point3d;
struct LogOdds {
  float value;
};
using KeyValues = FlatTable<LogOdds>;

constexpr std::size_t kRayBlockRanged = 2048;
// log-odds updates smaller than this are skipped
constexpr float kNegligible = 1e-4f;






void keepMax(KeyValues& m, std::uint64_t packed, float v) {
  auto [slot, inserted] = m.emplace(packed);
  if (inserted || v > slot->value) slot->value = v;
}

void keepMin(KeyValues& m, std::uint64_t packed, float v) {
  auto [slot, inserted] = m.emplace(packed);
  if (inserted || v < slot->value) slot->value = v;
}

// Calls f(packed key, value) for every entry of m.
template <typename F>
void forEachValue(const KeyValues& m, F&& f) {
  for (const auto& slot : m.slots())
    if (slot.packed != KeyValues::kEmpty) f(slot.packed, slot.value);
}

}  // namespace

float hitWeight(double sigma, double resolution) {
  if (!(sigma > 0.0)) return 1.0f;
  return static_cast<float>(std::erf(resolution / (2.0 * std::sqrt(2.0) * sigma)));
}

float missWeight(double sigma, double range, double exit) {
  if (!(sigma > 0.0)) return 1.0f;
  return static_cast<float>(0.5 * std::erfc(-(range - exit) / (std::sqrt(2.0) * sigma)));
}

namespace {
// Where a ray from `origin` along unit `dir` leaves the voxel centred at `c` (edge `res`).
double exitDistance(const point3d& origin, const point3d& dir, const point3d& c, double res) {
  double t = std::numeric_limits<double>::infinity();
  for (int j = 0; j < 3; ++j) {
    const double d = dir(j);
    if (d == 0.0) continue;
    const double face = c(j) + (d > 0 ? 0.5 : -0.5) * res;
    t = std::min(t, (face - origin(j)) / d);
  }
  return t;
}
}  // namespace

std::vector<KeyUpdate> integrateRanged(const KeySpace& space, const RaySet& set,
                                       LogOddsModel model, int threads, InsertStats& stats) {
  const octomap::OcTree& tree = space.tree();
  const point3d origin = set.origin;
  const RayVector& rays = set.rays;
  const float hit_log = model.hit, miss_log = model.miss;
  const double res = space.resolution();
  const std::size_t blocks = (rays.size() + kRayBlockRanged - 1) / kRayBlockRanged;
  const std::size_t n_threads = std::max<std::size_t>(1, std::min<std::size_t>(threads, blocks));
  Stopwatch clock;
  std::vector<KeyValues> free_sets(n_threads), occupied_sets(n_threads);
  std::atomic<std::size_t> next_block{0};
  auto work = [&](std::size_t t) {
    KeyRay key_ray;
    KeyValues free_cells, occupied_cells;
    for (std::size_t b = next_block++; b < blocks; b = next_block++) {
      const std::size_t end = std::min(rays.size(), (b + 1) * kRayBlockRanged);
      for (std::size_t i = b * kRayBlockRanged; i < end; ++i) {
        const Ray& ray = rays[i];
        const float sigma = set.sigma.empty() ? 0.0f : set.sigma[i];
        const point3d d = ray.end - origin;
        const double range = d.norm();
        const point3d dir = range > 0 ? d * static_cast<float>(1.0 / range) : d;
        if (tree.computeRayKeys(origin, ray.end, key_ray)) {
          for (const OcTreeKey& key : key_ray) {
            float lo = miss_log;
            if (ray.hit) {
              const double exit = exitDistance(origin, dir, tree.keyToCoord(key), res);
              lo = missWeight(sigma, range, exit) * miss_log;
            }
            if (lo <= -kNegligible) keepMin(free_cells, packKey(key), lo);
          }
        }
        if (ray.hit) {
          OcTreeKey key;
          const float lo = hitWeight(sigma, res) * hit_log;
          if (lo >= kNegligible && space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), key))
            keepMax(occupied_cells, packKey(key), lo);
        }
      }
    }
    free_sets[t] = std::move(free_cells);
    occupied_sets[t] = std::move(occupied_cells);
  };
  runParallel(n_threads, work);
  stats.trace_ms += clock.lap();
  KeyValues& occupied = occupied_sets[0];
  KeyValues& free = free_sets[0];
  for (std::size_t t = 1; t < n_threads; ++t) {
    // (reserved first: entries come in the other table's hash order)
    occupied.reserve(occupied.size() + occupied_sets[t].size(), occupied_sets[t].slots().size());
    forEachValue(occupied_sets[t], [&](std::uint64_t k, float v) { keepMax(occupied, k, v); });
    free.reserve(free.size() + free_sets[t].size(), free_sets[t].slots().size());
    forEachValue(free_sets[t], [&](std::uint64_t k, float v) { keepMin(free, k, v); });
  }
  stats.occupied_voxels = occupied.size();
  std::vector<KeyUpdate> updates;
  updates.reserve(free.size() + occupied.size());
  forEachValue(free, [&](std::uint64_t k, float v) {
    if (!occupied.contains(k)) updates.push_back(KeyUpdate{unpackKey(k), v});
  });
  stats.free_voxels = updates.size();
  forEachValue(occupied, [&](std::uint64_t k, float v) { updates.push_back(KeyUpdate{unpackKey(k), v}); });
  stats.partition_ms += clock.lap();
  return updates;
}

}  // namespace octofuse
