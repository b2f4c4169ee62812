#include "octofuse/occupancy_map.hpp"
#include "octofuse/flat_table.hpp"
#include "octofuse/transform.hpp"
#include "octofuse/parallel.hpp"
#include "octofuse/recent_keys.hpp"
#include "octofuse/sharded_update.hpp"
#include "octofuse/stopwatch.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cfloat>
#include <cstdlib>
#include <iomanip>
#include <limits>
#include <mutex>
#include <sstream>
#include <thread>
#include <unordered_set>

namespace octofuse {

namespace {

using octomap::KeyRay;
using octomap::OcTreeKey;
using octomap::point3d;

// OctoMap's KeyRay holds at most 100000 keys and writes past its end without a check
// in release builds; a ray visits at most |dkx| + |dky| + |dkz| + 1 keys.
constexpr long kMaxRayKeys = 100000 - 2;
// Rays are handed to threads in blocks: small enough to balance uneven ray lengths,
// large enough that neighbouring rays (sharing voxels) land in the same key set.
constexpr std::size_t kRayBlock = 2048;

float toLogOdds(double p) { return static_cast<float>(std::log(p / (1.0 - p))); }

bool isProbability(double p) { return std::isfinite(p) && p > 0.0 && p < 1.0; }

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

bool finite(const point3d& p) {
  return std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z());
}

}  // namespace

void validateRanges(double min_range, double max_range) {
  if (!std::isfinite(min_range) || min_range < 0.0)
    throw InvalidArgument("min_range must be finite and >= 0, got " + number(min_range));
  if (!std::isfinite(max_range) || max_range <= 0.0)
    throw InvalidArgument("max_range must be finite and > 0, got " + number(max_range));
  if (min_range >= max_range)
    throw InvalidArgument("min_range (" + number(min_range) + ") must be smaller than max_range (" +
                          number(max_range) + ")");
}

double rotationDeviation(const Pose& pose) {
  const double* r = pose.rotation;
  double sum = 0.0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      // (R^T R)_ij = column i . column j
      const double dot = r[i] * r[j] + r[3 + i] * r[3 + j] + r[6 + i] * r[6 + j];
      const double e = dot - (i == j ? 1.0 : 0.0);
      sum += e * e;
    }
  return std::sqrt(sum);
}

namespace {

double determinant(const double* r) {
  return r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
         r[2] * (r[3] * r[7] - r[4] * r[6]);
}

// The polar factor of a near-orthonormal matrix (the nearest rotation in the Frobenius
// norm, what an SVD gives as U V^T) by Newton's iteration R <- (R + R^-T) / 2, which
// converges quadratically from ||R^T R - I|| < 1.
void nearestRotation(double* r) {
  for (int iteration = 0; iteration < 20; ++iteration) {
    const double det = determinant(r);
    // R^-T = cofactor(R) / det
    const double cof[9] = {
        r[4] * r[8] - r[5] * r[7], r[5] * r[6] - r[3] * r[8], r[3] * r[7] - r[4] * r[6],
        r[2] * r[7] - r[1] * r[8], r[0] * r[8] - r[2] * r[6], r[1] * r[6] - r[0] * r[7],
        r[1] * r[5] - r[2] * r[4], r[2] * r[3] - r[0] * r[5], r[0] * r[4] - r[1] * r[3]};
    double change = 0.0;
    for (int k = 0; k < 9; ++k) {
      const double next = 0.5 * (r[k] + cof[k] / det);
      change = std::max(change, std::abs(next - r[k]));
      r[k] = next;
    }
    if (change < 1e-15) break;
  }
}

}  // namespace

Pose rigidPose(const Pose& pose) {
  for (double v : pose.rotation)
    if (!std::isfinite(v)) throw InvalidArgument("pose has non-finite entries");
  for (double v : pose.translation)
    if (!std::isfinite(v)) throw InvalidArgument("pose has non-finite entries");
  const double deviation = rotationDeviation(pose);
  if (!(deviation <= kRotationTolerance))
    throw InvalidArgument("pose is not rigid: its rotation block deviates from orthonormal by " +
                          number(deviation) + " (||R^T R - I||), more than the tolerance " +
                          number(kRotationTolerance));
  if (determinant(pose.rotation) < 0)
    throw InvalidArgument("pose is not rigid: its rotation block is a reflection (det < 0)");
  Pose out = pose;
  if (deviation > kRotationExact) nearestRotation(out.rotation);
  return out;
}

void validateCamera(double depth_scale, double fx, double fy, double cx, double cy,
                    std::size_t stride) {
  if (!std::isfinite(depth_scale) || depth_scale <= 0.0)
    throw InvalidArgument("depth_scale must be finite and > 0, got " + number(depth_scale));
  if (!std::isfinite(fx) || fx <= 0.0 || !std::isfinite(fy) || fy <= 0.0)
    throw InvalidArgument("fx and fy must be finite and > 0");
  if (!std::isfinite(cx) || !std::isfinite(cy)) throw InvalidArgument("cx and cy must be finite");
  if (stride < 1) throw InvalidArgument("stride must be >= 1");
}

