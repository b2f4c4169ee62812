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

#include "octofuse/stopwatch.hpp"
#include "octofuse/occupancy_map.hpp"
#include "octofuse/parallel.hpp"
#include "octofuse/sharded_update.hpp"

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

float logOddsOfProbability(double p) { return static_cast<float>(std::log(p / (1.0 - p))); }

std::string text(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

point3d transformPoint(const Pose& pose, double x, double y, double z) {
  const double* r = pose.rotation;
  const double* t = pose.translation;
  return point3d(static_cast<float>(r[0] * x + r[1] * y + r[2] * z + t[0]),
                 static_cast<float>(r[3] * x + r[4] * y + r[5] * z + t[1]),
                 static_cast<float>(r[6] * x + r[7] * y + r[8] * z + t[2]));
}

bool finitePoint(const point3d& p) {
  return std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z());
}

void checkSigma(double sigma) {
  if (!(std::isfinite(sigma) && sigma > 0.0))
    throw InvalidArgument("sigma must be finite and > 0 for every measured pixel or beam, got " +
                          text(sigma));
}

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

void OccupancyMap::integrateRanged(const point3d& origin, const std::vector<RangedRay>& rays,
                                   UpdateModel update, InsertStats& stats) {
  const float hit_log = std::isnan(update.prob_hit) ? tree_->getProbHitLog()
                                                    : logOddsOfProbability(update.prob_hit);
  const float miss_log = std::isnan(update.prob_miss) ? tree_->getProbMissLog()
                                                      : logOddsOfProbability(update.prob_miss);
  const double res = tree_->getResolution();
  const std::size_t blocks = (rays.size() + kRayBlockRanged - 1) / kRayBlockRanged;
  const std::size_t n_threads = std::max<std::size_t>(1, std::min<std::size_t>(threads_, blocks));
  Stopwatch clock;
  std::vector<KeyValues> free_sets(n_threads), occupied_sets(n_threads);
  std::atomic<std::size_t> next_block{0};
  auto work = [&](std::size_t t) {
    KeyRay key_ray;
    KeyValues free_cells, occupied_cells;
    for (std::size_t b = next_block++; b < blocks; b = next_block++) {
      const std::size_t end = std::min(rays.size(), (b + 1) * kRayBlockRanged);
      for (std::size_t i = b * kRayBlockRanged; i < end; ++i) {
        const RangedRay& ray = rays[i];
        const point3d d = ray.end - origin;
        const double range = d.norm();
        const point3d dir = range > 0 ? d * static_cast<float>(1.0 / range) : d;
        if (tree_->computeRayKeys(origin, ray.end, key_ray)) {
          for (const OcTreeKey& key : key_ray) {
            float lo = miss_log;
            if (ray.hit) {
              const double exit = exitDistance(origin, dir, tree_->keyToCoord(key), res);
              lo = missWeight(ray.sigma, range, exit) * miss_log;
            }
            if (lo <= -kNegligible) keepMin(free_cells, packKey(key), lo);
          }
        }
        if (ray.hit) {
          OcTreeKey key;
          const float lo = hitWeight(ray.sigma, res) * hit_log;
          if (lo >= kNegligible && toKey(ray.end.x(), ray.end.y(), ray.end.z(), key))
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
  commit(updates, stats);
}

bool OccupancyMap::rangedRayFits(const point3d& origin, const point3d& end) const {
  // the exact path's check: the KeyRay buffer, the key range, a float length that neither
  // over- nor underflows
  return rayFits(origin, end);
}

template <typename T>
InsertStats OccupancyMap::insertDepthImageRanged(const T* depth, const float* sigma,
                                                 std::size_t height, std::size_t width,
                                                 double depth_scale, double fx, double fy,
                                                 double cx, double cy, const Pose& pose_in,
                                                 double min_range, double max_range,
                                                 std::size_t stride, bool discretize,
                                                 bool ray_range, UpdateModel update) {
  validateCamera(depth_scale, fx, fy, cx, cy, stride);
  validateRanges(min_range, max_range);
  const Pose pose = rigidPose(pose_in);
  const point3d origin = transformPoint(pose, 0, 0, 0);
  std::unique_lock lock(mutex_);
  OcTreeKey probe;
  if (!toKey(origin.x(), origin.y(), origin.z(), probe))
    throw InvalidArgument("pose puts the camera outside the map's key range");

  InsertStats stats;
  std::vector<RangedRay> rays;
  rays.reserve(((height + stride - 1) / stride) * ((width + stride - 1) / stride));
  for (std::size_t v = 0; v < height; v += stride) {
    for (std::size_t u = 0; u < width; u += stride) {
      double z = static_cast<double>(depth[v * width + u]) / depth_scale;
      if (!(z > 0.0)) {
        ++stats.no_information;
        continue;
      }
      if (ray_range) {
        // Euclidean ranges (OctoMap's convention): rays beyond max_range are cut below
        const double x = (static_cast<double>(u) - cx) * z / fx;
        const double y = (static_cast<double>(v) - cy) * z / fy;
        const double length = std::sqrt(x * x + y * y + z * z);
        if (length < min_range) {
          ++stats.no_information;
          continue;
        }
        const double s = sigma[v * width + u];
        checkSigma(s);
        const point3d end = transformPoint(pose, x, y, z);
        OcTreeKey key;
        if (!finitePoint(end) || !toKey(end.x(), end.y(), end.z(), key)) {
          ++stats.dropped;
          continue;
        }
        rays.push_back(RangedRay{end, static_cast<float>(s * length / z), true});
        continue;
      }
      if (z < min_range) {
        ++stats.no_information;
        continue;
      }
      const bool hit = z <= max_range;
      double s = 0.0;
      if (hit) {
        s = sigma[v * width + u];
        checkSigma(s);
      } else {
        z = max_range;
      }
      const double x = (static_cast<double>(u) - cx) * z / fx;
      const double y = (static_cast<double>(v) - cy) * z / fy;
      const point3d end = transformPoint(pose, x, y, z);
      OcTreeKey key;
      if (!finitePoint(end) || !toKey(end.x(), end.y(), end.z(), key)) {
        ++stats.dropped;
        continue;
      }
      // σ of the depth z, along the ray: the ray is |(x, y, z)| / z times longer
      const double along = s * std::sqrt(x * x + y * y + z * z) / z;
      rays.push_back(RangedRay{end, static_cast<float>(along), hit});
    }
  }
  if (discretize) {
    // computeDiscreteUpdate: one ray per end voxel (the first seen), ending at its centre
    FlatKeySet seen_hit, seen_free;
    std::size_t kept = 0;
    for (const RangedRay& ray : rays) {
      OcTreeKey key = tree_->coordToKey(ray.end);
      if ((ray.hit ? seen_hit : seen_free).insert(key))
        rays[kept++] = RangedRay{tree_->keyToCoord(key), ray.sigma, ray.hit};
    }
    rays.resize(kept);
  }
  std::size_t kept = 0;
  for (RangedRay ray : rays) {
    if (ray_range && (ray.end - origin).norm() > max_range) {  // as cutAtMaxRange
      ray.end = origin + (ray.end - origin).normalized() * static_cast<float>(max_range);
      ray.hit = false;
      ray.sigma = 0.0f;
    }
    if (!rangedRayFits(origin, ray.end)) {
      ++stats.dropped;
      continue;
    }
    ++(ray.hit ? stats.hits : stats.free_rays);
    rays[kept++] = ray;
  }
  rays.resize(kept);
  integrateRanged(origin, rays, update, stats);
  return stats;
}

template <typename T>
InsertStats OccupancyMap::insertScanRanged(const T* ranges, const float* sigma,
                                           const double* angles, std::size_t n,
                                           const Pose& pose_in, double min_range,
                                           double max_range, UpdateModel update) {
  validateRanges(min_range, max_range);
  const Pose pose = rigidPose(pose_in);
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(angles[i])) throw InvalidArgument("beam angles must be finite");
  const point3d origin = transformPoint(pose, 0, 0, 0);
  std::unique_lock lock(mutex_);
  OcTreeKey probe;
  if (!toKey(origin.x(), origin.y(), origin.z(), probe))
    throw InvalidArgument("pose puts the laser outside the map's key range");

  InsertStats stats;
  std::vector<RangedRay> rays;
  rays.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    double r = static_cast<double>(ranges[i]);
    if (!(r > 0.0) || r < min_range) {
      ++stats.no_information;
      continue;
    }
    const bool hit = r < max_range;
    double s = 0.0;
    if (hit) {
      s = sigma[i];
      checkSigma(s);
    } else {
      r = max_range;
    }
    const point3d end = transformPoint(pose, r * std::cos(angles[i]), r * std::sin(angles[i]), 0.0);
    OcTreeKey key;
    if (!toKey(end.x(), end.y(), end.z(), key) || !rangedRayFits(origin, end)) {
      ++stats.dropped;
      continue;
    }
    ++(hit ? stats.hits : stats.free_rays);
    rays.push_back(RangedRay{end, static_cast<float>(s), hit});
  }
  integrateRanged(origin, rays, update, stats);
  return stats;
}

#define OCTOFUSE_INSTANTIATE_RANGED(T)                                                        \
  template InsertStats OccupancyMap::insertDepthImageRanged<T>(                               \
      const T*, const float*, std::size_t, std::size_t, double, double, double, double,       \
      double, const Pose&, double, double, std::size_t, bool, bool, UpdateModel);
OCTOFUSE_INSTANTIATE_RANGED(float)
OCTOFUSE_INSTANTIATE_RANGED(double)
OCTOFUSE_INSTANTIATE_RANGED(std::uint16_t)
#undef OCTOFUSE_INSTANTIATE_RANGED
template InsertStats OccupancyMap::insertScanRanged<float>(const float*, const float*,
                                                           const double*, std::size_t,
                                                           const Pose&, double, double,
                                                           UpdateModel);
template InsertStats OccupancyMap::insertScanRanged<double>(const double*, const float*,
                                                            const double*, std::size_t,
                                                            const Pose&, double, double,
                                                            UpdateModel);

}  // namespace octofuse
