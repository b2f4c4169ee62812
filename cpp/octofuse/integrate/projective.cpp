// The projective free-space update for depth images (the fast path of insert_depth_image).
//
// Exact insertion traces every pixel's ray: ~40 voxel steps and a hash-set insert per step
// for a Kinect pixel at 0.05 m, ~96% of a frame's time. Here every voxel of the camera's
// frustum is visited once instead and decided from the (strided) depth image:
//  - free at once when a pixel near its projected centre (within 0.3 voxel edges per axis,
//    projected; the centre on the image) measured beyond the voxel's centre: that pixel's
//    ray crosses the voxel before its end;
//  - not free when no pixel within its silhouette's bound measured beyond its near corner;
//  - otherwise (voxels at depth edges and next to holes, a few per cent) by the slab test of
//    up to 16 x 16 of those pixels' rays against the voxel, which is what ray tracing does.
// No free key is ever produced twice, so no hash set is needed for free space. Occupied
// voxels are the end points' keys, exactly as in the exact path, and win over free.
//
// The frustum visited ends at the deepest depth the image holds (measured, or max_range for
// pixels without return), not at max_range, so the cost follows the scene. When even that
// frustum's bounding box has many more voxels than tracing every ray would visit (a few
// pixels without return and a far max_range, say), the frame goes the exact way instead:
// tracing is then the cheaper way to the same free space.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <optional>
#include <vector>

#include "octofuse/util/flat_table.hpp"
#include "octofuse/integrate/integrate.hpp"
#include "octofuse/rays/eight_pixels.hpp"
#include "octofuse/rays/sources.hpp"
#include "octofuse/util/large_array.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/recent_keys.hpp"
#include "octofuse/tree/sharded_update.hpp"
#include "octofuse/util/stopwatch.hpp"

