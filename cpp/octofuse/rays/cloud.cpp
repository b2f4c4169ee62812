// The point-cloud ray source: world-frame points seen from an origin (OctoMap's
// insertPointCloud input), and what every source shares.
#include "octofuse/rays/sources.hpp"

#include <limits>

#include "octofuse/rays/eight_ends.hpp"
#include "octofuse/rays/eight_rays.hpp"
#include "octofuse/util/vector_kernels.hpp"

namespace octofuse {

void detail::checkCount(std::size_t n, const char* what) {
  if (n > kMaxRayInputs)
    throw InvalidArgument(std::string("too many ") + what + " for one insert (" +
                          std::to_string(n) + "; at most 2^31 - 1)");
}

octomap::point3d sensorOrigin(const KeySpace& space, double x, double y, double z,
                              const char* what) {
  octomap::point3d origin;
  if (!space.floatPoint(x, y, z, origin)) {
    std::ostringstream msg;
    msg << what << " outside the map's key range (+-" << space.extent()
        << " m, or not finite)";
    throw InvalidArgument(msg.str());
  }
  return origin;
}

namespace {

// The cloud's points [i, to) one by one.
template <typename T>
[[gnu::always_inline]] inline void addPoints(const KeySpace& space, const T* xyz, std::size_t i,
                                             std::size_t to, const float* sigma,
                                             detail::RayWriter& out) {
  for (; i < to; ++i) {
    octomap::point3d p;
    if (!space.floatPoint(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], p)) {
      ++out.stats.dropped;  // non-finite or outside the key range
      continue;
    }
    out.add(p, static_cast<std::uint32_t>(i), true,
            sigma ? detail::measuredSigma(sigma, i) : 0.0f);
  }
}

#ifdef OCTOFUSE_EIGHT_ENDS
OCTOFUSE_AVX512_BEGIN

// Eight points' coordinates (x, y, z apart) from xyz triples, in double.
inline void loadEight(const float* xyz, __m512d c[3]) {
  const __m512 a = _mm512_loadu_ps(xyz), b = _mm512_maskz_loadu_ps(0xff, xyz + 16);
  const __m512i pick[3] = {
      _mm512_setr_epi32(0, 3, 6, 9, 12, 15, 18, 21, 0, 0, 0, 0, 0, 0, 0, 0),
      _mm512_setr_epi32(1, 4, 7, 10, 13, 16, 19, 22, 0, 0, 0, 0, 0, 0, 0, 0),
      _mm512_setr_epi32(2, 5, 8, 11, 14, 17, 20, 23, 0, 0, 0, 0, 0, 0, 0, 0)};
  for (int k = 0; k < 3; ++k)
    c[k] = _mm512_cvtps_pd(_mm512_castps512_ps256(_mm512_permutex2var_ps(a, pick[k], b)));
}
inline void loadEight(const double* xyz, __m512d c[3]) {
  const __m512d a = _mm512_loadu_pd(xyz), b = _mm512_loadu_pd(xyz + 8),
                d = _mm512_loadu_pd(xyz + 16);
  // lanes 0-7 of a | b (indices 0-15), then d's (8-15 of the second pair)
  const __m512i lo[3] = {_mm512_setr_epi64(0, 3, 6, 9, 12, 15, 0, 0),
                         _mm512_setr_epi64(1, 4, 7, 10, 13, 0, 0, 0),
                         _mm512_setr_epi64(2, 5, 8, 11, 14, 0, 0, 0)};
  const __m512i hi[3] = {_mm512_setr_epi64(0, 1, 2, 3, 4, 5, 10, 13),
                         _mm512_setr_epi64(0, 1, 2, 3, 4, 8, 11, 14),
                         _mm512_setr_epi64(0, 1, 2, 3, 4, 9, 12, 15)};
  for (int k = 0; k < 3; ++k)
    c[k] = _mm512_permutex2var_pd(_mm512_permutex2var_pd(a, lo[k], b), hi[k], d);
}

// A discretized cloud's points (without colours or σ) [from, to), 64 at a time (AVX-512):
// floatPoint's fast case (|c| below toKey's bound in double, then the float point) and
// toKey of the float point eight at a time, and a point whose voxel is the previous or the
// one before's (neighbouring points share voxels, or alternate between two) skipped there:
// it is not its voxel's first ray, the one discretize keeps. The others take the recent-
// voxel test one by one, in input order, and so do the points outside the fast case.
template <typename T>
void addDiscreteEight(const KeySpace& space, const T* xyz, std::size_t from, std::size_t to,
                      detail::RayWriter& out) {
  constexpr std::size_t kBlock = 64;
  alignas(64) std::uint64_t packed[kBlock];
  alignas(64) float ends[3][kBlock];
  const __m512d safe = _mm512_set1_pd(space.keySafe());
  __m512i last = _mm512_setzero_si512();  // the previous group's keys
  unsigned last_near = 0;                 // (none yet)
  std::size_t i = from;
  for (; i + kBlock <= to; i += kBlock) {
    std::uint64_t fast = 0, test = 0;
    for (std::size_t g = 0; g < kBlock / 8; ++g) {
      __m512d c[3];
      loadEight(xyz + 3 * (i + 8 * g), c);
      __mmask8 near = 0xff;
      __m256 f[3];
      for (int a = 0; a < 3; ++a) {
        near &= _mm512_cmp_pd_mask(_mm512_abs_pd(c[a]), safe, _CMP_LT_OQ);
        f[a] = _mm512_cvtpd_ps(c[a]);
        _mm256_store_ps(ends[a] + 8 * g, f[a]);
      }
      __m512i key[3];
      near &= eightKeys(space, f, key);
      const __m512i code = _mm512_or_si512(
          _mm512_or_si512(key[0], _mm512_slli_epi64(key[1], 16)), _mm512_slli_epi64(key[2], 32));
      _mm512_store_si512(packed + 8 * g, code);
      // the voxels of the point before and the one before that (across groups: the masks
      // line up as alignr lines up the previous group's keys and this one's); only where
      // that point is in the fast case (another's key here is no key: a point beyond the
      // key range packs to anything)
      const unsigned both = last_near | (static_cast<unsigned>(near) << 8);
      const __mmask8 near1 = static_cast<__mmask8>(near & (both >> 7));
      const __mmask8 near2 = static_cast<__mmask8>(near & (both >> 6));
      const __mmask8 repeat =
          _mm512_mask_cmpeq_epi64_mask(near1, code, _mm512_alignr_epi64(code, last, 7)) |
          _mm512_mask_cmpeq_epi64_mask(near2, code, _mm512_alignr_epi64(code, last, 6));
      fast |= std::uint64_t{near} << (8 * g);
      test |= std::uint64_t{static_cast<__mmask8>(near & ~repeat)} << (8 * g);
      last = code;
      last_near = near;
    }
    for (std::uint64_t todo = test | ~fast; todo; todo &= todo - 1) {
      const unsigned k = static_cast<unsigned>(__builtin_ctzll(todo));
      if (fast >> k & 1) {
        if (!out.repeatsPacked(packed[k]))
          out.addRay(octomap::point3d(ends[0][k], ends[1][k], ends[2][k]),
                     static_cast<std::uint32_t>(i + k));
      } else {
        addPoints(space, xyz, i + k, i + k + 1, nullptr, out);
      }
    }
  }
  addPoints(space, xyz, i, to, nullptr, out);
}

// A cloud's points [from, to) without σ or a Euclidean cut, eight at a time (AVX-512):
// floatPoint's fast case (|c| below toKey's bound in double, then the float point, below it
// too) and RayFinish's first test (EightRays) in vectors; the points that pass are written
// here, the others by RayWriter::add (RayFinish's exact test) or, outside the fast case,
// addPoints; all in input order.
template <typename T>
void addPointsEight(const KeySpace& space, const T* xyz, std::size_t from, std::size_t to,
                    detail::RayWriter& out) {
  const __m512d safe = _mm512_set1_pd(space.keySafe());
  std::size_t i = from;
  {
    EightRays rays(out);
    alignas(32) float ends[3][8];
    for (; i + 8 <= to; i += 8) {
      __m512d c[3];
      loadEight(xyz + 3 * i, c);
      __mmask8 fast = 0xff;
      __m256 f[3];
      for (int a = 0; a < 3; ++a) {
        fast &= _mm512_cmp_pd_mask(_mm512_abs_pd(c[a]), safe, _CMP_LT_OQ);
        f[a] = _mm512_cvtpd_ps(c[a]);
        fast &= _mm512_cmp_pd_mask(_mm512_abs_pd(_mm512_cvtps_pd(f[a])), safe, _CMP_LT_OQ);
        _mm256_store_ps(ends[a], f[a]);
      }
      const __mmask8 direct = rays.pass(f, fast);
      for (unsigned k = 0; k < 8; ++k) {
        const std::uint32_t index = static_cast<std::uint32_t>(i + k);
        const octomap::point3d p(ends[0][k], ends[1][k], ends[2][k]);
        if ((direct >> k) & 1) {
          detail::RayWriter::store(out.rays + out.count, p, index, true);
          ++out.count;
          ++out.stats.hits;
        } else if ((fast >> k) & 1) {
          out.add(p, index, true, 0.0f);
        } else {
          addPoints(space, xyz, i + k, i + k + 1, nullptr, out);
        }
      }
    }
  }
  addPoints(space, xyz, i, to, nullptr, out);
}

OCTOFUSE_AVX512_END
#endif

}  // namespace