void validateModel(const MapModel& m) {
  if (!isProbability(m.prob_hit))
    throw InvalidArgument("prob_hit must lie in (0, 1), got " + number(m.prob_hit));
  if (!isProbability(m.prob_miss))
    throw InvalidArgument("prob_miss must lie in (0, 1), got " + number(m.prob_miss));
  if (!isProbability(m.clamp_min))
    throw InvalidArgument("clamp_min must lie in (0, 1), got " + number(m.clamp_min));
  if (!isProbability(m.clamp_max))
    throw InvalidArgument("clamp_max must lie in (0, 1), got " + number(m.clamp_max));
  if (!isProbability(m.occupancy_threshold))
    throw InvalidArgument("occupancy_threshold must lie in (0, 1), got " +
                          number(m.occupancy_threshold));
  if (m.clamp_min >= m.clamp_max)
    throw InvalidArgument("clamp_min (" + number(m.clamp_min) + ") must be smaller than clamp_max (" +
                          number(m.clamp_max) + ")");
  // a threshold above clamp_max leaves nothing occupiable, one at or below clamp_min nothing
  // free: every voxel's log-odds stays within the clamps
  if (!(m.occupancy_threshold <= m.clamp_max))
    throw InvalidArgument("occupancy_threshold (" + number(m.occupancy_threshold) +
                          ") is above clamp_max (" + number(m.clamp_max) +
                          "): no voxel could ever be occupied");
  if (!(m.occupancy_threshold > m.clamp_min))
    throw InvalidArgument("occupancy_threshold (" + number(m.occupancy_threshold) +
                          ") is not above clamp_min (" + number(m.clamp_min) +
                          "): no voxel could ever be free");
  const std::pair<const char*, double> probabilities[] = {
      {"prob_hit", m.prob_hit},   {"prob_miss", m.prob_miss},
      {"clamp_min", m.clamp_min}, {"clamp_max", m.clamp_max},
      {"occupancy_threshold", m.occupancy_threshold}};
  for (const auto& [name, p] : probabilities) {
    const double lo = std::log(p / (1.0 - p));
    if (!(std::abs(lo) <= kMaxModelLogOdds))
      throw InvalidArgument(std::string(name) + " = " + number(p) + " has log-odds " + number(lo) +
                            ", outside [-" + number(kMaxModelLogOdds) + ", " +
                            number(kMaxModelLogOdds) + "] (OctoMap's .bt reader takes log-odds "
                            "-200 for an inner node)");
  }
}

void validateResolution(double resolution) {
  if (!std::isfinite(resolution) || resolution <= 0.0)
    throw InvalidArgument("resolution must be finite and > 0, got " + number(resolution));
  if (resolution < kMinResolution || resolution > kMaxResolution)
    throw InvalidArgument("resolution " + number(resolution) + " is outside [" +
                          number(kMinResolution) + ", " + number(kMaxResolution) +
                          "] m, the range OctoMap's float keys and rays handle");
}

