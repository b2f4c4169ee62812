// Eight rays' ends at once (AVX-512), for the kernels that take rays eight at a time (the
// trace's preparation, integrate/dense_trace.cpp; a colour insert's points, rays/colors.cpp):
// the ends' coordinates transposed from the rays' 16-byte records, and their keys by
// KeySpace::toKey's formula. Only for callers compiled for AVX-512 (F, DQ, VL) that checked
// the CPU runs it (util/vector_kernels.hpp).
#pragma once

#if defined(__x86_64__) && defined(__GNUC__)
#define OCTOFUSE_EIGHT_ENDS 1

#include <immintrin.h>

#include "octofuse/rays/key_space.hpp"
#include "octofuse/rays/rays.hpp"
#include "octofuse/util/vector_kernels.hpp"

OCTOFUSE_AVX512_BEGIN

namespace octofuse {

/// Rays [0, 8) of `rays`: their ends' x, y, z, each ray's index and hit bits as one 32-bit
/// lane (Ray's bit fields: the hit is the sign bit), and which are hits.
struct EightEnds {
  __m256 xyz[3];
  __m256i bits;
  __mmask8 hit;
};

inline EightEnds loadEightEnds(const Ray* rays) {
  const float* base = reinterpret_cast<const float*>(rays);
  const __m512 lo = _mm512_loadu_ps(base), hi = _mm512_loadu_ps(base + 16);
  const __m512i pick_xy =
      _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 1, 5, 9, 13, 17, 21, 25, 29);
  const __m512i pick_zw =
      _mm512_setr_epi32(2, 6, 10, 14, 18, 22, 26, 30, 3, 7, 11, 15, 19, 23, 27, 31);
  const __m512 xy = _mm512_permutex2var_ps(lo, pick_xy, hi);
  const __m512 zw = _mm512_permutex2var_ps(lo, pick_zw, hi);
  EightEnds out;
  out.xyz[0] = _mm512_castps512_ps256(xy);
  out.xyz[1] = _mm512_extractf32x8_ps(xy, 1);
  out.xyz[2] = _mm512_castps512_ps256(zw);
  out.bits = _mm256_castps_si256(_mm512_extractf32x8_ps(zw, 1));
  out.hit = _mm256_cmplt_epi32_mask(out.bits, _mm256_setzero_si256());
  return out;
}

/// The keys of eight float points (64-bit lanes, one axis each): toKey's, |c| < key_safe in
/// double, then floor(factor * c) + 2^15 in double. Returns the lanes where every coordinate
/// is below the bound (the others' keys are not toKey's: the caller takes toKey for them).
inline __mmask8 eightKeys(const KeySpace& space, const __m256 xyz[3], __m512i key[3]) {
  const __m512d safe = _mm512_set1_pd(space.keySafe());
  const __m512d factor = _mm512_set1_pd(space.keyFactor());
  __mmask8 near = 0xff;
  for (int a = 0; a < 3; ++a) {
    const __m512d c = _mm512_cvtps_pd(xyz[a]);
    near &= _mm512_cmp_pd_mask(_mm512_abs_pd(c), safe, _CMP_LT_OQ);
    const __m512d s = _mm512_mul_pd(factor, c);
    __m256i i = _mm512_cvttpd_epi32(s);
    const __mmask8 below = _mm512_cmp_pd_mask(s, _mm512_cvtepi32_pd(i), _CMP_LT_OQ);
    i = _mm256_mask_sub_epi32(i, below, i, _mm256_set1_epi32(1));
    key[a] = _mm512_cvtepi32_epi64(_mm256_add_epi32(i, _mm256_set1_epi32(kKeyOffset)));
  }
  return near;
}

}  // namespace octofuse

OCTOFUSE_AVX512_END

#endif
