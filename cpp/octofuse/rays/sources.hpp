// Helpers the ray sources share (internal to rays/).
#pragma once

#include <functional>

#include "octofuse/rays/colors.hpp"
#include "octofuse/rays/rays.hpp"
#include "octofuse/util/parallel.hpp"

#include <algorithm>
#include <memory>
#include <vector>

#include <cmath>
#include <cstring>
#include <xmmintrin.h>
#include <sstream>
#include <string>

namespace octofuse::detail {

/// A sensor-frame point into the world frame by a pose, in double: the one transform.
struct WorldPoint {
  double x, y, z;
};
inline WorldPoint toWorld(const Pose& pose, double x, double y, double z) {
  const double* r = pose.rotation;
  const double* t = pose.translation;
  return WorldPoint{r[0] * x + r[1] * y + r[2] * z + t[0], r[3] * x + r[4] * y + r[5] * z + t[1],
                    r[6] * x + r[7] * y + r[8] * z + t[2]};
}

/// The range model's σ of one measured element: finite and > 0, or InvalidArgument.
inline float measuredSigma(const float* sigma, std::size_t i) {
  const double s = sigma[i];
  if (!(std::isfinite(s) && s > 0.0)) {
    std::ostringstream msg;
    msg << "sigma must be finite and > 0 for every measured pixel, beam or point, got " << s;
    throw InvalidArgument(msg.str());
  }
  return static_cast<float>(s);
}

/// The last rule of stage 1 for one ray (rays/rays.hpp): insertPointCloud's Euclidean
/// max-range cut, then the rays OctoMap cannot trace dropped. The ray sources apply it as they
/// write each ray; finishRays applies it after discretize.
class RayFinish {
 public:
  RayFinish(const KeySpace& space, const octomap::point3d& origin, double cut_range)
      : space_(space),
        origin_(origin),
        cut_range_(cut_range),
        inverse_resolution_(1.0 / space.resolution()) {}
  /// Cuts `ray` (and its σ), counts it into `counts` (a hit, a ray without return, or
  /// dropped) and its end into `extent`; false when it is dropped.
  [[gnu::always_inline]] bool apply(octomap::point3d& end, bool& hit, float& sigma,
                                    InsertStats& counts, RaySet::Extent& extent) const {
    octomap::point3d d = end - origin_;
    bool cut = false;
    // a ray longer than max_range is cut there, and only clears (as cuts() tells)
    if (cut_range_ > 0.0 && d.norm() > cut_range_) {
      end = origin_ + d.normalized() * static_cast<float>(cut_range_);
      hit = false;
      sigma = 0.0f;
      d = end - origin_;
      cut = true;
    }
    // rayFits' bound on a ray's keys as a bound on its L1 length, with a margin of 4 keys more
    // than rayFits' (its division taken as a multiplication here): a ray within it, of a
    // float length far from underflow, ending in the key range, fits; any other is asked
    // exactly
    const float l1 = std::abs(d.x()) + std::abs(d.y()) + std::abs(d.z());
    const float norm_sq = d.x() * d.x() + d.y() * d.y() + d.z() * d.z();  // (Vector3::norm's)
    const bool fits = (!cut && norm_sq >= 1e-30f &&
                       l1 * inverse_resolution_ < static_cast<double>(kMaxRayKeys) - 8.0 &&
                       space_.inKeyRange(end)) ||
                      space_.rayFits(origin_, end);
    if (!fits) {
      ++counts.dropped;
      return false;
    }
    ++(hit ? counts.hits : counts.free_rays);
    extent.add(end);
    extent.l1 += l1;
    return true;
  }
  /// Whether a ray ending at `end` is longer than max_range (cut by apply).
  [[gnu::always_inline]] bool cuts(const octomap::point3d& end) const {
    return cut_range_ > 0.0 && (end - origin_).norm() > cut_range_;
  }
  const octomap::point3d& origin() const { return origin_; }
  double inverseResolution() const { return inverse_resolution_; }

