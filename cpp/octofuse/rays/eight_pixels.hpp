// Eight pixels of a depth image row back-projected at once (AVX-512): each pixel's depth, the
// range rule, and its ray's end in the world with that end's float point and key, computed
// in the same double operations, in the same order, as the scalar code of the depth-image
// paths (projective.cpp's first pass), so that every lane's results are the scalar ones.
// Only for callers compiled for AVX-512 (F, DQ, VL) that checked the CPU runs it
// (util/vector_kernels.hpp).
#pragma once

#include <cstddef>
#include <cstdint>

namespace octofuse {

/// What a row's pixels add up to, and a band's extremes: one sum of the depths used per
/// column modulo 8 (the order of the additions the same eight at a time and one by one), the
/// measured pixels with a finite depth, the largest such depth, and the largest depth of an
/// end in the key range.
struct PixelTotals {
  double partial[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  std::size_t rays = 0;
  double reach = 0.0, deepest = 0.0;
};

}  // namespace octofuse

#if defined(__x86_64__) && defined(__GNUC__)
#define OCTOFUSE_EIGHT_PIXELS 1

#include <immintrin.h>

#include "octofuse/measurement.hpp"
#include "octofuse/rays/key_space.hpp"
#include "octofuse/util/vector_kernels.hpp"

namespace octofuse {

/// What the eight-pixel back-projection needs: the camera, the range rule and the pose.
struct BackProjection {
  double depth_scale, fx, fy, cx, cy;
  double min_range, max_range;
  bool ray_range;  ///< ranges along the ray (else depths)
  const double* rotation;
  const double* translation;
  double key_factor, key_safe;  ///< KeySpace::keyFactor(), keySafe()
};

/// Eight pixels' results, lane k for the pixel k columns on.
struct EightPixels {
  alignas(64) double depth_used[8];  ///< the depth at which the ray ends (measured or cut)
  alignas(32) float end[3][8];       ///< the end's float point (fast lanes)
  alignas(32) std::int32_t key[3][8];  ///< and its key (fast lanes)
  std::uint8_t valid;  ///< z > 0 and not below min_range (else: no information)
  std::uint8_t hit;    ///< not beyond max_range
  std::uint8_t fast;   ///< valid lanes whose end and key are here (the others: the scalar way)
};

OCTOFUSE_AVX512_BEGIN

/// Pixels at columns u, u + du, ..., u + 7 du of row v (pixel coordinates), depths `raw` (the
/// image's values, as doubles). A lane's end is the measured one, or with depth ranges the
/// one at depth max_range when beyond it; it is fast where the end's world point and its
/// float point are within the key space's fast bound (KeySpace::floatPoint, toKey).
inline void backProjectEight(const BackProjection& b, const double* raw, double u, double du,
                             double v, EightPixels& out) {
  const __m512d z = _mm512_div_pd(_mm512_loadu_pd(raw), _mm512_set1_pd(b.depth_scale));
  const __m512d cols = _mm512_add_pd(
      _mm512_set1_pd(u), _mm512_mul_pd(_mm512_set1_pd(du), _mm512_setr_pd(0, 1, 2, 3, 4, 5, 6, 7)));
  const __m512d ux = _mm512_sub_pd(cols, _mm512_set1_pd(b.cx));
  const __m512d vy = _mm512_set1_pd(v - b.cy);
  const __m512d fx = _mm512_set1_pd(b.fx), fy = _mm512_set1_pd(b.fy);
  __m512d x = _mm512_div_pd(_mm512_mul_pd(ux, z), fx);
  __m512d y = _mm512_div_pd(_mm512_mul_pd(vy, z), fy);
  const __m512d max_range = _mm512_set1_pd(b.max_range);
  __m512d range = z;
  if (b.ray_range)
    range = _mm512_sqrt_pd(_mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(x, x), _mm512_mul_pd(y, y)),
                                         _mm512_mul_pd(z, z)));
  const __mmask8 valid = _mm512_cmp_pd_mask(z, _mm512_setzero_pd(), _CMP_GT_OQ) &
                         ~_mm512_cmp_pd_mask(range, _mm512_set1_pd(b.min_range), _CMP_LT_OQ);
  const __mmask8 hit = _mm512_cmp_pd_mask(range, max_range, _CMP_LE_OQ);
  __m512d used;
  __m512d ez = z;
  if (b.ray_range) {
    used = _mm512_mask_mov_pd(_mm512_div_pd(_mm512_mul_pd(z, max_range), range), hit, z);
  } else {
    used = _mm512_mask_mov_pd(max_range, hit, z);
    const __mmask8 cut = valid & ~hit;  // (the end at depth max_range)
    if (cut != 0) {
      ez = _mm512_mask_mov_pd(z, cut, max_range);
      x = _mm512_mask_mov_pd(x, cut, _mm512_div_pd(_mm512_mul_pd(ux, max_range), fx));
      y = _mm512_mask_mov_pd(y, cut, _mm512_div_pd(_mm512_mul_pd(vy, max_range), fy));
    }
  }
  _mm512_store_pd(out.depth_used, used);
  const double* r = b.rotation;
  const double* t = b.translation;
  const __m512d safe = _mm512_set1_pd(b.key_safe), factor = _mm512_set1_pd(b.key_factor);
  __mmask8 near = 0xff;
  for (int a = 0; a < 3; ++a) {
    const __m512d w = _mm512_add_pd(
        _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(_mm512_set1_pd(r[3 * a]), x),
                                    _mm512_mul_pd(_mm512_set1_pd(r[3 * a + 1]), y)),
                      _mm512_mul_pd(_mm512_set1_pd(r[3 * a + 2]), ez)),
        _mm512_set1_pd(t[a]));
    near &= _mm512_cmp_pd_mask(_mm512_abs_pd(w), safe, _CMP_LT_OQ);
    const __m256 f = _mm512_cvtpd_ps(w);  // (round to nearest: static_cast<float>)
    _mm256_store_ps(out.end[a], f);
    const __m512d c = _mm512_cvtps_pd(f);
    near &= _mm512_cmp_pd_mask(_mm512_abs_pd(c), safe, _CMP_LT_OQ);
    const __m512d s = _mm512_mul_pd(factor, c);
    __m256i i = _mm512_cvttpd_epi32(s);
    const __mmask8 below = _mm512_cmp_pd_mask(s, _mm512_cvtepi32_pd(i), _CMP_LT_OQ);
    i = _mm256_mask_sub_epi32(i, below, i, _mm256_set1_epi32(1));
    _mm256_store_si256(reinterpret_cast<__m256i*>(out.key[a]),
                       _mm256_add_epi32(i, _mm256_set1_epi32(kKeyOffset)));
  }
  out.valid = valid;
  out.hit = hit;
  out.fast = valid & near;
}

