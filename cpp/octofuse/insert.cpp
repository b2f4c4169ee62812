// The map's inserts: each validates its input once, takes its sensor's ray source (stage 1),
// then the same stages 2 and 3 for every sensor kind: the integrator of the insert's
// measurement model, and commit() into the map's trees (plain, colour or stamped).
#include "octofuse/occupancy_map.hpp"
#include "octofuse/util/stopwatch.hpp"

#include <cmath>
#include <mutex>
#include <sstream>

namespace octofuse {

namespace {

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

float logOddsOfProbability(double p) { return static_cast<float>(std::log(p / (1.0 - p))); }

// Hands a colour batch to commit() for the duration of one insert call on this thread.
class ScopedColors {
 public:
  ScopedColors(ColorBatch*& slot, ColorBatch* batch) : slot_(slot) { slot_ = batch; }
  ~ScopedColors() { slot_ = nullptr; }
  ScopedColors(const ScopedColors&) = delete;
  ScopedColors& operator=(const ScopedColors&) = delete;

 private:
  ColorBatch*& slot_;
};

void addCounts(InsertStats& to, const InsertStats& from) {
  to.hits += from.hits;
  to.free_rays += from.free_rays;
  to.no_information += from.no_information;
  to.dropped += from.dropped;
}

}  // namespace

void OccupancyMap::validateOptions(const InsertOptions& o, bool needs_max_range) const {
  for (const auto& [name, p] : {std::pair{"prob_hit", o.prob_hit}, {"prob_miss", o.prob_miss}}) {
    if (!p) continue;
    if (!(std::isfinite(*p) && *p > 0.0 && *p < 1.0))
      throw InvalidArgument(std::string(name) + " must lie in (0, 1), got " + number(*p));
    if (!(std::abs(std::log(*p / (1.0 - *p))) <= kMaxModelLogOdds))
      throw InvalidArgument(std::string(name) + " = " + number(*p) + " has log-odds beyond +-" +
                            number(kMaxModelLogOdds));
  }
  if (!(std::isfinite(o.min_range) && o.min_range >= 0.0))
    throw InvalidArgument("min_range must be finite and >= 0, got " + number(o.min_range));
  if (needs_max_range) {
    if (!o.max_range) throw InvalidArgument("max_range is required");
    validateRanges(o.min_range, *o.max_range);
  } else if (o.max_range && !(*o.max_range > 0.0)) {
    throw InvalidArgument("max_range must be > 0 (or not given: unlimited), got " +
                          number(*o.max_range));
  }
  if (o.stride < 1) throw InvalidArgument("stride must be >= 1");
}

LogOddsModel OccupancyMap::logOddsOf(const InsertOptions& o) const {
  return LogOddsModel{o.prob_hit ? logOddsOfProbability(*o.prob_hit) : occupancyTree().getProbHitLog(),
                      o.prob_miss ? logOddsOfProbability(*o.prob_miss) : occupancyTree().getProbMissLog()};
}

InsertStats OccupancyMap::integrateAndCommit(RaySet& set, const InsertOptions& options) {
  // (a colour map's colours came with the rays: set.colors, for commit() to integrate as a
  // ColorOcTree user does after insertPointCloud)
  InsertStats stats;
  finishRays(space_, set, options.discretize, threads_);
  std::vector<KeyUpdate> updates =
      set.sigma.empty() ? integrateConstant(space_, set, logOddsOf(options), threads_, stats)
                        : integrateRanged(space_, set, logOddsOf(options), threads_, stats);
  addCounts(stats, set.stats);
  ScopedColors scope(pending_colors_, set.colors.rgb() ? &set.colors : nullptr);
  commit(updates, stats);
  return stats;
}

template <typename T>
InsertStats OccupancyMap::insertPointCloud(const T* xyz, std::size_t n, const double origin[3],
                                           const InsertOptions& options,
                                           const InsertExtras& extras) {
  validateOptions(options, false);
  if (extras.rgb && !color_) throw InvalidArgument("colours need a colour map (color=True)");
  std::unique_lock lock(mutex_);
  RaySet set = cloudRays(space_, xyz, n, origin, options, extras, threads_);
  return integrateAndCommit(set, options);
}

template <typename T>
InsertStats OccupancyMap::insertDepthImage(const T* depth, std::size_t height, std::size_t width,
                                           const PinholeCamera& camera, const Pose& pose_in,
                                           const InsertOptions& options,
                                           const InsertExtras& extras) {
  validateOptions(options, true);
  validateCamera(camera.depth_scale, camera.fx, camera.fy, camera.cx, camera.cy, options.stride);
  if (extras.rgb && !color_) throw InvalidArgument("colours need a colour map (color=True)");
  const Pose pose = rigidPose(pose_in);
  std::unique_lock lock(mutex_);
  if (options.method == Method::kProjective && !extras.sigma) {
    Stopwatch clock;
    InsertStats stats;
    ColorBatch batch(extras.rgb);  // the hits' colours, as the exact path's rays give them
    std::optional<std::vector<KeyUpdate>> updates =
        integrateProjective(space_, depth, height, width, camera, pose, options,
                            logOddsOf(options), threads_, stats, extras.rgb ? &batch : nullptr);
    if (updates) {
      stats.projected = true;
      ScopedColors scope(pending_colors_, extras.rgb ? &batch : nullptr);
      commit(*updates, stats);
      return stats;
    }
  }
  // (a projective frame that traces its rays instead does so without discretize, which the
  // projective method does not take)
  InsertOptions traced = options;
  if (options.method == Method::kProjective) traced.discretize = false;
  RaySet set =
      depthRays(space_, depth, height, width, camera, pose, traced, extras, threads_);
  return integrateAndCommit(set, traced);
}

template <typename T>
InsertStats OccupancyMap::insertScan(const T* ranges, const BeamLayout& layout,
                                     const Pose& pose_in, const InsertOptions& options,
                                     const InsertExtras& extras) {
  validateOptions(options, true);
  if (extras.rgb) throw InvalidArgument("scans carry no colours");
  for (double a : layout.azimuth)
    if (!std::isfinite(a)) throw InvalidArgument("beam angles must be finite");
  for (double e : layout.elevation)
    if (!std::isfinite(e)) throw InvalidArgument("beam elevations must be finite");
  for (double d : layout.directions)
    if (!std::isfinite(d)) throw InvalidArgument("beam directions must be finite");
  if (layout.directions.size() % 3 != 0)
    throw InvalidArgument("beam directions must be 3 per beam");
  const Pose pose = rigidPose(pose_in);
  std::unique_lock lock(mutex_);
  RaySet set = scanRays(space_, ranges, layout, pose, options, extras.sigma);
  if (options.method == Method::kProjective && !extras.sigma) {
    // (as for depth images, the projective method does not take discretize, and a sweep
    // that traces its rays instead does so without it)
    finishRays(space_, set, false, threads_);
    InsertStats stats;
    std::optional<std::vector<KeyUpdate>> updates = integrateScanProjective(
        space_, set, layout, pose, logOddsOf(options), threads_, stats);
    if (updates) {
      stats.projected = true;
    } else {
      stats = InsertStats();
      updates = integrateConstant(space_, set, logOddsOf(options), threads_, stats);
    }
    addCounts(stats, set.stats);
    commit(*updates, stats);
    return stats;
  }
  return integrateAndCommit(set, options);
}

template <typename T>
std::vector<float> OccupancyMap::scanEnds(const T* ranges, const BeamLayout& layout,
                                          const Pose& pose_in, const InsertOptions& options,
                                          std::vector<std::uint8_t>& hits) const {
  validateOptions(options, true);
  const Pose pose = rigidPose(pose_in);
  RaySet set = scanRays(space_, ranges, layout, pose, options, nullptr);
  std::vector<float> out;
  out.reserve(3 * set.rays.size());
  hits.clear();
  for (const Ray& ray : set.rays) {
    out.insert(out.end(), {ray.end.x(), ray.end.y(), ray.end.z()});
    hits.push_back(ray.hit);
  }
  return out;
}

#define OCTOFUSE_INSTANTIATE(T)                                                               \
  template InsertStats OccupancyMap::insertPointCloud<T>(const T*, std::size_t, const double*, \
                                                         const InsertOptions&,                 \
                                                         const InsertExtras&);                 \
  template InsertStats OccupancyMap::insertScan<T>(const T*, const BeamLayout&, const Pose&,  \
                                                   const InsertOptions&, const InsertExtras&); \
  template std::vector<float> OccupancyMap::scanEnds<T>(                                      \
      const T*, const BeamLayout&, const Pose&, const InsertOptions&,                         \
      std::vector<std::uint8_t>&) const;
OCTOFUSE_INSTANTIATE(float)
OCTOFUSE_INSTANTIATE(double)
#undef OCTOFUSE_INSTANTIATE
#define OCTOFUSE_INSTANTIATE_DEPTH(T)                                                          \
  template InsertStats OccupancyMap::insertDepthImage<T>(                                      \
      const T*, std::size_t, std::size_t, const PinholeCamera&, const Pose&,                   \
      const InsertOptions&, const InsertExtras&);
OCTOFUSE_INSTANTIATE_DEPTH(float)
OCTOFUSE_INSTANTIATE_DEPTH(double)
OCTOFUSE_INSTANTIATE_DEPTH(std::uint16_t)
#undef OCTOFUSE_INSTANTIATE_DEPTH

}  // namespace octofuse