 private:
  const KeySpace& space_;
  octomap::point3d origin_;
  double cut_range_;
  double inverse_resolution_;
};

/// Where a ray source writes the rays of one chunk of its input: in place, at the chunk's
/// share of the set's vectors, with the chunk's counts and the extent of its ends.
struct RayWriter {
  Ray* rays = nullptr;
  float* sigma = nullptr;  ///< (with a range model)
  std::size_t count = 0;
  InsertStats stats;
  static constexpr float kHuge = 3.0e38f;
  RaySet::Extent extent{{kHuge, kHuge, kHuge}, {-kHuge, -kHuge, -kHuge}, 0.0};
  /// The last rule, applied to each ray before it is written; null with discretize (which
  /// comes first: finishRays applies the rule after it).
  const RayFinish* finish = nullptr;
  /// With discretize (the key space, else null): a ray is not written when a recent ray of
  /// the chunk ended in its voxel (both hits, or both not): it is not its voxel's first ray,
  /// the one discretize keeps. Neighbouring pixels share end voxels, so most rays of a
  /// discretized insert are never written.
  const KeySpace* discrete = nullptr;
  std::uint64_t recent[64];
  /// A colour insert's colour points of the chunk (else null). Without discretize they are
  /// the chunk's written hits, taken by colorWritten() from the first `colored` rays on (a
  /// source calls it after each row, while the row's rays are in cache; it may leave the
  /// last few for the next call, except the chunk's last: `last`). With discretize,
  /// each hit not beyond max range (`rule`'s cut) as it comes: discretize drops rays, not
  /// colours (a ColorOcTree user colours every point).
  ColorWriter* colors = nullptr;
  const RayFinish* rule = nullptr;
  std::size_t colored = 0;
  void colorWritten(bool last = false) {
    if (colors == nullptr || discrete != nullptr) return;
    colored = colors->addHits(rays, colored, count, last);
  }