int resolveThreads(int threads) {
  if (threads < 0) throw InvalidArgument("threads must be >= 1 (or 0 for all cores), got " +
                                         std::to_string(threads));
  if (threads == 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return std::min(threads, kMaxThreads);
}

OccupancyMap::OccupancyMap(double resolution, const MapModel& model, int threads, TreeKind kind)
    : kind_(kind), model_(model), threads_(resolveThreads(threads)) {
  validateResolution(resolution);
  validateModel(model);
  tree_ = std::make_unique<octomap::OcTree>(resolution);
  setKeyLimits();
  if (kind == TreeKind::kColor) color_ = std::make_unique<octomap::ColorOcTree>(resolution);
  if (kind == TreeKind::kStamped) stamped_ = std::make_unique<StampedTree>(resolution);
  applyModel();
}

OccupancyMap::~OccupancyMap() = default;

OccupancyMap::OccupancyMap(std::unique_ptr<octomap::OcTree> tree, const MapModel& model,
                           int threads)
    : tree_(std::move(tree)), model_(model), threads_(resolveThreads(threads)) {
  validateResolution(tree_->getResolution());
  setKeyLimits();
}

void OccupancyMap::setThreads(int threads) {
  std::unique_lock lock(mutex_);
  threads_ = resolveThreads(threads);
}

void OccupancyMap::applyModel() {
  forEachTree([&](auto& tree) {
    tree.setProbHit(model_.prob_hit);
    tree.setProbMiss(model_.prob_miss);
    tree.setClampingThresMin(model_.clamp_min);
    tree.setClampingThresMax(model_.clamp_max);
    tree.setOccupancyThres(model_.occupancy_threshold);
  });
}

void OccupancyMap::setKeyLimits() {
  // A coordinate c with |c| < (2^15 - 1) res has floor(c / res) in [-2^15 + 1, 2^15 - 2], and
  // so has its float (which moves it by at most 2^-24 |c|, far below a voxel): its key and
  // its float's key lie inside the key range, and OctoMap's int conversion is defined.
  key_factor_ = 1.0 / tree_->getResolution();
  key_safe_ = (kKeyOffset - 1) * tree_->getResolution();
}

bool OccupancyMap::toKeySlow(double x, double y, double z, OcTreeKey& key) const {
  // OctoMap computes (int) floor(c / resolution): keep |c / resolution| far below INT_MAX.
  const double limit = 2.0 * kKeyOffset * tree_->getResolution();
  if (!(std::abs(x) < limit && std::abs(y) < limit && std::abs(z) < limit)) return false;
  return tree_->coordToKeyChecked(x, y, z, key);
}

bool OccupancyMap::inKeyRangeSlow(const point3d& p) const {
  OcTreeKey key;
  return toKeySlow(p.x(), p.y(), p.z(), key);
}

bool OccupancyMap::floatPointSlow(double x, double y, double z, point3d& out) const {
  out = point3d(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
  if (inKeyRange(out)) return true;
  const double limit = 2.0 * kKeyOffset * tree_->getResolution();
  auto axisInRange = [&](double c) {
    octomap::key_type k;
    return std::abs(c) < limit && tree_->coordToKeyChecked(c, k);
  };
  const double in[3] = {x, y, z};
  for (int i = 0; i < 3; ++i)
    for (int step = 0; step < 2 && axisInRange(in[i]) && !axisInRange(out(i)); ++step)
      out(i) = std::nextafter(out(i), 0.0f);
  return inKeyRange(out);
}

bool OccupancyMap::rayFits(const point3d& origin, const point3d& end) const {
  // A ray visits at most |dx| + |dy| + |dz| (in voxels) + 1 keys; keep a margin of 4.
  const point3d d = end - origin;
  const double steps =
      (std::abs(d.x()) + std::abs(d.y()) + std::abs(d.z())) / tree_->getResolution() + 4.0;
  if (!(steps < static_cast<double>(kMaxRayKeys))) return false;
  // computeRayKeys divides by the ray's length, computed in float (Vector3::norm squares in
  // float): a length that underflows (points a few float steps apart across a voxel border
  // near the origin) gives infinite or NaN directions and a ray that never ends. Such a ray
  // crosses at most a voxel border; OctoMap cannot trace it.
  if (!inKeyRange(end)) return false;  // computeRayKeys would refuse it, with a warning
  const float length = static_cast<float>(d.norm());
  return std::isfinite(length) && (length >= FLT_MIN || origin == end ||
                                   tree_->coordToKey(origin) == tree_->coordToKey(end));
}

// OctoMap's computeDiscreteUpdate: one ray per end voxel (the first seen, hits and rays
// without return apart), ending at the voxel's centre. Which ray of a voxel comes first does
// not matter (it ends at the centre either way), so the de-duplication runs on several
// threads; rays keep their order, so neighbouring rays stay neighbours (the key cache in
// integrate() relies on it). The one discretize of every insertion.
template <typename Source>
std::vector<OccupancyMap::Ray> OccupancyMap::discretizedRays(std::size_t n, Source source,
                                                             std::size_t& dropped) const {
  struct First {
    OcTreeKey key;
    bool hit;
  };
  const std::size_t parts =
      std::max<std::size_t>(1, std::min<std::size_t>(threads_, n / 65536 + 1));
  std::vector<FlatKeySet> hit_keys(parts), free_keys(parts);
  std::vector<std::vector<First>> firsts(parts);
  std::vector<std::size_t> part_dropped(parts, 0);
  auto dedupe = [&](std::size_t part) {
    // local containers: the shared vectors' elements sit on one cache line
    FlatKeySet hits, frees;
    std::vector<First> order;
    RecentKeys recent;  // neighbouring rays share voxels: most never reach a set
    std::size_t local_dropped = 0;
    const std::size_t begin = n * part / parts, end = n * (part + 1) / parts;
    for (std::size_t i = begin; i < end; ++i) {
      Ray ray;
      if (!source(i, ray)) {
        ++local_dropped;
        continue;
      }
      OcTreeKey key;
      if (!toKey(ray.end.x(), ray.end.y(), ray.end.z(), key)) {  // (sources check the range)
        ++local_dropped;
        continue;
      }
      // one cache for both kinds: a ray without return's key is cached with a bit flipped
      OcTreeKey tagged = key;
      if (!ray.hit) tagged[1] ^= 0x8000;
      if (recent.seen(tagged)) continue;
      if ((ray.hit ? hits : frees).insert(key)) order.push_back(First{key, ray.hit});
    }
    hit_keys[part] = std::move(hits);
    free_keys[part] = std::move(frees);
    firsts[part] = std::move(order);
    part_dropped[part] = local_dropped;
  };
  runParallel(parts, dedupe);
  std::vector<Ray> rays;
  for (std::size_t t = 0; t < parts; ++t) {
    dropped += part_dropped[t];
    for (const First& f : firsts[t]) {
      bool earlier = false;
      for (std::size_t s = 0; s < t && !earlier; ++s)
        earlier = (f.hit ? hit_keys[s] : free_keys[s]).contains(f.key);
      if (!earlier) rays.push_back(Ray{tree_->keyToCoord(f.key), f.hit});
    }
  }
  return rays;
}

// OctoMap's computeUpdate + update loop, with the key sets built on several threads.
// The resulting tree does not depend on the order of the per-key updates (each key is
// updated once, pruning and inner values depend only on the final leaves), so it is
// byte-identical to OctoMap's single-threaded insertPointCloud.
void OccupancyMap::integrate(const point3d& origin, const std::vector<Ray>& rays,
                             UpdateModel update, InsertStats& stats) {
  const float hit_log = std::isnan(update.prob_hit) ? tree_->getProbHitLog()
                                                    : toLogOdds(update.prob_hit);
  const float miss_log = std::isnan(update.prob_miss) ? tree_->getProbMissLog()
                                                      : toLogOdds(update.prob_miss);
  const std::size_t blocks = (rays.size() + kRayBlock - 1) / kRayBlock;
  const std::size_t n_threads = std::max<std::size_t>(1, std::min<std::size_t>(threads_, blocks));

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
        if (tree_->computeRayKeys(origin, ray.end, key_ray)) {
          for (const OcTreeKey& key : key_ray)
            if (!recent.seen(key)) free_cells.insert(key);
        }
        if (ray.hit) {
          OcTreeKey key;
          if (toKey(ray.end.x(), ray.end.y(), ray.end.z(), key)) occupied_cells.insert(key);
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
  std::vector<KeyUpdate> updates = freeUpdates(free_sets, occupied, miss_log, threads_);
  stats.free_voxels = updates.size();
  occupied.forEach([&](const OcTreeKey& key) { updates.push_back(KeyUpdate{key, hit_log}); });
  stats.partition_ms += clock.lap();
  commit(updates, stats);
}

// insertPointCloud's maxrange rule (a ray longer than max_range, Euclidean, is cut there and
// only clears), then drops rays too long to trace and counts hits and free rays.
void OccupancyMap::cutAtMaxRange(const point3d& origin, double max_range, std::vector<Ray>& rays,
                                 InsertStats& stats) const {
  std::size_t kept = 0;
  for (Ray ray : rays) {
    if (max_range > 0.0 && (ray.end - origin).norm() > max_range) {
      ray.end = origin + (ray.end - origin).normalized() * static_cast<float>(max_range);
      ray.hit = false;
    }
    if (!rayFits(origin, ray.end)) {
      ++stats.dropped;
      continue;
    }
    ++(ray.hit ? stats.hits : stats.free_rays);
    rays[kept++] = ray;
  }
  rays.resize(kept);
}

template <typename T>
InsertStats OccupancyMap::insertPointCloud(const T* xyz, std::size_t n, const double origin_in[3],
                                           double max_range, bool discretize, UpdateModel update) {
  if (std::isnan(max_range)) throw InvalidArgument("max_range must not be NaN");
  std::unique_lock lock(mutex_);
  point3d origin;
  if (!floatPoint(origin_in[0], origin_in[1], origin_in[2], origin))
    throw InvalidArgument("origin must be finite and inside the map's key range (+-" +
                          number(kKeyOffset * tree_->getResolution()) + " m)");

  InsertStats stats;
  std::vector<Ray> rays;
  auto point = [&](std::size_t i, Ray& ray) {
    ray.hit = true;
    return floatPoint(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], ray.end);
  };
  if (discretize) {
    rays = discretizedRays(n, point, stats.dropped);
  } else {
    rays.reserve(n);
    for (std::size_t i = 0; i < n; ++i) {
      Ray ray;
      if (point(i, ray))
        rays.push_back(ray);
      else
        ++stats.dropped;
    }
  }
  cutAtMaxRange(origin, max_range, rays, stats);
  integrate(origin, rays, update, stats);
  return stats;
}

template <typename T>
InsertStats OccupancyMap::insertDepthImage(const T* depth, std::size_t height, std::size_t width,
                                           double depth_scale, double fx, double fy, double cx,
                                           double cy, const Pose& pose_in, double min_range,
                                           double max_range, std::size_t stride, bool discretize,
                                           bool ray_range, UpdateModel update) {
  validateCamera(depth_scale, fx, fy, cx, cy, stride);
  validateRanges(min_range, max_range);
  const Pose pose = rigidPose(pose_in);
  std::unique_lock lock(mutex_);
  point3d origin;
  if (!floatPoint(pose.translation[0], pose.translation[1], pose.translation[2], origin))
    throw InvalidArgument("pose puts the camera outside the map's key range (+-" +
                          number(kKeyOffset * tree_->getResolution()) + " m)");

  InsertStats stats;
  std::vector<Ray> rays;
  rays.reserve(((height + stride - 1) / stride) * ((width + stride - 1) / stride));
  for (std::size_t v = 0; v < height; v += stride) {
    const T* row = depth + v * width;
    for (std::size_t u = 0; u < width; u += stride) {
      double z = static_cast<double>(row[u]) / depth_scale;
      if (!(z > 0.0)) {  // 0, NaN, negative: no information
        ++stats.no_information;
        continue;
      }
      if (ray_range) {
        // OctoMap's convention: the ranges are Euclidean, and max_range is applied to the
        // back-projected cloud exactly as insertPointCloud applies its maxrange
        const double x = (static_cast<double>(u) - cx) * z / fx;
        const double y = (static_cast<double>(v) - cy) * z / fy;
        if (std::sqrt(x * x + y * y + z * z) < min_range) {
          ++stats.no_information;
          continue;
        }
        const Point e = transform(pose, x, y, z);
        point3d end;
        if (!floatPoint(e.x, e.y, e.z, end)) {
          ++stats.dropped;
          continue;
        }
        rays.push_back(Ray{end, true});
        continue;
      }
      if (z < min_range) {  // too close: no information
        ++stats.no_information;
        continue;
      }
      const bool hit = z <= max_range;
      if (!hit) z = max_range;
      const double x = (static_cast<double>(u) - cx) * z / fx;
      const double y = (static_cast<double>(v) - cy) * z / fy;
      const Point e = transform(pose, x, y, z);
      point3d end;
      if (!floatPoint(e.x, e.y, e.z, end)) {
        ++stats.dropped;
        continue;
      }
      rays.push_back(Ray{end, hit});
    }
  }
  if (discretize) {
    std::size_t none = 0;  // every ray here is valid
    rays = discretizedRays(rays.size(), [&](std::size_t i, Ray& ray) {
      ray = rays[i];
      return true;
    }, none);
  }
  // depth mode has cut its rays at depth max_range already: no Euclidean cut
  cutAtMaxRange(origin, ray_range ? max_range : -1.0, rays, stats);
  integrate(origin, rays, update, stats);
  return stats;
}

template <typename T>
InsertStats OccupancyMap::insertScan(const T* ranges, const double* angles, std::size_t n,
                                     const Pose& pose_in, double min_range, double max_range,
                                     UpdateModel update) {
  validateRanges(min_range, max_range);
  const Pose pose = rigidPose(pose_in);
  for (std::size_t i = 0; i < n; ++i)
    if (!std::isfinite(angles[i])) throw InvalidArgument("beam angles must be finite");
  std::unique_lock lock(mutex_);
  point3d origin;
  if (!floatPoint(pose.translation[0], pose.translation[1], pose.translation[2], origin))
    throw InvalidArgument("pose puts the laser outside the map's key range (+-" +
                          number(kKeyOffset * tree_->getResolution()) + " m)");

  InsertStats stats;
  std::vector<Ray> rays;
  rays.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    double r = static_cast<double>(ranges[i]);
    if (!(r > 0.0) || r < min_range) {  // NaN, 0, negative (-inf), too close
      ++stats.no_information;
      continue;
    }
    const bool hit = r < max_range;  // +inf and >= max_range: no return
    if (!hit) r = max_range;
    const Point e = transform(pose, r * std::cos(angles[i]), r * std::sin(angles[i]), 0.0);
    point3d end;
    if (!floatPoint(e.x, e.y, e.z, end) || !rayFits(origin, end)) {
      ++stats.dropped;
      continue;
    }
    ++(hit ? stats.hits : stats.free_rays);
    rays.push_back(Ray{end, hit});
  }
  integrate(origin, rays, update, stats);
  return stats;
}

std::size_t OccupancyMap::updateVoxels(const double* xyz, std::size_t n, const float* log_odds,
                                       bool set) {
  std::unique_lock lock(mutex_);
  std::size_t updated = 0;
  if (stamped_) stamped_->stamp = currentStamp();
  beginNativeTracking();
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    if (!std::isfinite(log_odds[i]) || !toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key))
      continue;
    forEachTree([&](auto& tree) {
      if (set)
        tree.setNodeValue(key, log_odds[i], false);
      else
        tree.updateNode(key, log_odds[i], false);
    });
    markUpdated(key);
    ++updated;
  }
  endNativeTracking();
  return updated;
}

