// octomap_server's insertScan — a cloud split into ground (rays clear, the end
// voxel is left alone) and the rest (rays clear, end voxels occupied; a ray beyond max_range
// is cut there and clears its end voxel too), one update, occupied wins.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/tree/sharded_update.hpp"

#include <cmath>
#include <mutex>

namespace octofuse {

using octomap::KeyRay;
using octomap::OcTreeKey;
using octomap::point3d;

InsertStats OccupancyMap::insertSegmentedCloud(const double* ground, std::size_t n_ground,
                                               const double* nonground, std::size_t n_nonground,
                                               const double origin_in[3],
                                               const InsertOptions& options) {
  validateOptions(options, false);
  const double min_range = options.min_range;
  const double max_range = options.max_range ? *options.max_range : -1.0;
  std::unique_lock lock(mutex_);
  point3d origin;
  if (!floatPoint(origin_in[0], origin_in[1], origin_in[2], origin))
    throw InvalidArgument("origin must be finite and inside the map's key range");
  const LogOddsModel model = logOddsOf(options);
  const float hit_log = model.hit, miss_log = model.miss;

  InsertStats stats;
  FlatKeySet free_cells, occupied_cells;
  auto clear = [&](const KeyRay& ray) {
    for (const OcTreeKey& key : ray) free_cells.insert(key);
  };
  KeyRay key_ray;
  // the point OctoMap sees, or dropped (non-finite or outside the key range: decided in
  // double, so OctoMap's int conversion never sees a far-away coordinate)
  auto usable = [&](const double* xyz, std::size_t i, point3d& p) {
    if (floatPoint(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], p)) return true;
    ++stats.dropped;
    return false;
  };
  for (std::size_t i = 0; i < n_ground; ++i) {
    point3d p;
    if (!usable(ground, i, p)) continue;
    if (min_range > 0 && (p - origin).norm() < min_range) {
      ++stats.no_information;
      continue;
    }
    if (max_range > 0 && (p - origin).norm() > max_range)
      p = origin + (p - origin).normalized() * static_cast<float>(max_range);
    if (!rayFits(origin, p)) {
      ++stats.dropped;
      continue;
    }
    if (keyMath().computeRayKeys(origin, p, key_ray)) clear(key_ray);
    ++stats.free_rays;
  }
  for (std::size_t i = 0; i < n_nonground; ++i) {
    point3d p;
    if (!usable(nonground, i, p)) continue;
    if (min_range > 0 && (p - origin).norm() < min_range) {
      ++stats.no_information;
      continue;
    }
    const bool hit = max_range < 0 || (p - origin).norm() <= max_range;
    if (!rayFits(origin, hit ? p : origin + (p - origin).normalized() *
                                                static_cast<float>(max_range))) {
      ++stats.dropped;
      continue;
    }
    if (hit) {
      if (keyMath().computeRayKeys(origin, p, key_ray)) clear(key_ray);
      OcTreeKey key;
      if (toKey(p.x(), p.y(), p.z(), key)) occupied_cells.insert(key);
      ++stats.hits;
    } else {
      const point3d end = origin + (p - origin).normalized() * static_cast<float>(max_range);
      if (keyMath().computeRayKeys(origin, end, key_ray)) {
        clear(key_ray);
        OcTreeKey key;
        if (toKey(end.x(), end.y(), end.z(), key)) free_cells.insert(key);
      }
      ++stats.free_rays;
    }
  }
  std::vector<KeyUpdate> updates;
  free_cells.forEach([&](const OcTreeKey& k) {
    if (!occupied_cells.contains(k)) updates.push_back(KeyUpdate{k, miss_log});
  });
  stats.free_voxels = updates.size();
  stats.occupied_voxels = occupied_cells.size();
  occupied_cells.forEach([&](const OcTreeKey& k) { updates.push_back(KeyUpdate{k, hit_log}); });
  commit(updates, stats);
  return stats;
}

}  // namespace octofuse