/// backProjectEight on `groups` groups of eight pixels in a row, columns 0, du, 2 du, ... of
/// row v, depths raw[8 g...] (a row at once: the divisions of one group overlap the next's);
/// and for each measured pixel what PixelTotals sums up, and its depth used in `image` where
/// its lane is fast (the end in the key range).
inline void backProjectRow(const BackProjection& b, const double* raw, std::size_t groups,
                           double du, double v, EightPixels* out, float* image,
                           PixelTotals& totals) {
  __m512d partial = _mm512_loadu_pd(totals.partial);
  __m512d reach = _mm512_set1_pd(totals.reach), deepest = _mm512_set1_pd(totals.deepest);
  std::size_t rays = 0;
  for (std::size_t g = 0; g < groups; ++g) {
    EightPixels& e = out[g];
    backProjectEight(b, raw + 8 * g, static_cast<double>(8 * g) * du, du, v, e);
    const __m512d used = _mm512_load_pd(e.depth_used);
    // (finite: not NaN (0x01, 0x80) nor infinite (0x08, 0x10))
    const __mmask8 finite = e.valid & ~_mm512_fpclass_pd_mask(used, 0x99);
    partial = _mm512_mask_add_pd(partial, finite, partial, used);
    reach = _mm512_mask_max_pd(reach, finite, reach, used);
    rays += static_cast<std::size_t>(__builtin_popcount(finite));
    deepest = _mm512_mask_max_pd(deepest, e.fast, deepest, used);
    _mm256_mask_storeu_ps(image + 8 * g, e.fast, _mm512_cvtpd_ps(used));
  }
  _mm512_storeu_pd(totals.partial, partial);
  totals.reach = _mm512_reduce_max_pd(reach);
  totals.deepest = _mm512_reduce_max_pd(deepest);
  totals.rays += rays;
}

OCTOFUSE_AVX512_END

}  // namespace octofuse

#endif