// Calls visit(i, node) for every point, node == nullptr where the map knows nothing.
template <typename Visit>
void OccupancyMap::forEachNode(const double* xyz, std::size_t n, Visit visit) const {
  std::shared_lock lock(mutex_);
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    const octomap::OcTreeNode* node = nullptr;
    if (toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key)) node = tree_->search(key);
    visit(i, node);
  }
}

void OccupancyMap::occupancy(const double* xyz, std::size_t n, double* out) const {
  forEachNode(xyz, n, [&](std::size_t i, const octomap::OcTreeNode* node) {
    out[i] = node ? node->getOccupancy() : std::nan("");
  });
}

void OccupancyMap::logOdds(const double* xyz, std::size_t n, float* out) const {
  forEachNode(xyz, n, [&](std::size_t i, const octomap::OcTreeNode* node) {
    out[i] = node ? node->getLogOdds() : std::nanf("");
  });
}

void OccupancyMap::classify(const double* xyz, std::size_t n, std::int8_t* out) const {
  forEachNode(xyz, n, [&](std::size_t i, const octomap::OcTreeNode* node) {
    out[i] = node ? (tree_->isNodeOccupied(node) ? 1 : 0) : -1;
  });
}

void OccupancyMap::castRays(const double* origins, const double* directions, std::size_t n,
                            double max_range, bool ignore_unknown, std::uint8_t* out_hit,
                            double* out_end) const {
  std::shared_lock lock(mutex_);
  for (std::size_t i = 0; i < n; ++i) {
    point3d end(0, 0, 0);
    bool hit = false;
    // the direction is normalised in double: in float its squared length over- or
    // underflows for components above ~1.8e19 or below ~1e-22
    const double* dd = directions + 3 * i;
    const double scale = std::max({std::abs(dd[0]), std::abs(dd[1]), std::abs(dd[2])});
    point3d o;
    if (std::isfinite(scale) && scale > 0.0 &&
        floatPoint(origins[3 * i], origins[3 * i + 1], origins[3 * i + 2], o)) {
      const double u[3] = {dd[0] / scale, dd[1] / scale, dd[2] / scale};
      const double len = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
      const point3d d(static_cast<float>(u[0] / len), static_cast<float>(u[1] / len),
                      static_cast<float>(u[2] / len));
      hit = castRayQuiet(o, d, end, ignore_unknown, max_range);
    }
    out_hit[i] = hit ? 1 : 0;
    out_end[3 * i] = end.x();
    out_end[3 * i + 1] = end.y();
    out_end[3 * i + 2] = end.z();
  }
}

