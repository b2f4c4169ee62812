// RayFinish's first test on eight rays at once (AVX-512), for the ray sources that make eight
// ends at a time (a cloud's points, a depth image's pixels): the rays that pass it are
// written by their source in input order without RayFinish::apply, and their ends' extent and
// L1 lengths are gathered here, lane by lane, where the order does not matter (the L1 sum is
// a visit estimate). Only for callers compiled for AVX-512 (F, DQ, VL) that checked the CPU
// runs it (util/vector_kernels.hpp).
#pragma once

#if defined(__x86_64__) && defined(__GNUC__)
#define OCTOFUSE_EIGHT_RAYS 1

#include <immintrin.h>

#include <algorithm>

#include "octofuse/rays/sources.hpp"
#include "octofuse/util/vector_kernels.hpp"

OCTOFUSE_AVX512_BEGIN

namespace octofuse {

/// The ends' extent and L1 lengths of the rays a source writes eight at a time, kept in
/// vectors and added to its writer's when it ends.
class EightRays {
 public:
  /// For rays written by `part` (with its finish, which cuts no ray: no Euclidean max range).
  explicit EightRays(detail::RayWriter& part) : part_(part) {
    const octomap::point3d& o = part.finish->origin();
    origin_[0] = _mm256_set1_ps(o.x());
    origin_[1] = _mm256_set1_ps(o.y());
    origin_[2] = _mm256_set1_ps(o.z());
    inverse_resolution_ = _mm512_set1_pd(part.finish->inverseResolution());
    for (int a = 0; a < 3; ++a) {
      lo_[a] = _mm256_set1_ps(part.extent.lo[a]);
      hi_[a] = _mm256_set1_ps(part.extent.hi[a]);
    }
  }
  EightRays(const EightRays&) = delete;
  EightRays& operator=(const EightRays&) = delete;
  /// Adds the extent and lengths to the writer's.
  ~EightRays() {
    alignas(32) float l[8], h[8];
    for (int a = 0; a < 3; ++a) {
      _mm256_store_ps(l, lo_[a]);
      _mm256_store_ps(h, hi_[a]);
      for (int k = 0; k < 8; ++k) {
        part_.extent.lo[a] = std::min(part_.extent.lo[a], l[k]);
        part_.extent.hi[a] = std::max(part_.extent.hi[a], h[k]);
      }
    }
    part_.extent.l1 += _mm512_reduce_add_pd(l1_);
  }

  /// Of the rays to the eight float ends `end` (lanes `fast`: within the key space's fast
  /// bounds, so in the key range), those RayFinish::apply lets through without its exact
  /// test (d = end - origin in float: |d|^2 >= 1e-30, its L1 length a safe number of keys);
  /// their extent and lengths are counted here. The caller writes them (RayWriter::store)
  /// and counts them; the other lanes go to RayWriter::add.
  __mmask8 pass(const __m256 end[3], __mmask8 fast) {
    const __m256 abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
    __m256 d[3];
    for (int a = 0; a < 3; ++a) d[a] = _mm256_sub_ps(end[a], origin_[a]);
    const __m256 l1 = _mm256_add_ps(
        _mm256_add_ps(_mm256_and_ps(d[0], abs_mask), _mm256_and_ps(d[1], abs_mask)),
        _mm256_and_ps(d[2], abs_mask));
    const __m256 norm_sq =
        _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(d[0], d[0]), _mm256_mul_ps(d[1], d[1])),
                      _mm256_mul_ps(d[2], d[2]));
    const __m512d l1_d = _mm512_cvtps_pd(l1);
    const __mmask8 direct =
        fast & _mm256_cmp_ps_mask(norm_sq, _mm256_set1_ps(1e-30f), _CMP_GE_OQ) &
        _mm512_cmp_pd_mask(_mm512_mul_pd(l1_d, inverse_resolution_),
                           _mm512_set1_pd(static_cast<double>(kMaxRayKeys) - 8.0), _CMP_LT_OQ);
    for (int a = 0; a < 3; ++a) {
      lo_[a] = _mm256_mask_min_ps(lo_[a], direct, lo_[a], end[a]);
      hi_[a] = _mm256_mask_max_ps(hi_[a], direct, hi_[a], end[a]);
    }
    l1_ = _mm512_mask_add_pd(l1_, direct, l1_, l1_d);
    return direct;
  }

 private:
  detail::RayWriter& part_;
  __m256 origin_[3];
  __m512d inverse_resolution_;
  __m256 lo_[3], hi_[3];
  __m512d l1_ = _mm512_setzero_pd();
};

}  // namespace octofuse

OCTOFUSE_AVX512_END

#endif