  // (inlined into each source's loop: the writer's fields then live in registers)
  [[gnu::always_inline]] void add(octomap::point3d end, std::uint32_t index, bool hit,
                                  float along) {
    if (finish) {
      if (!finish->apply(end, hit, along, stats, extent)) return;  // (colours: after the chunk)
    } else {
      if (colors && hit && !rule->cuts(end)) colors->add(end, index);
      if (discrete && repeats(end, hit)) return;
      extent.add(end);
    }
    store(rays + count, end, index, hit);
    if (sigma) sigma[count] = along;
    ++count;
  }
  /// A ray written as one 16-byte store of values in registers (built in memory and copied,
  /// or assigned field by field, it costs a stall or a read of the destination per ray).
  [[gnu::always_inline]] static void store(Ray* dst, const octomap::point3d& end,
                                           std::uint32_t index, bool hit) {
    const std::uint32_t word = index | (std::uint32_t{hit} << 31);  // (Ray's bit-fields)
    float w;
    std::memcpy(&w, &word, sizeof w);
    _mm_storeu_ps(reinterpret_cast<float*>(dst), _mm_setr_ps(end.x(), end.y(), end.z(), w));
  }
  [[gnu::always_inline]] bool repeats(const octomap::point3d& end, bool hit) {
    octomap::OcTreeKey key;
    discrete->toKey(end.x(), end.y(), end.z(), key);  // (sources checked the range)
    return repeatsPacked(key[0] | (std::uint64_t{key[1]} << 16) |
                         (std::uint64_t{key[2]} << 32) | (std::uint64_t{!hit} << 48));
  }
  /// repeats() of a ray whose end key (packKey) and !hit (bit 48) are `packed`.
  [[gnu::always_inline]] bool repeatsPacked(std::uint64_t packed) {
    std::uint64_t& slot = recent[(packed * 0x9E3779B97F4A7C15ull) >> 58];
    if (slot == packed) return true;
    slot = packed;
    return false;
  }
  /// add() of a hit with discretize, without colours or σ, whose recent-voxel test was
  /// taken.
  [[gnu::always_inline]] void addRay(const octomap::point3d& end, std::uint32_t index) {
    extent.add(end);
    store(rays + count, end, index, true);
    ++count;
  }
};

/// Adds a ray ending at world point e (dropped, counted, when outside the key range).
[[gnu::always_inline]] inline void addRay(const KeySpace& space, RayWriter& out,
                                          const WorldPoint& e, bool hit, std::size_t index,
                                          float along) {
  octomap::point3d end;
  if (!space.floatPoint(e.x, e.y, e.z, end)) {
    ++out.stats.dropped;
    return;
  }
  out.add(end, static_cast<std::uint32_t>(index), hit, along);
}

/// How a ray source's input is split: `items` items (points, image rows, beams), each giving
/// at most `per_item` rays, in chunks of at least `min_chunk` items.
struct Chunks {
  std::size_t items;
  std::size_t per_item;
  std::size_t min_chunk;
  /// Optional: a bound on the rays of items [begin, end) (at most per_item each), cheaper
  /// than writing them. Each chunk then writes its rays right after the previous chunk's
  /// bound, so that where the bounds are exact no chunk's rays move afterwards.
  std::function<std::size_t(std::size_t, std::size_t)> bound = {};
};

/// Runs a ray source over its input items in contiguous chunks on up to `threads` threads.
/// A chunk writes its rays (and σ, when `weighted`) in place, at its items' share of the
/// set's vectors, and counts into its own stats; then the chunks' rays are moved together,
/// in input order (only the chunks after one that dropped a ray move). The rays are finished
/// as they are written (RayFinish: the set's origin and cut_range must be set before), except
/// with `discretize`, where finishRays finishes them; the set's extent is its origin's and
/// ends'. fill(begin, end, writer) adds the rays of items [begin, end) to the writer.
template <class Fill>
void fillInParallel(const KeySpace& space, RaySet& set, Chunks chunks, bool weighted,
                    bool discretize, const std::uint8_t* rgb, int threads, Fill&& fill) {
  const std::size_t n = chunks.items, per_item = chunks.per_item;
  const std::size_t parts = std::clamp<std::size_t>(
      n / std::max<std::size_t>(chunks.min_chunk, 1), 1,
      static_cast<std::size_t>(std::max(threads, 1)));
  set.rays.resize(n * per_item);
  if (weighted) set.sigma.resize(n * per_item);
  const RayFinish finish(space, set.origin, set.cut_range);
  std::vector<RayWriter> part(parts);
  auto first = [&](std::size_t p) { return n * p / parts; };
  // where each chunk writes its rays: at its items' share, or right after the bound of the
  // chunks before it
  std::vector<std::size_t> start(parts);
  for (std::size_t p = 0; p < parts; ++p) start[p] = first(p) * per_item;
  if (chunks.bound && parts > 1) {
    std::vector<std::size_t> most(parts);
    runParallel(parts, [&](std::size_t p) {
      most[p] = std::min(chunks.bound(first(p), first(p + 1)), (first(p + 1) - first(p)) * per_item);
    });
    for (std::size_t p = 1; p < parts; ++p) start[p] = start[p - 1] + most[p - 1];
  }
  set.colors = ColorBatch(rgb);
  if (rgb) set.colors.start(parts, n * per_item);
  std::vector<std::unique_ptr<ColorWriter>> colors(rgb ? parts : 0);
  for (std::size_t p = 0; p < parts; ++p) {
    if (rgb) part[p].rule = &finish;
    part[p].rays = set.rays.data() + start[p];
    if (weighted) part[p].sigma = set.sigma.data() + start[p];
    if (discretize) {
      part[p].discrete = &space;
      std::fill(std::begin(part[p].recent), std::end(part[p].recent), ~std::uint64_t{0});
    } else {
      part[p].finish = &finish;
    }
  }
  // each chunk's rays (and colour points: inside the source's loop they would cost it
  // twice as much as in a loop of their own)
  auto chunk = [&](std::size_t p) {
    if (rgb) {  // (made and ended on the thread that writes its segment)
      colors[p] = std::make_unique<ColorWriter>(space, set.colors, p, first(p) * per_item);
      part[p].colors = colors[p].get();
    }
    fill(first(p), first(p + 1), part[p]);
    part[p].colorWritten(true);
    if (rgb) {
      part[p].colors = nullptr;
      colors[p].reset();
    }
  };
  if (parts == 1) chunk(0);
  else runParallel(parts, chunk);
  std::size_t total = 0;
  const octomap::point3d& o = set.origin;
  set.extent = RaySet::Extent{{o.x(), o.y(), o.z()}, {o.x(), o.y(), o.z()}, 0.0};
  for (std::size_t p = 0; p < parts; ++p) {
    set.extent.merge(part[p].extent);
    const std::size_t at = start[p], count = part[p].count;
    if (total != at) {
      std::move(set.rays.begin() + at, set.rays.begin() + at + count, set.rays.begin() + total);
      if (weighted)
        std::move(set.sigma.begin() + at, set.sigma.begin() + at + count,
                  set.sigma.begin() + total);
    }
    total += count;
    set.stats.no_information += part[p].stats.no_information;
    set.stats.dropped += part[p].stats.dropped;
    set.stats.hits += part[p].stats.hits;
    set.stats.free_rays += part[p].stats.free_rays;
  }
  set.rays.resize(total);
  if (weighted) set.sigma.resize(total);
  set.finished = !discretize;
}

/// Inputs are indexed by 31 bits (kMaxRayInputs).
void checkCount(std::size_t n, const char* what);

}  // namespace octofuse::detail
