// The projective free-space update for spinning-LiDAR range images (the fast path of
// insert_scan(method="projective")): projective.cpp's voxel-centric test with a spherical
// projection in place of the pinhole.
//
// Exact insertion traces every beam, and near the scanner a sweep's beams cross each voxel
// many times over. Here every voxel near the scanner is visited once instead, in cubes of
// 32, 16, 8, 4 and 2 voxels (a cube no beam can reach into is skipped at once, one whose
// every voxel a beam crosses is cleared at once), and decided from the range image: the
// voxel's centre, in the scanner frame, has an elevation that picks its rings (a fine table
// of the rings' sorted elevations: the presets' rings are irregular) and an azimuth that
// picks its columns, and
//  - it is free at once when one of the four beams around its centre passes within half a
//    voxel of the centre before the beam's end;
//  - it is not free when no beam within its silhouette (the cone of its bounding sphere)
//    reaches its near side;
//  - otherwise it is decided by the slab test of those beams' rays against it, which is what
//    tracing decides.
// As OctoMap's computeRayKeys, a beam never frees its own end voxel: a beam without return
// clears up to the voxel holding its end at max range, not into it. Occupied voxels are the
// hits' end keys and win over free. The rays are the scanner ray source's (stage 1), so the
// range rules and the counts are the exact path's; voxels that no beam crosses (between far
// rings, above the top ring) stay unknown, as with tracing.
//
// Far from the scanner it is the other way round: beams are sparser than voxels, and
// testing every voxel of the swept volume costs more than tracing the few that beams cross.
// So voxels are projected only within a radius (`split`) chosen by estimated cost, and the
// rays' parts beyond it are traced; when even the best radius costs more than tracing whole
// rays, the sweep goes the exact way instead. Since the exact path traces into a dense key
// set (integrate/dense_trace.hpp, ~4 ns a step), that is most sweeps: a voxel's projection
// costs about as much as 30 steps, and a LiDAR's beams are too sparse to cross a voxel that
// often (bench/run.py --lidar, docs/conventions.md).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <optional>
#include <vector>

#include "octofuse/integrate/integrate.hpp"
#include "octofuse/integrate/ray_trace.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/recent_keys.hpp"
#include "octofuse/util/stopwatch.hpp"

namespace octofuse {

namespace {
using octomap::OcTreeKey;

constexpr float kNoInformation = -1.0f;
constexpr double kPi = 3.141592653589793;
constexpr double kTwoPi = 2.0 * kPi;
// Costs in steps of the exact path's dense trace (~4 ns a step when fitted; now ~1.5),
// fitted to the projection's times on bench/run.py --lidar's sweeps: of a voxel the beams
// sweep (~110 ns), of a voxel of the swept region's far surface (~500 ns: the mixed cubes
// and the slab tests are there), of a beam (~120 ns: its place in the sorted image, its
// tables; every beam of the image, with a ray or not).
constexpr double kVoxelCost = 28.0;
constexpr double kSurfaceCost = 125.0;
constexpr double kBeamCost = 30.0;
// A step of a ray's part beyond the projection's radius, traced into hash sets (~50 ns).
constexpr double kFarStepCost = 12.0;
// The projection's radius is chosen among kSplitsPerOctave radii per octave of range.
constexpr int kSplitsPerOctave = 4;
// Rays are traced (beyond the projection's radius) in blocks of this many.
constexpr std::size_t kRayBlock = 2048;
// Cubes of kTopCube voxels are split down to kLeafCube, whose voxels are tested one by one.
constexpr int kTopCube = 32;
constexpr int kLeafCube = 2;
// Spans of a row longer than this are walked in blocks of kBlock beams, skipped by their max.
constexpr std::size_t kBlock = 8;
// The row max and min tables' levels: spans of up to 2^kLevels columns in one lookup, longer
// ones in several (so the tables stay ~20 floats a beam for any image width).
constexpr int kLevels = 8;
// Range images of more beams are traced (the image and its tables take ~130 bytes a beam).
constexpr std::size_t kMaxBeams = std::size_t{1} << 21;

// Sorted values with a fine table of where each bin starts: bounds in a few steps for
// irregular spacing, without a binary search per query.
class SortedValues {
 public:
  SortedValues(std::vector<double> sorted, double lo, double hi) : v_(std::move(sorted)), lo_(lo) {
    const std::size_t bins = std::clamp<std::size_t>(8 * v_.size(), 1024, std::size_t{1} << 20);
    scale_ = static_cast<double>(bins) / (hi - lo);
    first_.resize(bins + 1);
    std::size_t j = 0;
    for (std::size_t b = 0; b <= bins; ++b) {
      const double start = lo + static_cast<double>(b) / scale_;
      while (j < v_.size() && v_[j] < start) ++j;
      first_[b] = j;
    }
  }
  std::size_t size() const { return v_.size(); }
  double operator[](std::size_t i) const { return v_[i]; }
  /// The first index whose value is >= q.
  std::size_t lowerBound(double q) const {
    std::size_t j = first_[bin(q)];
    while (j < v_.size() && v_[j] < q) ++j;
    return j;
  }
  /// The first index whose value is > q.
  std::size_t upperBound(double q) const {
    std::size_t j = first_[bin(q)];
    while (j < v_.size() && v_[j] <= q) ++j;
    return j;
  }