namespace octofuse {

namespace {
using octomap::OcTreeKey;
using octomap::point3d;

constexpr float kNoInformation = -1.0f;
// The slab test samples windows wider than 2 kSamples pixels on a grid of about
// kSamples x kSamples.
constexpr long kSamples = 32;


// x clamped to [-1, n] (NaN to -1): pixel bounds computed from huge or infinite projections
// (voxel centres a hair in front of the camera) stay defined when cast to long, and give the
// same clamped windows as the exact values.
double pixelBound(double x, long n) { return !(x > -1.0) ? -1.0 : std::min(x, static_cast<double>(n)); }

// std::lround (half away from zero) without the libm call, for |x| < 2^52.
long roundHalfAway(double x) {
  long r = static_cast<long>(x);
  const double f = x - static_cast<double>(r);  // exact
  r += (f >= 0.5) - (f <= -0.5);
  return r;
}
// The image and its sparse table (below) live in buffers the calling thread keeps for its
// next frame (~12 MB at 640 x 480): fresh ones each frame cost a page fault per 4 kB.
// Tables above kKeptScratch floats (64 MB; images above ~2 Mpixels) are released after
// their frame instead.
constexpr std::size_t kKeptScratch = std::size_t{16} << 20;
// The sparse table's levels: blocks up to 16 x 16 pixels. Each level is a pass over the
// image (a frame's levels do not fit in a core's cache); the few windows wider than that
// (voxels near the camera) take more lookups of the top level instead (TUM frames at
// 0.05 m: 8.0 -> 7.0 ms a frame with 5 levels instead of 9, 2 threads).
constexpr std::size_t kTableLevels = 5;

std::vector<std::vector<float>>& scratchTable() {
  static thread_local std::vector<std::vector<float>> table;
  return table;
}

}  // namespace

template <typename T>
std::optional<std::vector<KeyUpdate>> integrateProjective(
    const KeySpace& space, const T* depth, std::size_t height, std::size_t width,
    const PinholeCamera& camera, const Pose& pose, const InsertOptions& options,
    LogOddsModel model, int threads, InsertStats& stats, ColorBatch* colors) {
  const double depth_scale = camera.depth_scale, fx = camera.fx, fy = camera.fy,
               cx = camera.cx, cy = camera.cy;
  const double min_range = options.min_range, max_range = *options.max_range;
  const std::size_t stride = options.stride;
  const bool ray_range = options.range_mode == RangeMode::kRay;
  const double* R = pose.rotation;
  const double* t = pose.translation;
  const double res = space.resolution();
  Stopwatch clock;
  const point3d origin = sensorOrigin(space, t[0], t[1], t[2], "pose puts the camera");
  const float hit_log = model.hit, miss_log = model.miss;

  // The strided image, in metres: measured depth, max_range where beyond it, or -1; the
  // end points' keys; and the cost of both ways (the frustum's bounding box, in voxels, and
  // the rays' steps). One pass over the pixels, in bands of rows on several threads.
  const std::size_t h = (height + stride - 1) / stride, w = (width + stride - 1) / stride;
  const long wl = static_cast<long>(w), hl = static_cast<long>(h);
  const double sfx = fx / stride, sfy = fy / stride, scx = cx / stride, scy = cy / stride;
  // camera-frame extent of the image at depth 1: the corners' |x| and |y| over z
  const double ax = std::max(std::abs(-0.5 - cx), std::abs(width - 0.5 - cx)) / fx;
  const double ay = std::max(std::abs(-0.5 - cy), std::abs(height - 0.5 - cy)) / fy;
  std::vector<std::vector<float>>& table = scratchTable();
  const KeptScratch<float> release{table, kKeptScratch};
  std::size_t levels = 1;
  while ((std::size_t{1} << levels) <= std::min(w, h) && levels < kTableLevels) ++levels;
  if (table.size() < levels) table.resize(levels);
  for (std::size_t k = 0; k < levels; ++k)
    if (table[k].size() != w * h) {
      table[k].assign(w * h, kNoInformation);
      table[k].shrink_to_fit();
    }
  std::vector<float>& image = table[0];
  std::fill(image.begin(), image.end(), kNoInformation);
  struct Band {
    InsertStats stats;
    FlatKeySet occupied;
    double deepest = 0.0, reach = 0.0;
  };
  std::vector<double> row_steps(h, 0.0);
  const std::size_t n_bands =
      std::max<std::size_t>(1, std::min<std::size_t>(threads, h * w / 16384));
  std::vector<Band> bands(n_bands);
  if (colors) colors->start(n_bands, h * w);
#ifdef OCTOFUSE_EIGHT_PIXELS
  const bool eight = vectorKernels() == VectorKernels::kAvx512;
  const BackProjection projection{depth_scale, fx, fy, cx, cy, min_range, max_range, ray_range,
                                  R, t, space.keyFactor(), space.keySafe()};
#endif
  runParallel(n_bands, [&](std::size_t b) {
    Band& band = bands[b];
    const std::size_t first_row = h * b / n_bands, end_row = h * (b + 1) / n_bands;
    std::optional<ColorWriter> color_points;
    if (colors)
      color_points.emplace(space, *colors, b, first_row * w);
    InsertStats st;
    FlatKeySet occupied_here;
    RecentKeys recent;
    PixelTotals totals;  // (the row's sums, the band's reach and deepest depth)
#ifdef OCTOFUSE_EIGHT_PIXELS
    std::vector<double> raw(eight ? w : 0);  // a row's depths, and its pixels eight at a time
    std::vector<EightPixels> row(eight ? w / 8 : 0);
#endif
    for (std::size_t v = first_row; v < end_row; ++v) {
      std::fill(std::begin(totals.partial), std::end(totals.partial), 0.0);
      totals.rays = 0;
      float* image_row = image.data() + v * w;
      // a measured pixel u's ray ending at depth_used: the row's sums and the reach
      auto account = [&](std::size_t u, double depth_used) {
        if (std::isfinite(depth_used)) {
          totals.reach = std::max(totals.reach, depth_used);
          totals.partial[u % 8] += depth_used;
          ++totals.rays;
        }
      };
      // its end `end` (key `key`), in the key range: the colour point and the hit (counted
      // by the callers)
      auto mark = [&](std::size_t u, bool hit, const point3d& end, const OcTreeKey& key) {
        // the exact path's colour rule: a hit, and with ray ranges not beyond max_range as
        // finishRays measures it (in float, from the sensor's float origin)
        // (with depth ranges the colour points are the hits: a key the colour table knew is
        // in the band's occupied set already)
        bool known = false;
        if (colors && (ray_range ? !((end - origin).norm() > max_range) : hit))
          known = !color_points->add(key, static_cast<std::uint32_t>(v * stride * width +
                                                                     u * stride)) &&
                  !ray_range;
        if (hit && !known && !recent.seen(key)) occupied_here.insert(key);
      };
      // its end, unless outside the key range (!ok: dropped)
      auto place = [&](std::size_t u, bool hit, double depth_used, bool ok, const point3d& end,
                       const OcTreeKey& key) {
        if (!ok) {
          ++st.dropped;
          return;
        }
        image_row[u] = static_cast<float>(depth_used);
        totals.deepest = std::max(totals.deepest, depth_used);
        ++(hit ? st.hits : st.free_rays);
        mark(u, hit, end, key);
      };
      // as in the exact path, a pixel whose ray ends outside the key range is dropped: the
      // measured end with ray ranges (cut at max_range afterwards), the end at max_range
      // with depth ranges
      auto endOf = [&](std::size_t u, double x, double y, double z, bool hit, point3d& end,
                       OcTreeKey& key) {
        double ex = x, ey = y, ez = z;
        if (!hit && !ray_range) {  // the exact path's end at depth max_range, computed alike
          ez = max_range;
          ex = (static_cast<double>(u * stride) - cx) * ez / fx;
          ey = (static_cast<double>(v * stride) - cy) * ez / fy;
        }
        const detail::WorldPoint e = detail::toWorld(pose, ex, ey, ez);
        return space.floatPoint(e.x, e.y, e.z, end) && space.toKey(end.x(), end.y(), end.z(), key);
      };
      // pixel u the scalar way: all: false for the end only (the rest done eight at a time)
      auto pixel = [&](std::size_t u, bool all) {
        const double z = static_cast<double>(depth[v * stride * width + u * stride]) / depth_scale;
        const double x = (static_cast<double>(u * stride) - cx) * z / fx;
        const double y = (static_cast<double>(v * stride) - cy) * z / fy;
        // the measured range in the chosen convention
        const double range = ray_range ? std::sqrt(x * x + y * y + z * z) : z;
        if (!(z > 0.0) || range < min_range) {
          ++st.no_information;
          return;
        }
        const bool hit = range <= max_range;
        // the depth at which the pixel's ray ends: measured, or where it reaches max_range
        const double depth_used = hit ? z : ray_range ? z * max_range / range : max_range;
        if (all) account(u, depth_used);
        point3d end;
        OcTreeKey key;
        const bool ok = endOf(u, x, y, z, hit, end, key);
        place(u, hit, depth_used, ok, end, key);
      };
      std::size_t u = 0;
#ifdef OCTOFUSE_EIGHT_PIXELS
      // eight pixels at once where the CPU runs the AVX-512 kernels: the same values, lane by
      // lane (the sums, the depths and the counts of no information in vectors; the lanes
      // outside the fast bound the scalar way), then the colour points and hits one by one
      if (eight) {
        const std::size_t groups = w / 8;
        const T* in = depth + v * stride * width;
        for (std::size_t i = 0; i < 8 * groups; ++i) raw[i] = static_cast<double>(in[i * stride]);
        backProjectRow(projection, raw.data(), groups, static_cast<double>(stride),
                       static_cast<double>(v * stride), row.data(), image_row, totals);
        for (std::size_t g = 0; g < groups; ++g, u += 8) {
          const EightPixels& e8 = row[g];
          st.no_information += static_cast<std::size_t>(__builtin_popcount(~e8.valid & 0xffu));
          st.hits += static_cast<std::size_t>(__builtin_popcount(e8.fast & e8.hit));
          st.free_rays += static_cast<std::size_t>(__builtin_popcount(e8.fast & ~e8.hit & 0xffu));
          // (in input order; a free ray is a colour point only with ray ranges)
          const unsigned marked = colors && ray_range ? e8.valid : e8.valid & (e8.hit | ~e8.fast);
          for (unsigned bits = marked & 0xffu; bits; bits &= bits - 1) {
            const int k = __builtin_ctz(bits);
            if (!((e8.fast >> k) & 1)) {
              pixel(u + static_cast<std::size_t>(k), false);
              continue;
            }
            mark(u + static_cast<std::size_t>(k), (e8.hit >> k) & 1,
                 point3d(e8.end[0][k], e8.end[1][k], e8.end[2][k]),
                 OcTreeKey(static_cast<octomap::key_type>(e8.key[0][k]),
                           static_cast<octomap::key_type>(e8.key[1][k]),
                           static_cast<octomap::key_type>(e8.key[2][k])));
          }
        }
      }
#endif
      for (; u < w; ++u) pixel(u, true);
      const double* p = totals.partial;
      const double depth_sum = ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7]));
      const double rays = static_cast<double>(totals.rays);
      // a ray to depth d takes about d (1 + ax + ay) / res + 1 steps (summed by row, so
      // that the total does not depend on the bands)
      row_steps[v] = depth_sum * (1.0 + ax + ay) / res + rays;
    }
    band.stats = st;
    band.occupied = std::move(occupied_here);
    band.deepest = totals.deepest;
    band.reach = totals.reach;
  });
  FlatKeySet occupied = std::move(bands[0].occupied);
  double deepest = 0.0;  // the largest depth in the image: no voxel beyond it is free
  double reach = 0.0, steps = 0.0;
  for (Band& band : bands) {
    stats.no_information += band.stats.no_information;
    stats.dropped += band.stats.dropped;
    stats.free_rays += band.stats.free_rays;
    stats.hits += band.stats.hits;
    deepest = std::max(deepest, band.deepest);
    reach = std::max(reach, band.reach);
    if (&band != &bands[0]) occupied.merge(band.occupied);
  }
  for (double row : row_steps) steps += row;
  {
    double box = 1.0;
    for (int i = 0; i < 3; ++i) {
      // the box's extent along world axis i: the camera axes' contributions at `reach`
      const double extent = reach * (std::abs(R[3 * i]) * 2 * ax + std::abs(R[3 * i + 1]) * 2 * ay +
                                     std::abs(R[3 * i + 2]));
      box *= std::min(extent / res + 3.0, 2.0 * kKeyOffset);
    }
    if (box > 8.0 * steps + 1e6) return std::nullopt;  // tracing the rays is cheaper
  }

  // The frustum's bounding box in keys: the origin and the image corners at the deepest
  // depth, a voxel wider on every side (centres projecting just outside the image, voxels
  // whose centre lies beyond the deepest depth but whose near part does not).
  double lo[3] = {t[0], t[1], t[2]}, hi[3] = {t[0], t[1], t[2]};
  for (double cu : {-0.5, static_cast<double>(w) - 0.5})
    for (double cv : {-0.5, static_cast<double>(h) - 0.5}) {
      const double x = (cu - scx) * deepest / sfx, y = (cv - scy) * deepest / sfy, z = deepest;
      for (int i = 0; i < 3; ++i) {
        const double c = R[3 * i] * x + R[3 * i + 1] * y + R[3 * i + 2] * z + t[i];
        lo[i] = std::min(lo[i], c);
        hi[i] = std::max(hi[i], c);
      }
    }
  const int key_max = 2 * kKeyOffset - 1;
  int k0[3], k1[3];
  for (int i = 0; i < 3; ++i) {
    // clamped in double: far corners must not overflow the int conversion
    k0[i] = static_cast<int>(std::clamp(std::floor(lo[i] / res) - 1.0 + kKeyOffset, 0.0,
                                        static_cast<double>(key_max)));
    k1[i] = static_cast<int>(std::clamp(std::floor(hi[i] / res) + 1.0 + kKeyOffset, 0.0,
                                        static_cast<double>(key_max)));
  }
  if (deepest <= 0.0) k1[0] = k0[0] - 1;  // nothing measured: nothing to clear

  // A square sparse table of the image (table[k] holds the max over 2^k x 2^k blocks), so
  // that the largest depth in any window takes a few overlapping block lookups. Holes (-1)
  // never free anything.
  // (level k is read only where its blocks fit in the image, all written here)
  for (std::size_t k = 1; k < levels; ++k) {
    const std::size_t half = std::size_t{1} << (k - 1), size = std::size_t{1} << k;
    const std::vector<float>& prev = table[k - 1];
    std::vector<float>& next = table[k];
    const std::size_t n_rows = h - size + 1;
    const std::size_t parts = std::max<std::size_t>(
        1, std::min<std::size_t>(threads, n_rows * w / 32768));
    runParallel(parts, [&](std::size_t part) {
      for (std::size_t v = n_rows * part / parts; v < n_rows * (part + 1) / parts; ++v)
        for (std::size_t u = 0; u + size <= w; ++u)
          next[v * w + u] = std::max(std::max(prev[v * w + u], prev[v * w + u + half]),
                                     std::max(prev[(v + half) * w + u], prev[(v + half) * w + u + half]));
    });
  }
  // the largest depth in the pixel rectangle [u0, u1] x [v0, v1] (inside the image)
  auto max_in = [&](long u0, long u1, long v0, long v1) -> float {
    const long sx = u1 - u0 + 1, sy = v1 - v0 + 1;
    // the largest block that fits: 2^k <= min(sx, sy), k a level of the table
    const int k = std::min(63 - __builtin_clzl(static_cast<unsigned long>(std::min(sx, sy))),
                           static_cast<int>(levels) - 1);
    const long size = 1L << k;
    const std::vector<float>& t = table[k];
    float best = kNoInformation;
    for (long bv = v0;; bv += size) {
      const long row = std::min(bv, v1 - size + 1);
      for (long bu = u0;; bu += size) {
        const long col = std::min(bu, u1 - size + 1);
        best = std::max(best, t[row * static_cast<long>(w) + col]);
        if (col + size > u1) break;
      }
      if (row + size > v1) break;
    }
    return best;
  };
  // The largest depth within r of (u, v) on the image; a centre within `r_outside` of the
  // image is moved onto it first (else none).
  auto max_depth = [&](double u, double v, double r, double r_outside) -> float {
    const double uc = std::clamp(u, 0.0, static_cast<double>(w) - 1.0);
    const double vc = std::clamp(v, 0.0, static_cast<double>(h) - 1.0);
    if (std::abs(uc - u) > r_outside || std::abs(vc - v) > r_outside) return kNoInformation;
    return max_in(std::max(0L, roundHalfAway(pixelBound(uc - r, wl))),
                  std::min(wl - 1, roundHalfAway(pixelBound(uc + r, wl))),
                  std::max(0L, roundHalfAway(pixelBound(vc - r, hl))),
                  std::min(hl - 1, roundHalfAway(pixelBound(vc + r, hl))));
  };
  const double focal = std::max(sfx, sfy);
  // The largest depth of the pixels within 0.3 voxel edges of a centre on the image, per
  // axis (in pixels: 0.3 res sfx / z and 0.3 res sfy / z; the window's bounds rounded
  // inwards): their rays pass within 0.3 sqrt(2) < 0.5 edges of the centre at its depth,
  // inside the ball the voxel holds, so they cross it. (A centre off the image: none.)
  auto inner_depth = [&](double u, double v, double z) -> float {
    if (!(u >= 0.0 && u <= w - 1.0 && v >= 0.0 && v <= h - 1.0)) return kNoInformation;
    const double ru = 0.3 * res * sfx / z, rv = 0.3 * res * sfy / z;
    const long u0 = std::max(0L, static_cast<long>(std::ceil(pixelBound(u - ru, wl))));
    const long u1 = std::min(wl - 1, static_cast<long>(std::floor(pixelBound(u + ru, wl))));
    const long v0 = std::max(0L, static_cast<long>(std::ceil(pixelBound(v - rv, hl))));
    const long v1 = std::min(hl - 1, static_cast<long>(std::floor(pixelBound(v + rv, hl))));
    if (u1 < u0 || v1 < v0) return kNoInformation;
    return max_in(u0, u1, v0, v1);
  };
  const double half_diagonal = 0.87 * res;
  // how far a voxel's corners reach in camera z from its centre's
  const double z_extent = 0.5 * res * (std::abs(R[2]) + std::abs(R[5]) + std::abs(R[8]));

  // The world direction of pixel (pu, pv)'s ray (camera z = 1) along axis i is
  // (col[i][pu] + row[i][pv]) + R[3i + 2]: R (dc) summed in the order R's rows give.
  std::vector<double> col_dir[3], row_dir[3];
  for (int i = 0; i < 3; ++i) {
    col_dir[i].resize(w);
    row_dir[i].resize(h);
    for (std::size_t pu = 0; pu < w; ++pu)
      col_dir[i][pu] = R[3 * i] * ((static_cast<double>(pu) - scx) / sfx);
    for (std::size_t pv = 0; pv < h; ++pv)
      row_dir[i][pv] = R[3 * i + 1] * ((static_cast<double>(pv) - scy) / sfy);
  }
  // Whether the ray of some pixel of the window crosses the voxel [lo, hi] before its end:
  // the slab test on up to 16 x 16 pixels of the window (a ray's parameter is its depth).
  // A pixel whose depth does not reach the voxel's nearest depth `z_near` cannot.
  // The pixels whose rays can cross the voxel centred at camera (x, y, z): those whose
  // centres lie in the bounding box of its corners' projections (a cube's silhouette is the
  // hull of its corners'), or, when a corner is not in front of the camera, within r of the
  // centre's projection (u, v).
  double corner[8][3];
  for (int c = 0; c < 8; ++c) {
    const double o[3] = {(c & 1 ? 0.5 : -0.5) * res, (c & 2 ? 0.5 : -0.5) * res,
                         (c & 4 ? 0.5 : -0.5) * res};
    for (int i = 0; i < 3; ++i) corner[c][i] = R[i] * o[0] + R[3 + i] * o[1] + R[6 + i] * o[2];
  }
  auto window = [&](double x, double y, double z, double u, double v, double r, long win[4]) {
    if (z - z_extent * (1.0 + 1e-9) > 1e-9 * res) {
      double u_lo = u, u_hi = u, v_lo = v, v_hi = v;
      for (const auto& c : corner) {
        const double cz = z + c[2];
        const double cu = sfx * (x + c[0]) / cz + scx, cv = sfy * (y + c[1]) / cz + scy;
        u_lo = std::min(u_lo, cu), u_hi = std::max(u_hi, cu);
        v_lo = std::min(v_lo, cv), v_hi = std::max(v_hi, cv);
      }
      win[0] = std::max(0L, static_cast<long>(std::ceil(pixelBound(u_lo - 1e-6, wl))));
      win[1] = std::min(wl - 1, static_cast<long>(std::floor(pixelBound(u_hi + 1e-6, wl))));
      win[2] = std::max(0L, static_cast<long>(std::ceil(pixelBound(v_lo - 1e-6, hl))));
      win[3] = std::min(hl - 1, static_cast<long>(std::floor(pixelBound(v_hi + 1e-6, hl))));
      return;
    }
    win[0] = std::max(0L, roundHalfAway(pixelBound(u - r, wl)));
    win[1] = std::min(wl - 1, roundHalfAway(pixelBound(u + r, wl)));
    win[2] = std::max(0L, roundHalfAway(pixelBound(v - r, hl)));
    win[3] = std::min(hl - 1, roundHalfAway(pixelBound(v + r, hl)));
  };
  // Whether the ray of some pixel of the window crosses the voxel [lo, hi] before its end:
  // the slab test (a ray's parameter is its depth) on every pixel of the window whose depth
  // passes the voxel's nearest depth `z_near` (no other can cross it); blocks of pixels that
  // all stop short of it are skipped by their maximum in the sparse table.
  auto crossed = [&](const long win[4], const double lo_w[3], const double hi_w[3],
                     double z_near) {
    const long u0 = win[0], u1 = win[1], v0 = win[2], v1 = win[3];
    if (u1 < u0 || v1 < v0) return false;
    const double lo_t[3] = {lo_w[0] - t[0], lo_w[1] - t[1], lo_w[2] - t[2]};
    const double hi_t[3] = {hi_w[0] - t[0], hi_w[1] - t[1], hi_w[2] - t[2]};
    auto ray_crosses = [&](long pu, long pv) {
      const float d = image[pv * w + pu];
      if (d == kNoInformation || d <= z_near) return false;
      double t_in = 0.0, t_out = d;
      for (int i = 0; i < 3 && t_in < t_out; ++i) {
        const double dw = (col_dir[i][pu] + row_dir[i][pv]) + R[3 * i + 2];
        if (std::abs(dw) < 1e-12) {
          if (t[i] < lo_w[i] || t[i] > hi_w[i]) t_in = t_out;
          continue;
        }
        const double inv = 1.0 / dw;
        double a = lo_t[i] * inv, b = hi_t[i] * inv;
        if (a > b) std::swap(a, b);
        t_in = std::max(t_in, a);
        t_out = std::min(t_out, b);
      }
      return t_in < t_out;
    };
    // large windows (voxels near the camera, coarse resolutions) are sampled on a grid of
    // about kSamples x kSamples pixels (testing every pixel of the windows the samples miss
    // doubled a TUM frame's time at 0.05 m and quadrupled it at 0.1 m)
    const long step = std::max(1L, std::max(u1 - u0, v1 - v0) / kSamples);
    if (step > 1) {
      for (long pv = v0; pv <= v1; pv += step)
        for (long pu = u0; pu <= u1; pu += step)
          if (ray_crosses(pu, pv)) return true;
      return false;
    }
    int k = 0;
    while (k < 3 && (2L << k) <= std::min(u1 - u0 + 1, v1 - v0 + 1) &&
           k + 1 < static_cast<int>(levels))
      ++k;
    const long size = 1L << k;
    const std::vector<float>& blocks = table[k];
    for (long bv = v0; bv <= v1; bv += size) {
      const long row = std::min(bv, v1 - size + 1);  // the last block overlaps the one before
      for (long bu = u0; bu <= u1; bu += size) {
        const long col = std::min(bu, u1 - size + 1);
        if (!(blocks[row * static_cast<long>(w) + col] > z_near)) continue;
        for (long pv = row; pv < row + size; ++pv)
          for (long pu = col; pu < col + size; ++pu)
            if (ray_crosses(pu, pv)) return true;
      }
    }
    return false;
  };

  // The voxels of a column (kx, ky) that can be free: a superset of those the tests below
  // let through, found from the column's line in camera coordinates instead of voxel by
  // voxel. A voxel is skipped below when its centre is not in front of the camera or lies
  // beyond the deepest depth, and when its centre projects more than `outer` pixels outside
  // the image (both windows then find no pixel). For a centre at depth z >= 8 half
  // diagonals, outer z <= (8/7) half_diagonal focal + z; in camera coordinates (x, y, z)
  // the image's four sides are the planes sfx x + (scx - u) z = 0 (u = 0, w - 1) and
  // likewise for y, and a centre within `outer` pixels of the image has each side's value
  // >= -outer z, so value + z >= -slack. Nearer centres are all kept. Each condition is
  // linear along the column; the kept range is the hull of the two, a voxel wider each side.
  const double z_far = deepest + half_diagonal;
  const double near_depth = 8.0 * half_diagonal;
  const double slack = (8.0 / 7.0) * half_diagonal * focal * 1.01 + 1e-6;
  auto columnRange = [&](double wx, double wy, int& lo, int& hi) {
    // camera coordinates along the column: c(wz) = a + b wz
    const double ax = R[0] * wx + R[3] * wy, bx = R[6];
    const double ay = R[1] * wx + R[4] * wy, by = R[7];
    const double az = R[2] * wx + R[5] * wy, bz = R[8];
    double in_lo = -std::numeric_limits<double>::infinity(), in_hi = -in_lo;
    bool empty = false;
    auto keep = [&](double a, double b, double bound, double& l, double& h, bool& none) {
      // a + b wz >= bound
      if (b > 0) l = std::max(l, (bound - a) / b);
      else if (b < 0) h = std::min(h, (bound - a) / b);
      else if (a < bound) none = true;
    };
    // 0 < z < z_far
    keep(az, bz, 0.0, in_lo, in_hi, empty);
    keep(-az, -bz, -z_far, in_lo, in_hi, empty);
    double near_lo = in_lo, near_hi = in_hi;
    bool near_empty = empty;
    keep(-az, -bz, -near_depth, near_lo, near_hi, near_empty);  // z <= near_depth
    // the four sides of the image, `slack` outside
    const double sides[4][3] = {{sfx, 0.0, scx}, {-sfx, 0.0, (w - 1.0) - scx},
                                {0.0, sfy, scy}, {0.0, -sfy, (h - 1.0) - scy}};
    for (const auto& n : sides)
      keep(n[0] * ax + n[1] * ay + n[2] * az + az, n[0] * bx + n[1] * by + n[2] * bz + bz, -slack,
           in_lo, in_hi, empty);
    empty = empty || !(in_lo <= in_hi);
    near_empty = near_empty || !(near_lo <= near_hi);
    if (empty && near_empty) {
      lo = 1, hi = 0;
      return;
    }
    const double wz_lo = std::min(empty ? near_lo : in_lo, near_empty ? in_lo : near_lo);
    const double wz_hi = std::max(empty ? near_hi : in_hi, near_empty ? in_hi : near_hi);
    // wz = (kz - 2^15 + 0.5) res - t[2]
    const double kz_lo = (wz_lo + t[2]) / res + kKeyOffset - 0.5;
    const double kz_hi = (wz_hi + t[2]) / res + kKeyOffset - 0.5;
    lo = kz_lo > k0[2] ? static_cast<int>(std::min(std::floor(kz_lo) - 1.0, double(k1[2]) + 1.0))
                       : k0[2];
    hi = kz_hi < k1[2] ? static_cast<int>(std::max(std::ceil(kz_hi) + 1.0, double(k0[2]) - 1.0))
                       : k1[2];
    lo = std::max(lo, k0[2]);
    hi = std::min(hi, k1[2]);
  };

  // Whether the voxel centred at (wx, wy, wz) (relative to the camera, world axes) is free.
  auto isFree = [&](double wx, double wy, double wz) {
    // camera coordinates: R^T (c - t)
    const double z = R[2] * wx + R[5] * wy + R[8] * wz;
    if (z <= 0.0 || z - half_diagonal >= deepest ||
        (ray_range ? std::sqrt(wx * wx + wy * wy + wz * wz) : z) >= max_range)
      return false;
    const double x = R[0] * wx + R[3] * wy + R[6] * wz;
    const double y = R[1] * wx + R[4] * wy + R[7] * wz;
    const double u = sfx * x / z + scx, v = sfy * y / z + scy;
    const float d_in = inner_depth(u, v, z);
    if (d_in != kNoInformation && z < d_in) return true;
    // the voxel's silhouette lies within its projected half-diagonal, taken at the voxel's
    // nearest depth (plus a pixel): no ray outside it crosses the voxel
    const double outer = half_diagonal * focal / std::max(z - half_diagonal, 0.01) + 1.0;
    const float d_out = max_depth(u, v, outer, outer);
    const double z_near = z - z_extent * (1.0 + 1e-9);  // the voxel's nearest depth
    if (d_out == kNoInformation || d_out <= z_near) return false;
    const double lo_w[3] = {wx + t[0] - res / 2, wy + t[1] - res / 2, wz + t[2] - res / 2};
    const double hi_w[3] = {lo_w[0] + res, lo_w[1] + res, lo_w[2] + res};
    long win[4];
    window(x, y, z, u, v, outer, win);
    return crossed(win, lo_w, hi_w, z_near);
  };

  // Whether no voxel of the brick of centres [c_lo, c_hi] (relative to the camera, world
  // axes) can be free, decided for the brick at once: when every centre is in front of the
  // camera and no pixel its voxels' silhouettes can reach measured beyond its nearest
  // depth. Each voxel's own test below (d_out, its window's largest depth, no deeper than
  // its nearest depth z_near) then fails too: the brick's window holds every voxel's, and
  // its depth bound lies below every voxel's (by a margin for rounding).
  auto brickHidden = [&](const double c_lo[3], const double c_hi[3]) {
    double z_min = std::numeric_limits<double>::infinity(), z_max = -z_min;
    double u_lo = z_min, u_hi = -z_min, v_lo = z_min, v_hi = -z_min;
    double cam[8][3];
    for (int c = 0; c < 8; ++c) {
      const double wx = c & 1 ? c_hi[0] : c_lo[0], wy = c & 2 ? c_hi[1] : c_lo[1],
                   wz = c & 4 ? c_hi[2] : c_lo[2];
      cam[c][0] = R[0] * wx + R[3] * wy + R[6] * wz;
      cam[c][1] = R[1] * wx + R[4] * wy + R[7] * wz;
      cam[c][2] = R[2] * wx + R[5] * wy + R[8] * wz;
      z_min = std::min(z_min, cam[c][2]);
      z_max = std::max(z_max, cam[c][2]);
    }
    if (z_max <= 0.0 || z_min - half_diagonal >= deepest) return true;  // every voxel skipped
    if (z_min - half_diagonal < 0.02) return false;  // next to the camera: voxel by voxel
    for (const auto& c : cam) {
      // the centres' projections lie in the hull of the corners' (all in front)
      const double u = sfx * c[0] / c[2] + scx, v = sfy * c[1] / c[2] + scy;
      u_lo = std::min(u_lo, u), u_hi = std::max(u_hi, u);
      v_lo = std::min(v_lo, v), v_hi = std::max(v_hi, v);
    }
    const double outer = half_diagonal * focal / (z_min - half_diagonal) + 2.0;
    if (u_lo > w - 1.0 + outer || u_hi < -outer || v_lo > h - 1.0 + outer || v_hi < -outer)
      return true;  // every voxel's centre too far outside the image
    // each voxel's windows lie around its centre moved onto the image (clamped: monotone,
    // so within the clamped hull), at most `outer` away
    const double cu_lo = std::clamp(u_lo, 0.0, w - 1.0), cu_hi = std::clamp(u_hi, 0.0, w - 1.0);
    const double cv_lo = std::clamp(v_lo, 0.0, h - 1.0), cv_hi = std::clamp(v_hi, 0.0, h - 1.0);
    const long u0 = std::max(0L, static_cast<long>(std::floor(pixelBound(cu_lo - outer, wl))));
    const long u1 = std::min(wl - 1, static_cast<long>(std::ceil(pixelBound(cu_hi + outer, wl))));
    const long v0 = std::max(0L, static_cast<long>(std::floor(pixelBound(cv_lo - outer, hl))));
    const long v1 = std::min(hl - 1, static_cast<long>(std::ceil(pixelBound(cv_hi + outer, hl))));
    const float reach = max_in(u0, u1, v0, v1);
    return reach == kNoInformation || reach <= z_min - z_extent * (1.0 + 1e-9) - 1e-7;
  };

  // Classify frustum voxels in bricks of kBrick^3 (bricks that cannot hold a free voxel
  // skipped at once), slabs of kBrick x layers shared among threads; each voxel's key goes
  // to its x layer's list, and layers are applied in x order.
  constexpr int kBrick = 4;
  const int layers = std::max(0, k1[0] - k0[0] + 1);
  const int slabs = (layers + kBrick - 1) / kBrick;
  std::vector<std::vector<OcTreeKey>> free_keys(layers);
  std::atomic<int> next{0};
  auto centre = [&](int k, int axis) { return (k - kKeyOffset + 0.5) * res - t[axis]; };
  auto work = [&](std::size_t) {
    for (int s = next++; s < slabs; s = next++) {
      const int kx0 = k0[0] + s * kBrick, kx1 = std::min(kx0 + kBrick - 1, k1[0]);
      for (int ky0 = k0[1]; ky0 <= k1[1]; ky0 += kBrick) {
        const int ky1 = std::min(ky0 + kBrick - 1, k1[1]);
        // the columns' ranges, and their hull
        int range_lo[kBrick][kBrick], range_hi[kBrick][kBrick];
        int z_lo = k1[2] + 1, z_hi = k0[2] - 1;
        for (int kx = kx0; kx <= kx1; ++kx)
          for (int ky = ky0; ky <= ky1; ++ky) {
            int& lo = range_lo[kx - kx0][ky - ky0];
            int& hi = range_hi[kx - kx0][ky - ky0];
            columnRange(centre(kx, 0), centre(ky, 1), lo, hi);
            if (lo <= hi) z_lo = std::min(z_lo, lo), z_hi = std::max(z_hi, hi);
          }
        for (int kz0 = z_lo; kz0 <= z_hi; kz0 += kBrick) {
          const int kz1 = std::min(kz0 + kBrick - 1, z_hi);
          const double c_lo[3] = {centre(kx0, 0), centre(ky0, 1), centre(kz0, 2)};
          const double c_hi[3] = {centre(kx1, 0), centre(ky1, 1), centre(kz1, 2)};
          if (brickHidden(c_lo, c_hi)) continue;
          for (int kx = kx0; kx <= kx1; ++kx) {
            std::vector<OcTreeKey>& out = free_keys[kx - k0[0]];
            const double wx = centre(kx, 0);
            for (int ky = ky0; ky <= ky1; ++ky) {
              const double wy = centre(ky, 1);
              const int lo = std::max(kz0, range_lo[kx - kx0][ky - ky0]);
              const int hi = std::min(kz1, range_hi[kx - kx0][ky - ky0]);
              for (int kz = lo; kz <= hi; ++kz)
                if (isFree(wx, wy, centre(kz, 2)))
                  out.push_back(OcTreeKey(static_cast<octomap::key_type>(kx),
                                          static_cast<octomap::key_type>(ky),
                                          static_cast<octomap::key_type>(kz)));
            }
          }
        }
      }
    }
  };
  const int n_threads = std::max(1, std::min(threads, slabs));
  runParallel(static_cast<std::size_t>(n_threads), work);
  stats.trace_ms += clock.lap();

  std::vector<KeyUpdate> updates;
  for (const auto& slab : free_keys)
    for (const OcTreeKey& key : slab)
      if (!occupied.contains(key)) updates.push_back(KeyUpdate{key, miss_log});
  stats.free_voxels = updates.size();
  occupied.forEach([&](const OcTreeKey& key) { updates.push_back(KeyUpdate{key, hit_log}); });
  stats.occupied_voxels = occupied.size();
  stats.partition_ms += clock.lap();
  return updates;
}

#define OCTOFUSE_INSTANTIATE_PROJECTIVE(T)                                                     \
  template std::optional<std::vector<KeyUpdate>> integrateProjective<T>(                       \
      const KeySpace&, const T*, std::size_t, std::size_t, const PinholeCamera&, const Pose&,  \
      const InsertOptions&, LogOddsModel, int, InsertStats&, ColorBatch*);
OCTOFUSE_INSTANTIATE_PROJECTIVE(float)
OCTOFUSE_INSTANTIATE_PROJECTIVE(double)
OCTOFUSE_INSTANTIATE_PROJECTIVE(std::uint16_t)
#undef OCTOFUSE_INSTANTIATE_PROJECTIVE

}  // namespace octofuse