// OccupancyOcTreeBase::castRay (OctoMap 1.9.7) without its OCTOMAP_WARNING/ERROR output:
// the same steps and arithmetic. The caller has checked the origin and the direction.
bool OccupancyMap::castRayQuiet(const point3d& origin, const point3d& direction_in,
                                point3d& end, bool ignore_unknown, double max_range) const {
  OcTreeKey current_key;
  if (!tree_->coordToKeyChecked(origin, current_key)) return false;
  const octomap::OcTreeNode* starting_node = tree_->search(current_key);
  if (starting_node) {
    if (tree_->isNodeOccupied(starting_node)) {
      end = tree_->keyToCoord(current_key);
      return true;
    }
  } else if (!ignore_unknown) {
    end = tree_->keyToCoord(current_key);
    return false;
  }
  const point3d direction = direction_in.normalized();
  const bool max_range_set = max_range > 0.0;
  const double resolution = tree_->getResolution();
  int step[3];
  double t_max[3], t_delta[3];
  for (unsigned i = 0; i < 3; ++i) {
    step[i] = direction(i) > 0.0 ? 1 : direction(i) < 0.0 ? -1 : 0;
    if (step[i] != 0) {
      double voxel_border = tree_->keyToCoord(current_key[i]);
      voxel_border += double(step[i] * resolution * 0.5);
      t_max[i] = (voxel_border - origin(i)) / direction(i);
      t_delta[i] = resolution / std::fabs(direction(i));
    } else {
      t_max[i] = std::numeric_limits<double>::max();
      t_delta[i] = std::numeric_limits<double>::max();
    }
  }
  if (step[0] == 0 && step[1] == 0 && step[2] == 0) return false;
  const double max_range_sq = max_range * max_range;
  const unsigned key_max = 2 * kKeyOffset - 1;
  while (true) {
    unsigned dim;
    if (t_max[0] < t_max[1])
      dim = t_max[0] < t_max[2] ? 0 : 2;
    else
      dim = t_max[1] < t_max[2] ? 1 : 2;
    if ((step[dim] < 0 && current_key[dim] == 0) || (step[dim] > 0 && current_key[dim] == key_max)) {
      end = tree_->keyToCoord(current_key);  // the key range's border
      return false;
    }
    current_key[dim] += step[dim];
    t_max[dim] += t_delta[dim];
    end = tree_->keyToCoord(current_key);
    if (max_range_set) {
      double dist_sq = 0.0;
      for (unsigned j = 0; j < 3; ++j) dist_sq += (end(j) - origin(j)) * (end(j) - origin(j));
      if (dist_sq > max_range_sq) return false;
    }
    const octomap::OcTreeNode* node = tree_->search(current_key);
    if (node) {
      if (tree_->isNodeOccupied(node)) return true;
    } else if (!ignore_unknown) {
      return false;
    }
  }
}