template <typename T>
RaySet cloudRays(const KeySpace& space, const T* xyz, std::size_t n, const double origin[3],
                 const InsertOptions& options, const InsertExtras& extras, int threads) {
  detail::checkCount(n, "points");
  const float* sigma = extras.sigma;
  RaySet set;
  set.origin = sensorOrigin(space, origin[0], origin[1], origin[2], "origin is");
  set.cut_range = options.max_range ? *options.max_range : -1.0;
  detail::fillInParallel(space, set, {n, 1, 65536}, sigma != nullptr, options.discretize,
                         extras.rgb, threads,
                         [&](std::size_t begin, std::size_t end, detail::RayWriter& chunk) {
    detail::RayWriter out = chunk;  // (a local: its count stays in a register)
#ifdef OCTOFUSE_EIGHT_ENDS
    if (out.discrete && !out.colors && !sigma && vectorKernels() == VectorKernels::kAvx512) {
      addDiscreteEight(space, xyz, begin, end, out);
      chunk = out;
      return;
    }
#endif
#ifdef OCTOFUSE_EIGHT_RAYS
    if (!out.discrete && out.finish && !sigma && !(set.cut_range > 0.0) &&
        vectorKernels() == VectorKernels::kAvx512) {
      addPointsEight(space, xyz, begin, end, out);
      chunk = out;
      return;
    }
#endif
    addPoints(space, xyz, begin, end, sigma, out);
    chunk = out;
  });
  return set;
}

template RaySet cloudRays<float>(const KeySpace&, const float*, std::size_t, const double*,
                                 const InsertOptions&, const InsertExtras&, int);
template RaySet cloudRays<double>(const KeySpace&, const double*, std::size_t, const double*,
                                  const InsertOptions&, const InsertExtras&, int);

}  // namespace octofuse