 private:
  // a bin below q's own: its start lies below q whatever the rounding of either
  std::size_t bin(double q) const {
    const double b = (q - lo_) * scale_ - 1.0;
    if (!(b > 0.0)) return 0;
    return std::min(static_cast<std::size_t>(b), first_.size() - 1);
  }
  std::vector<double> v_;
  double lo_, scale_ = 1.0;
  std::vector<std::size_t> first_;
};

// The indices that sort `values` (stable: equal values keep the layout's order).
std::vector<std::size_t> order(const std::vector<double>& values) {
  std::vector<std::size_t> idx(values.size());
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  std::stable_sort(idx.begin(), idx.end(),
                   [&](std::size_t a, std::size_t b) { return values[a] < values[b]; });
  return idx;
}

// atan2 by an odd polynomial on [0, 1] (within kAtanError of std::atan2): a voxel's azimuth
// picks its columns, and the windows take the error as a margin.
constexpr double kAtanError = 4e-6;
double fastAtan2(double y, double x) {
  const double ax = std::abs(x), ay = std::abs(y);
  const double hi = std::max(ax, ay);
  if (!(hi > 0.0)) return 0.0;
  const double t = std::min(ax, ay) / hi, t2 = t * t;
  double a = t * (0.9999771780796584 +
                  t2 * (-0.33262174843236186 +
                        t2 * (0.19353302848189186 +
                              t2 * (-0.11640699352429594 +
                                    t2 * (0.052625407158106166 + t2 * -0.011710336664260884)))));
  if (ay > ax) a = 0.5 * kPi - a;
  if (x < 0.0) a = kPi - a;
  return y < 0.0 ? -a : a;
}

double wrapAngle(double a) {
  a -= kTwoPi * std::floor(a / kTwoPi);
  return a < kTwoPi ? a : 0.0;
}

std::uint64_t packedKey(int kx, int ky, int kz) {
  return static_cast<std::uint64_t>(kx) | (static_cast<std::uint64_t>(ky) << 16) |
         (static_cast<std::uint64_t>(kz) << 32);
}

// One beam of the sorted image: its ray (end - origin, of OctoMap's float points: the end
// exactly where tracing ends), its cleared range (kNoInformation without a ray) and its end
// voxel's key.
struct Beam {
  double x = 0, y = 0, z = 0;
  float range = kNoInformation;
  std::uint64_t end_key = 0;
};

// computeRayKeys of the ray origin -> end (integrate/ray_trace.hpp's set-up), calling
// f(key) for the keys it adds from the voxel holding the ray at `start` metres along it on:
// the traversal's state there is reached by counting each axis's borders before it instead
// of stepping to it. (The keys of tracing the whole ray, rounding and all, but products for
// its sums of border times.)
template <typename F>
void traceBeyond(const octomap::OcTree& tree, const octomap::point3d& origin,
                 const octomap::point3d& end, const OcTreeKey& key_origin,
                 const OcTreeKey& key_end, double start, F&& f) {
  if (key_origin == key_end) return;
  const RayStart r = rayStart(tree, origin, end, key_origin);
  OcTreeKey key = key_origin;
  double t_max[3] = {r.t_max[0], r.t_max[1], r.t_max[2]};
  bool moved = false;
  for (int i = 0; i < 3; ++i)
    if (r.step[i] != 0 && t_max[i] < start) {
      const double n = std::floor((start - t_max[i]) / r.t_delta[i]) + 1.0;
      key[i] = static_cast<octomap::key_type>(key[i] + r.step[i] * static_cast<int>(n));
      t_max[i] += n * r.t_delta[i];
      moved = true;
    }
  if (moved && (key == key_end || std::min({t_max[0], t_max[1], t_max[2]}) > r.length)) return;
  f(key);
  for (;;) {
    const int dim = t_max[0] < t_max[1] ? (t_max[0] < t_max[2] ? 0 : 2)
                                        : (t_max[1] < t_max[2] ? 1 : 2);
    key[dim] = static_cast<octomap::key_type>(key[dim] + r.step[dim]);
    t_max[dim] += r.t_delta[dim];
    if (key == key_end || std::min({t_max[0], t_max[1], t_max[2]}) > r.length) return;
    f(key);
  }
}

// The beams a cone reaches: rows [r0, r1) of the sorted rings and up to two spans of sorted
// columns (the second when the cone straddles azimuth 0).
struct Window {
  std::size_t r0 = 0, r1 = 0;
  std::size_t c0[2] = {0, 0}, c1[2] = {0, 0};
  int spans = 0;
};
}  // namespace

std::optional<std::vector<KeyUpdate>> integrateScanProjective(
    const KeySpace& space, const RaySet& set, const BeamLayout& layout, const Pose& pose,
    LogOddsModel model, int threads, InsertStats& stats) {
  // per-beam directions have no rings and columns to project onto; one ring (a 2D laser)
  // has no vertical extent: both are traced
  if (!layout.directions.empty() || layout.elevation.size() < 2 || layout.azimuth.empty() ||
      layout.beams() > kMaxBeams)
    return std::nullopt;
  for (double e : layout.elevation)
    if (!(std::abs(e) <= kPi / 2)) return std::nullopt;
  Stopwatch clock;
  const double res = space.resolution();
  const double* R = pose.rotation;
  const double o[3] = {set.origin.x(), set.origin.y(), set.origin.z()};
  const float hit_log = model.hit, miss_log = model.miss;
  const std::size_t rows = layout.elevation.size(), columns = layout.azimuth.size();

  // The rings sorted by elevation (as its sine: the voxels' elevations are taken as z / range)
  // and the columns by azimuth in [0, 2 pi); each beam's place in the sorted image.
  const std::vector<std::size_t> ring_order = order(layout.elevation);
  std::vector<double> azimuth(columns);
  for (std::size_t c = 0; c < columns; ++c) azimuth[c] = wrapAngle(layout.azimuth[c]);
  const std::vector<std::size_t> column_order = order(azimuth);
  std::vector<std::size_t> ring_rank(rows), column_rank(columns);
  std::vector<double> sines(rows), sorted_azimuth(columns);
  for (std::size_t r = 0; r < rows; ++r) {
    ring_rank[ring_order[r]] = r;
    sines[r] = std::sin(layout.elevation[ring_order[r]]);
  }
  for (std::size_t c = 0; c < columns; ++c) {
    column_rank[column_order[c]] = c;
    sorted_azimuth[c] = azimuth[column_order[c]];
  }
  const SortedValues ring_sines(sines, -1.0, 1.0);
  std::vector<double> ring_elevation(rows);
  double min_ring_gap = kPi, column_gap = 0.0;
  for (std::size_t r = 0; r < rows; ++r) {
    ring_elevation[r] = layout.elevation[ring_order[r]];
    if (r > 0) min_ring_gap = std::min(min_ring_gap, ring_elevation[r] - ring_elevation[r - 1]);
  }
  for (std::size_t c = 0; c < columns; ++c)  // (cyclic: the last to the first, round)
    column_gap = std::max(column_gap, c + 1 < columns ? sorted_azimuth[c + 1] - sorted_azimuth[c]
                                                      : sorted_azimuth[0] + kTwoPi - sorted_azimuth[c]);
  const SortedValues column_azimuths(sorted_azimuth, 0.0, kTwoPi);

  // The sorted image, its ranges also alone (the row tables' first level); the occupied keys;
  // the box the rays span and the steps tracing them would take.
  const std::size_t n = rows * columns;
  std::vector<Beam> beams(n);
  std::vector<const Ray*> ray_at(n, nullptr);
  std::vector<float> range(n, kNoInformation);
  FlatKeySet occupied;
  RecentKeys recent;
  double lo[3] = {o[0], o[1], o[2]}, hi[3] = {o[0], o[1], o[2]};
  double deepest = 0.0, steps = 0.0, far = 0.0;
  for (const Ray& ray : set.rays) {
    const std::size_t ring = ray.index / columns, column = ray.index % columns;
    const std::size_t p = ring_rank[ring] * columns + column_rank[column];
    const double d[3] = {ray.end.x() - o[0], ray.end.y() - o[1], ray.end.z() - o[2]};
    const double length = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    OcTreeKey key;
    space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), key);  // (the source checked the range)
    if (ray.hit && !recent.seen(key)) occupied.insert(key);
    if (!(length > 0.0)) continue;  // traces nothing
    range[p] = static_cast<float>(length);
    beams[p] = Beam{d[0], d[1], d[2], range[p], packKey(key)};
    ray_at[p] = &ray;
    const double e[3] = {ray.end.x(), ray.end.y(), ray.end.z()};
    for (int i = 0; i < 3; ++i) {
      lo[i] = std::min(lo[i], e[i]);
      hi[i] = std::max(hi[i], e[i]);
      far = std::max(far, std::abs(e[i]));
    }
    deepest = std::max(deepest, length);
    steps += (std::abs(d[0]) + std::abs(d[1]) + std::abs(d[2])) / res + 1.0;
  }
  // Where to stop projecting: voxels centred within `split` of the scanner are projected and
  // the rays' parts beyond it traced. Near the scanner a voxel is crossed by many beams
  // (tracing visits it again and again), far away by few or none (projecting tests it
  // anyway), so each split's cost is estimated and the cheapest taken: kVoxelCost a voxel
  // the beams sweep within it (each beam's cell of the sphere, half-way to its neighbouring
  // rings and columns: its solid angle times range^3 / 3), kSurfaceCost a voxel of the swept
  // region's far side (solid angle times range^2), kFarStepCost a voxel a ray crosses beyond
  // it (its L1 length over the resolution), kBeamCost a beam. The splits tried are
  // kSplitsPerOctave a doubling of range from one voxel, and none (every voxel projected).
  // Whole rays cost a step a voxel (their near parts are cheap steps): when that is the
  // cheapest, the caller traces them.
  double split = std::numeric_limits<double>::infinity();
  {
    std::vector<double> width(columns);
    for (std::size_t c = 0; c < columns; ++c) {
      const double prev = c > 0 ? sorted_azimuth[c - 1] : sorted_azimuth[columns - 1] - kTwoPi;
      const double next = c + 1 < columns ? sorted_azimuth[c + 1] : sorted_azimuth[0] + kTwoPi;
      width[c] = columns > 1 ? 0.5 * (next - prev) : kTwoPi;
    }
    // per range bin (bin j: ranges below res 2^(j / kSplitsPerOctave), at or above bin j-1's)
    struct Bin {
      double omega = 0, swept = 0, surface = 0, l1 = 0, steps = 0;
    };
    constexpr int kBins = 64 * kSplitsPerOctave;
    std::vector<Bin> bins(kBins);
    for (std::size_t r = 0; r < rows; ++r) {
      const double below = r > 0 ? sines[r] - sines[r - 1] : sines[1] - sines[0];
      const double above = r + 1 < rows ? sines[r + 1] - sines[r] : sines[r] - sines[r - 1];
      const double band = std::min(1.0, sines[r] + 0.5 * above) -
                          std::max(-1.0, sines[r] - 0.5 * below);
      for (std::size_t c = 0; c < columns; ++c) {
        const Beam& beam = beams[r * columns + c];
        const double l = beam.range;
        if (!(l > 0.0)) continue;
        const double j = std::floor(kSplitsPerOctave * std::log2(l / res)) + 1.0;
        Bin& bin = bins[static_cast<std::size_t>(std::clamp(j, 0.0, kBins - 1.0))];
        const double omega = band * width[c];
        const double l1 = (std::abs(beam.x) + std::abs(beam.y) + std::abs(beam.z)) / l;
        bin.omega += omega;
        bin.swept += omega * l * l * l / 3.0;
        bin.surface += omega * l * l;
        bin.l1 += l1 / res;
        bin.steps += l1 * l / res + 1.0;
      }
    }
    const double voxel = res * res * res, face = res * res;
    Bin below;  // the bins up to j
    for (const Bin& bin : bins) below.swept += bin.swept, below.surface += bin.surface;
    const double tracing = steps;
    double best = kVoxelCost * below.swept / voxel + kSurfaceCost * below.surface / face +
                  kBeamCost * static_cast<double>(n);
    // with split j: the rays of the bins up to j swept to their ends, the others swept to
    // split j and traced beyond it
    Bin above;
    for (int j = kBins - 1; j >= 0; --j) {
      const double radius = res * std::exp2(static_cast<double>(j) / kSplitsPerOctave);
      if (radius < deepest) {
        const double start = std::max(0.0, radius - 0.5 * std::sqrt(3.0) * res);
        const double cost =
            kVoxelCost * (below.swept + radius * radius * radius / 3.0 * above.omega) / voxel +
            kSurfaceCost * (below.surface + radius * radius * above.omega) / face +
            kFarStepCost * (above.steps - start * above.l1) + kBeamCost * static_cast<double>(n);
        if (cost < best) best = cost, split = radius;
      }
      below.swept -= bins[j].swept;
      below.surface -= bins[j].surface;
      above.omega += bins[j].omega;
      above.l1 += bins[j].l1;
      above.steps += bins[j].steps;
    }
    // (OCTOFUSE_ALWAYS_PROJECT set: never, the tests' way to exercise the projection)
    if (!(best < tracing) && std::getenv("OCTOFUSE_ALWAYS_PROJECT") == nullptr)
      return std::nullopt;
  }

  // The row max and min tables: level k holds the largest (smallest) range of columns
  // [c, c + 2^k) of a row. (A hole, kNoInformation, is the smallest range.)
  int levels = 1;
  while (levels <= kLevels && (std::size_t{1} << levels) <= columns) ++levels;
  std::vector<std::vector<float>> row_max(static_cast<std::size_t>(levels)),
      row_min(static_cast<std::size_t>(levels));
  row_max[0] = row_min[0] = range;
  for (int k = 1; k < levels; ++k) {
    const std::size_t half = std::size_t{1} << (k - 1), size = std::size_t{1} << k;
    row_max[k].assign(n, kNoInformation);
    row_min[k].assign(n, kNoInformation);
    for (std::size_t r = 0; r < rows; ++r)
      for (std::size_t i = r * columns; i + size <= (r + 1) * columns; ++i) {
        row_max[k][i] = std::max(row_max[k - 1][i], row_max[k - 1][i + half]);
        row_min[k][i] = std::min(row_min[k - 1][i], row_min[k - 1][i + half]);
      }
  }
  // the largest (smallest) range of row r's columns [c0, c1) (c0 < c1)
  auto spanMax = [&](std::size_t r, std::size_t c0, std::size_t c1) {
    float best = kNoInformation;
    const std::size_t top = std::size_t{1} << (levels - 1);
    for (; c1 - c0 > top; c0 += top) best = std::max(best, row_max[levels - 1][r * columns + c0]);
    const int k = 63 - __builtin_clzl(static_cast<unsigned long>(c1 - c0));
    const std::vector<float>& t = row_max[k];
    return std::max(best, std::max(t[r * columns + c0], t[r * columns + c1 - (std::size_t{1} << k)]));
  };
  auto spanMin = [&](std::size_t r, std::size_t c0, std::size_t c1) {
    float least = std::numeric_limits<float>::infinity();
    const std::size_t top = std::size_t{1} << (levels - 1);
    for (; c1 - c0 > top; c0 += top) least = std::min(least, row_min[levels - 1][r * columns + c0]);
    const int k = 63 - __builtin_clzl(static_cast<unsigned long>(c1 - c0));
    const std::vector<float>& t = row_min[k];
    return std::min(least, std::min(t[r * columns + c0], t[r * columns + c1 - (std::size_t{1} << k)]));
  };

  // Float points move a ray by at most ~2^-24 of the coordinates' size: every angular bound
  // below takes a margin `slack` (metres) on top of the geometry.
  const double slack = 4e-7 * (std::max({std::abs(o[0]), std::abs(o[1]), std::abs(o[2])}) + far) +
                       1e-9 * res;
  const double half_diagonal = 0.5 * std::sqrt(3.0) * res + slack;
  const double inside = 0.5 * res - slack;  // a ray this near a centre crosses its voxel
  const double inside2 = inside > 0.0 ? inside * inside : 0.0;
  const double split2 = split * split;

  // The window of beams whose directions lie within the cone around scanner-frame direction
  // (s = sin elevation, ce = cos elevation, azimuth az) of half-angle asin(sa).
  auto window = [&](double s, double ce, double az, double sa, Window& w) {
    const double ca = std::sqrt(std::max(0.0, 1.0 - sa * sa));
    // sin(elevation +- half-angle), or past the pole
    const double s_hi = ce * ca - s * sa < 0.0 ? 2.0 : s * ca + ce * sa;
    const double s_lo = ce * ca + s * sa < 0.0 ? -2.0 : s * ca - ce * sa;
    w.r0 = ring_sines.lowerBound(s_lo - 1e-12);
    w.r1 = ring_sines.upperBound(s_hi + 1e-12);
    w.spans = 0;
    if (w.r0 >= w.r1) return;
    double beta = kPi;  // the cone's azimuth half-width: asin(sa / ce) <= x / sqrt(1 - x^2)
    if (sa < ce * (1.0 - 1e-9)) {
      const double x = sa / ce;
      beta = x / std::sqrt(1.0 - x * x) + kAtanError;
    }
    if (beta >= kPi) {
      w.spans = 1, w.c0[0] = 0, w.c1[0] = columns;
      return;
    }
    const double a_lo = az - beta, a_hi = az + beta;
    if (a_lo < 0.0 || a_hi >= kTwoPi) {
      const double l = a_lo < 0.0 ? a_lo + kTwoPi : a_lo, h = a_hi >= kTwoPi ? a_hi - kTwoPi : a_hi;
      w.spans = 2;
      w.c0[0] = column_azimuths.lowerBound(l), w.c1[0] = columns;
      w.c0[1] = 0, w.c1[1] = column_azimuths.upperBound(h);
    } else {
      w.spans = 1;
      w.c0[0] = column_azimuths.lowerBound(a_lo), w.c1[0] = column_azimuths.upperBound(a_hi);
    }
  };
  auto windowMax = [&](const Window& w) {
    float best = kNoInformation;
    for (std::size_t r = w.r0; r < w.r1; ++r)
      for (int s = 0; s < w.spans; ++s)
        if (w.c0[s] < w.c1[s]) best = std::max(best, spanMax(r, w.c0[s], w.c1[s]));
    return best;
  };
  // The scanner-frame direction of c (relative to the origin, world axes; |c| = rho > 0).
  auto direction = [&](const double c[3], double rho, double& s, double& ce, double& az) {
    const double x = R[0] * c[0] + R[3] * c[1] + R[6] * c[2];
    const double y = R[1] * c[0] + R[4] * c[1] + R[7] * c[2];
    const double z = R[2] * c[0] + R[5] * c[1] + R[8] * c[2];
    s = std::clamp(z / rho, -1.0, 1.0);
    ce = std::sqrt(x * x + y * y) / rho;
    az = fastAtan2(y, x);
    if (az < 0.0) az += kTwoPi;
  };

  // Whether beam p's ray passes within `inside` of c before its end (then it crosses the
  // voxel), and does not end in the voxel.
  auto passesNear = [&](std::size_t p, const double c[3], double rho2, double near,
                        std::uint64_t key) {
    const Beam& beam = beams[p];
    if (!(beam.range > near)) return false;
    // the foot of c on the ray, dot / l2 of the way to its end, at distance^2 rho2 - dot^2 / l2;
    // the ray goes on for a half diagonal past it, so it leaves the voxel before its end
    const double dot = c[0] * beam.x + c[1] * beam.y + c[2] * beam.z;
    const double l2 = beam.x * beam.x + beam.y * beam.y + beam.z * beam.z;
    return dot > 0.0 && dot + half_diagonal * beam.range < l2 &&
           rho2 * l2 - dot * dot < inside2 * l2 && beam.end_key != key;
  };
  // Whether beam p frees the voxel of keys k (packed: `key`): its ray crosses the voxel (slab
  // test; a ray's parameter runs 0..1 from origin to end; a ray that ends on the voxel's
  // face, within rounding, does not enter it) and does not end in it. The faces are where
  // OctoMap's computeRayKeys crosses them: from the origin's voxel on, in the ray's
  // direction, at a voxel's centre plus half a resolution in float. So a ray within that
  // rounding of a face all along (the yard's rays along the axes) is on the side tracing
  // keeps it on.
  const double face_shift = static_cast<double>(static_cast<float>(0.5 * res)) - 0.5 * res;
  OcTreeKey origin_key;
  space.toKey(o[0], o[1], o[2], origin_key);
  auto crosses = [&](const Beam& beam, const int k[3], std::uint64_t key) {
    const double dir[3] = {beam.x, beam.y, beam.z};
    double t_in = 0.0, t_out = 1.0 - 1e-9;
    for (int i = 0; i < 3; ++i) {
      const int k0 = origin_key[i];
      const double c = (k[i] - kKeyOffset + 0.5) * res - o[i];
      double l = c - 0.5 * res, h = c + 0.5 * res;
      if (dir[i] > 0.0) {
        if (k[i] < k0) return false;
        l = k[i] == k0 ? -std::numeric_limits<double>::infinity() : l + face_shift;
        h += face_shift;
      } else if (dir[i] < 0.0) {
        if (k[i] > k0) return false;
        h = k[i] == k0 ? std::numeric_limits<double>::infinity() : h - face_shift;
        l -= face_shift;
      } else {  // along the axis's faces: in the origin's voxel
        if (k[i] != k0) return false;
        continue;
      }
      double a = l / dir[i], b = h / dir[i];
      if (a > b) std::swap(a, b);
      t_in = std::max(t_in, a);
      t_out = std::min(t_out, b);
      if (!(t_in < t_out)) return false;
    }
    return beam.end_key != key;
  };
  // Whether some beam of the window with a range beyond `near` frees the voxel of keys k;
  // long spans in blocks skipped by their max.
  auto anyTraces = [&](const Window& w, const int k[3], double near, std::uint64_t key) {
    for (std::size_t r = w.r0; r < w.r1; ++r)
      for (int s = 0; s < w.spans; ++s) {
        const std::size_t c0 = w.c0[s], c1 = w.c1[s];
        if (c1 - c0 > 2 * kBlock) {
          for (std::size_t b = c0; b < c1; b += kBlock) {
            const std::size_t e = std::min(b + kBlock, c1);
            if (!(spanMax(r, b, e) > near)) continue;
            for (std::size_t p = r * columns + b; p < r * columns + e; ++p)
              if (beams[p].range > near && crosses(beams[p], k, key)) return true;
          }
        } else {
          for (std::size_t p = r * columns + c0; p < r * columns + c1; ++p)
            if (beams[p].range > near && crosses(beams[p], k, key)) return true;
        }
      }
    return false;
  };

  auto centre = [&](int k, int axis) { return (k - kKeyOffset + 0.5) * res - o[axis]; };
  // Whether the voxel of keys (kx, ky, kz) is free; `reach` bounds the ranges of the beams
  // that can cross it.
  auto isFree = [&](int kx, int ky, int kz, double reach) {
    const double c[3] = {centre(kx, 0), centre(ky, 1), centre(kz, 2)};
    const double rho2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    if (!(rho2 < split2)) return false;  // traced
    const double rho = std::sqrt(rho2);
    const double near_side = rho - half_diagonal;  // no ray shorter reaches the voxel
    if (near_side >= reach) return false;
    const double near = std::max(near_side, 0.0);
    const int k[3] = {kx, ky, kz};
    const std::uint64_t key = packedKey(kx, ky, kz);
    Window w;
    if (near_side <= 1e-9 * res) {  // at the scanner: every beam may cross it
      w.r0 = 0, w.r1 = rows, w.spans = 1, w.c0[0] = 0, w.c1[0] = columns;
      return anyTraces(w, k, near, key);
    }
    double s, ce, az;
    direction(c, rho, s, ce, az);
    // the four beams around the centre's direction, the nearest first
    const std::size_t rj = ring_sines.lowerBound(s), cj = column_azimuths.lowerBound(az);
    std::size_t ring[2] = {rj > 0 ? rj - 1 : rj, rj < rows ? rj : rj - 1};
    if (ring_sines[ring[1]] - s < s - ring_sines[ring[0]]) std::swap(ring[0], ring[1]);
    std::size_t col[2] = {cj > 0 ? cj - 1 : columns - 1, cj < columns ? cj : 0};
    {
      double above = column_azimuths[col[1]] - az, below = az - column_azimuths[col[0]];
      if (above < 0.0) above += kTwoPi;
      if (below < 0.0) below += kTwoPi;
      if (above < below) std::swap(col[0], col[1]);
    }
    for (int i = 0; i < 4; ++i)
      if (passesNear(ring[i >> 1] * columns + col[i & 1], c, rho2, near, key)) return true;
    window(s, ce, az, half_diagonal / rho, w);
    if (!(windowMax(w) > near)) return false;
    return anyTraces(w, k, near, key);
  };
  // The cube of keys [a, b] decided at once: hidden when none of its beams (those within the
  // cone of its bounding sphere) reaches the sphere; all free when every voxel centre has a
  // beam within `inside` of it that reaches past the sphere. A direction in the cone has a
  // ring within half its bracketing rings' gap and a column within half the columns' gap,
  // so a beam at most (gap + column gap) / 2 away (along the meridian, then the parallel):
  // enough when the sphere's far side times that angle stays within `inside`, and when all
  // beams of the cone widened by that angle reach past the sphere (no holes among them).
  // (`reach`: the largest range of the cube's beams, for its voxels' tests)
  enum class Cube { kHidden, kFree, kMixed };
  auto classify = [&](const int a[3], const int b[3], double& reach) {
    reach = deepest;
    double c[3], r2 = 0.0;
    for (int i = 0; i < 3; ++i) {
      c[i] = 0.5 * (centre(a[i], i) + centre(b[i], i));
      const double h = 0.5 * (b[i] - a[i] + 1) * res;
      r2 += h * h;
    }
    const double radius = std::sqrt(r2) + slack;
    const double rho = std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    const double near = rho - radius, far_side = rho + radius;
    if (near >= std::min(deepest, split)) return Cube::kHidden;  // (beyond split: traced)
    if (near <= 1e-9 * res) return Cube::kMixed;
    double s, ce, az;
    direction(c, rho, s, ce, az);
    Window w;
    const double sa = radius / rho;
    window(s, ce, az, sa, w);
    reach = windowMax(w);
    if (!(reach > near)) return Cube::kHidden;
    const double dense = inside - slack;  // (the nominal direction's distance, and float)
    if (!(far_side * 0.5 * (min_ring_gap + column_gap) <= dense) || !(far_side < split))
      return Cube::kMixed;
    const double elevation = std::asin(s), half_angle = std::asin(sa);
    const double e_lo = elevation - half_angle, e_hi = elevation + half_angle;
    if (!(e_lo >= ring_elevation.front() && e_hi <= ring_elevation.back())) return Cube::kMixed;
    // the gaps of the rings bracketing the cone's elevations
    std::size_t j = ring_sines.upperBound(std::sin(e_lo));
    j = j > 0 ? j - 1 : 0;
    const std::size_t j_end = std::min(rows - 1, ring_sines.lowerBound(std::sin(e_hi)));
    double gap = 0.0;
    for (; j < j_end; ++j) gap = std::max(gap, ring_elevation[j + 1] - ring_elevation[j]);
    const double spread = 0.5 * (gap + column_gap) + kAtanError;
    if (!(far_side * spread <= dense) || half_angle + spread >= 0.5 * kPi) return Cube::kMixed;
    window(s, ce, az, std::sin(half_angle + spread), w);
    if (w.r0 >= w.r1) return Cube::kMixed;
    float least = std::numeric_limits<float>::infinity();
    for (std::size_t r = w.r0; r < w.r1; ++r)
      for (int k = 0; k < w.spans; ++k)
        if (w.c0[k] < w.c1[k]) least = std::min(least, spanMin(r, w.c0[k], w.c1[k]));
    return least > far_side + slack ? Cube::kFree : Cube::kMixed;
  };

  // The box the rays span within split (a voxel wider on every side), in keys.
  const int key_max = 2 * kKeyOffset - 1;
  int k0[3], k1[3];
  for (int i = 0; i < 3; ++i) {
    lo[i] = std::max(lo[i], o[i] - split);
    hi[i] = std::min(hi[i], o[i] + split);
    k0[i] = static_cast<int>(std::clamp(std::floor(lo[i] / res) - 1.0 + kKeyOffset, 0.0,
                                        static_cast<double>(key_max)));
    k1[i] = static_cast<int>(std::clamp(std::floor(hi[i] / res) + 1.0 + kKeyOffset, 0.0,
                                        static_cast<double>(key_max)));
  }
  if (deepest <= 0.0) k1[0] = k0[0] - 1;  // no ray: nothing to clear

  // Slabs of kTopCube x layers shared among threads; each free voxel's key (occupied ones
  // left out: occupied wins) goes to its x layer's list, and layers are applied in x order
  // (the same updates whatever the thread count).
  const int layers = std::max(0, k1[0] - k0[0] + 1);
  const int slabs = (layers + kTopCube - 1) / kTopCube;
  std::vector<std::vector<OcTreeKey>> free_keys(static_cast<std::size_t>(layers));
  auto visit = [&](auto&& self, const int a[3], int size) -> void {
    int b[3];
    for (int i = 0; i < 3; ++i) b[i] = std::min(a[i] + size - 1, k1[i]);
    double reach;
    const Cube cube = classify(a, b, reach);
    if (cube == Cube::kHidden) return;
    if (cube == Cube::kFree) {
      for (int kx = a[0]; kx <= b[0]; ++kx) {
        std::vector<OcTreeKey>& out = free_keys[static_cast<std::size_t>(kx - k0[0])];
        for (int ky = a[1]; ky <= b[1]; ++ky)
          for (int kz = a[2]; kz <= b[2]; ++kz)
            if (!occupied.containsPacked(packedKey(kx, ky, kz)))
              out.push_back(OcTreeKey(static_cast<octomap::key_type>(kx),
                                      static_cast<octomap::key_type>(ky),
                                      static_cast<octomap::key_type>(kz)));
      }
      return;
    }
    if (size > kLeafCube) {
      const int h = size / 2;
      for (int child = 0; child < 8; ++child) {
        const int ca[3] = {a[0] + (child & 1 ? h : 0), a[1] + (child & 2 ? h : 0),
                           a[2] + (child & 4 ? h : 0)};
        if (ca[0] <= b[0] && ca[1] <= b[1] && ca[2] <= b[2]) self(self, ca, h);
      }
      return;
    }
    for (int kx = a[0]; kx <= b[0]; ++kx) {
      std::vector<OcTreeKey>& out = free_keys[static_cast<std::size_t>(kx - k0[0])];
      for (int ky = a[1]; ky <= b[1]; ++ky)
        for (int kz = a[2]; kz <= b[2]; ++kz)
          if (isFree(kx, ky, kz, reach) && !occupied.containsPacked(packedKey(kx, ky, kz)))
            out.push_back(OcTreeKey(static_cast<octomap::key_type>(kx),
                                    static_cast<octomap::key_type>(ky),
                                    static_cast<octomap::key_type>(kz)));
    }
  };
  std::atomic<int> next{0};
  auto work = [&](std::size_t) {
    for (int s = next++; s < slabs; s = next++)
      for (int ky = k0[1]; ky <= k1[1]; ky += kTopCube)
        for (int kz = k0[2]; kz <= k1[2]; kz += kTopCube) {
          const int a[3] = {k0[0] + s * kTopCube, ky, kz};
          visit(visit, a, kTopCube);
        }
  };
  runParallel(static_cast<std::size_t>(std::max(1, std::min(threads, slabs))), work);

  // The rays' parts beyond split, traced as the exact path traces (into per-thread key sets),
  // from where a ray reaches split less a half diagonal (no nearer point belongs to a voxel
  // centred beyond split); of their keys those centred beyond split.
  std::vector<FlatKeySet> traced;
  if (split2 < std::numeric_limits<double>::infinity()) {
    const double start = std::max(0.0, split - half_diagonal - slack);
    const std::size_t blocks = (n + kRayBlock - 1) / kRayBlock;
    traced.resize(std::max<std::size_t>(1, std::min<std::size_t>(threads, blocks)));
    std::atomic<std::size_t> next_block{0};
    runParallel(traced.size(), [&](std::size_t t) {
      FlatKeySet keys;  // (thread-local, moved out at the end: see constant.cpp)
      RecentKeys recent;
      for (std::size_t b = next_block++; b < blocks; b = next_block++)
        for (std::size_t p = b * kRayBlock; p < std::min(n, (b + 1) * kRayBlock); ++p) {
          if (!(beams[p].range > start)) continue;
          traceBeyond(space.tree(), set.origin, ray_at[p]->end, origin_key,
                      unpackKey(beams[p].end_key), start, [&](const OcTreeKey& key) {
            if (recent.seen(key)) return;
            const double c[3] = {centre(key[0], 0), centre(key[1], 1), centre(key[2], 2)};
            if (c[0] * c[0] + c[1] * c[1] + c[2] * c[2] >= split2) keys.insert(key);
          });
        }
      traced[t] = std::move(keys);
    });
  }
  stats.trace_ms += clock.lap();

  std::vector<KeyUpdate> updates = freeUpdates(traced, occupied, miss_log, threads);
  std::size_t total = updates.size() + occupied.size();
  for (const auto& layer : free_keys) total += layer.size();
  updates.reserve(total);
  for (const auto& layer : free_keys)
    for (const OcTreeKey& key : layer) updates.push_back(KeyUpdate{key, miss_log});
  stats.free_voxels = updates.size();
  occupied.forEach([&](const OcTreeKey& key) { updates.push_back(KeyUpdate{key, hit_log}); });
  stats.occupied_voxels = occupied.size();
  stats.partition_ms += clock.lap();
  return updates;
}

}  // namespace octofuse