double OccupancyMap::leafCount(LeafFilter filter, bool expand) const {
  std::shared_lock lock(mutex_);
  double count = 0.0;
  const unsigned depth = tree_->getTreeDepth();
  for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it) {
    const bool occupied = tree_->isNodeOccupied(*it);
    if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
      continue;
    count += expand ? std::ldexp(1.0, 3 * static_cast<int>(depth - it.getDepth())) : 1.0;
  }
  return count;
}

Leaves OccupancyMap::leaves(LeafFilter filter, bool expand, double max_voxels) const {
  if (expand) {
    const double count = leafCount(filter, true);
    if (!(count <= max_voxels)) {
      std::ostringstream msg;
      msg << std::setprecision(3) << "expanding the leaves gives " << count
          << " voxels of the finest resolution (about " << count * 36 / 1e9
          << " GB), more than the limit of " << std::setprecision(15) << max_voxels
          << "; take the pruned leaves (expand=False) or raise max_voxels";
      throw InvalidArgument(msg.str());
    }
  }
  std::shared_lock lock(mutex_);
  Leaves out;
  const double res = tree_->getResolution();
  for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it) {
    const bool occupied = tree_->isNodeOccupied(*it);
    if ((filter == LeafFilter::kOccupied && !occupied) || (filter == LeafFilter::kFree && occupied))
      continue;
    const point3d c = it.getCoordinate();
    const double size = it.getSize();
    const float lo = it->getLogOdds();
    if (!expand || it.getDepth() == tree_->getTreeDepth()) {
      out.centers.insert(out.centers.end(), {c.x(), c.y(), c.z()});
      out.sizes.push_back(size);
      out.log_odds.push_back(lo);
      continue;
    }
    const int cells = 1 << (tree_->getTreeDepth() - it.getDepth());
    const double lo_corner[3] = {c.x() - size / 2, c.y() - size / 2, c.z() - size / 2};
    for (int i = 0; i < cells; ++i)
      for (int j = 0; j < cells; ++j)
        for (int k = 0; k < cells; ++k) {
          out.centers.insert(out.centers.end(), {lo_corner[0] + (i + 0.5) * res,
                                                 lo_corner[1] + (j + 0.5) * res,
                                                 lo_corner[2] + (k + 0.5) * res});
          out.sizes.push_back(res);
          out.log_odds.push_back(lo);
        }
  }
  return out;
}

bool OccupancyMap::bounds(double out_min[3], double out_max[3]) const {
  std::shared_lock lock(mutex_);
  if (tree_->size() == 0) return false;
  tree_->getMetricMin(out_min[0], out_min[1], out_min[2]);
  tree_->getMetricMax(out_max[0], out_max[1], out_max[2]);
  return true;
}

TreeStats OccupancyMap::stats() const {
  std::shared_lock lock(mutex_);
  TreeStats s;
  s.resolution = tree_->getResolution();
  s.nodes = tree_->size();
  s.memory_bytes = tree_->memoryUsage();
  for (auto it = tree_->begin_leafs(), end = tree_->end_leafs(); it != end; ++it) {
    const double size = it.getSize();
    ++s.leaves;
    if (tree_->isNodeOccupied(*it)) {
      ++s.occupied_leaves;
      s.occupied_volume += size * size * size;
    } else {
      ++s.free_leaves;
      s.free_volume += size * size * size;
    }
  }
  return s;
}

void OccupancyMap::commit(std::vector<KeyUpdate>& updates, InsertStats& stats) {
  limitToInsertBox(updates, stats);  // issue 16: bbx-limited insertion (regions.cpp)
  if (recording_) {
    recorded_.push_back(std::move(updates));
    return;
  }
  if (kind_ != TreeKind::kPlain || track_changes_ || track_updates_) return commitExtras(updates);
  UpdateTimes times;
  applyUpdates(*tree_, updates, threads_, &times);
  stats.partition_ms += times.partition_ms;
  stats.update_ms += times.update_ms;
  stats.compose_ms += times.compose_ms;
}

void OccupancyMap::startRecording() {
  std::unique_lock lock(mutex_);
  if (kind_ != TreeKind::kPlain)
    throw InvalidArgument("update sets are recorded for plain maps only (not colour or stamped)");
  recording_ = true;
}

std::vector<std::vector<KeyUpdate>> OccupancyMap::takeRecorded() {
  std::unique_lock lock(mutex_);
  recording_ = false;
  return std::move(recorded_);
}

std::size_t OccupancyMap::applyUpdateSet(std::vector<KeyUpdate>& updates) {
  std::unique_lock lock(mutex_);
  if (kind_ != TreeKind::kPlain || track_changes_ || track_updates_)
    commitExtras(updates);
  else
    applyUpdates(*tree_, updates, threads_);
  return updates.size();
}

std::unique_ptr<OccupancyMap> OccupancyMap::compose(const std::vector<OccupancyMap*>& parts,
                                                    unsigned shard_levels, int threads) {
  if (parts.empty()) throw InvalidArgument("compose: no maps given");
  const OccupancyMap& first = *parts.front();
  for (const OccupancyMap* part : parts) {
    if (part->kind_ != TreeKind::kPlain)
      throw InvalidArgument("compose: plain maps only (not colour or stamped)");
    const MapModel& a = part->model_;
    const MapModel& b = first.model_;
    if (part->resolution() != first.resolution() || a.clamp_min != b.clamp_min ||
        a.clamp_max != b.clamp_max || a.occupancy_threshold != b.occupancy_threshold ||
        a.prob_hit != b.prob_hit || a.prob_miss != b.prob_miss)
      throw InvalidArgument("compose: the maps differ in resolution or model");
  }
  for (std::size_t i = 0; i < parts.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (parts[i] == parts[j]) throw InvalidArgument("compose: a map is given twice");
  std::unique_ptr<OccupancyMap> out(new OccupancyMap(first.resolution(), first.model_, threads));
  std::vector<std::unique_lock<std::shared_mutex>> locks;
  std::vector<octomap::OcTree*> trees;
  for (OccupancyMap* part : parts) {
    locks.emplace_back(part->mutex_);
    trees.push_back(part->tree_.get());
  }
  try {
    composeShards(trees, shard_levels, *out->tree_);
  } catch (const std::logic_error& e) {
    throw InvalidArgument(std::string("compose: ") + e.what() +
                          " (the maps must hold disjoint shards)");
  }
  return out;
}

void OccupancyMap::clear() {
  std::unique_lock lock(mutex_);
  forEachTree([](auto& tree) { tree.clear(); });
}

std::string OccupancyMap::binaryBytes() const {
  std::shared_lock lock(mutex_);
  // writeBinary thresholds and prunes the tree it is called on: do that to a copy. The
  // header is written here because the library's writeBinaryConst prints to stderr; the
  // tests compare these bytes with the library's own writeBinary.
  octomap::OcTree copy(*tree_);
  lock.unlock();
  copy.toMaxLikelihood();
  copy.prune();
  std::ostringstream out;
  out << "# Octomap OcTree binary file\n"
      << "# (feel free to add / change comments, but leave the first line as it is!)\n#\n"
      << "id " << copy.getTreeType() << "\n"
      << "size " << copy.size() << "\n"
      << "res " << copy.getResolution() << "\n"
      << "data\n";
  copy.writeBinaryData(out);
  return out.str();
}

std::string OccupancyMap::fullBytes() const {
  std::ostringstream out;
  if (color_) {
    // What a ColorOcTree user writes: updateInnerOccupancy() first, which gives inner nodes
    // their children's average colour. Done in place under the exclusive lock (OctoMap's copy
    // constructor slices ColorOcTreeNode children): inner nodes' colours are read by nothing
    // else, and their occupancy is already the max of their children.
    // (ColorOcTree's updateInnerOccupancy, unlike OcTree's, does not check for an empty tree)
    std::unique_lock lock(mutex_);
    if (color_->getRoot() != nullptr) color_->updateInnerOccupancy();
    color_->write(out);
    return out.str();
  }
  std::shared_lock lock(mutex_);
  if (stamped_) {
    stamped_->write(out);
  } else {
    tree_->write(out);
  }
  return out.str();
}

std::unique_ptr<OccupancyMap> OccupancyMap::fromBytes(const std::string& data,
                                                      const MapModel& model, int threads) {
  validateModel(model);
  TreeFile file = readTreeFile(data, model);
  std::unique_ptr<OccupancyMap> map(new OccupancyMap(std::move(file.plain), model, threads));
  if (file.color) map->kind_ = TreeKind::kColor;
  if (file.stamped) map->kind_ = TreeKind::kStamped;
  map->color_ = std::move(file.color);
  map->stamped_ = std::move(file.stamped);
  return map;
}

#define OCTOFUSE_INSTANTIATE(T)                                                               \
  template InsertStats OccupancyMap::insertPointCloud<T>(const T*, std::size_t, const double*, \
                                                         double, bool, UpdateModel);         \
  template InsertStats OccupancyMap::insertScan<T>(const T*, const double*, std::size_t,      \
                                                   const Pose&, double, double, UpdateModel);
OCTOFUSE_INSTANTIATE(float)
OCTOFUSE_INSTANTIATE(double)
#undef OCTOFUSE_INSTANTIATE

#define OCTOFUSE_INSTANTIATE_DEPTH(T)                                                          \
  template InsertStats OccupancyMap::insertDepthImage<T>(                                      \
      const T*, std::size_t, std::size_t, double, double, double, double, double, const Pose&, \
      double, double, std::size_t, bool, bool, UpdateModel);
OCTOFUSE_INSTANTIATE_DEPTH(float)
OCTOFUSE_INSTANTIATE_DEPTH(double)
OCTOFUSE_INSTANTIATE_DEPTH(std::uint16_t)
#undef OCTOFUSE_INSTANTIATE_DEPTH

}  // namespace octofuse
