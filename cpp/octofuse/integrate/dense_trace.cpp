#include "octofuse/util/vector_kernels.hpp"
#include "octofuse/integrate/dense_trace.hpp"
#include "octofuse/rays/eight_ends.hpp"
#include "octofuse/integrate/ray_trace.hpp"
#include "octofuse/util/large_array.hpp"
#include "octofuse/util/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <new>
#include <vector>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define OCTOFUSE_AVX2_TRACE 1
#endif

namespace octofuse {

using octomap::OcTreeKey;

KeyBox keyBoxOf(const KeySpace& space, const RaySet& set, OcTreeKey& origin_key,
                std::uint64_t& visits) {
  // a key is monotone in its coordinate: the box's keys are those of the ends' extremes
  // (finishRays measured them)
  const octomap::point3d& o = set.origin;
  const RaySet::Extent& all = set.extent;
  OcTreeKey key_lo, key_hi;
  space.toKey(o.x(), o.y(), o.z(), origin_key);
  space.toKey(all.lo[0], all.lo[1], all.lo[2], key_lo);  // (finishRays checked every end)
  space.toKey(all.hi[0], all.hi[1], all.hi[2], key_hi);
  visits = static_cast<std::uint64_t>(all.l1 / space.resolution());
  return KeyBox::between(key_lo, key_hi, 1);
}

namespace {

// The rays of a block prepared for the vector trace, structure of arrays: computeRayKeys'
// start (tMax, tDelta, length) and, as bit-index steps, each axis's step and the end key.
struct PreparedRays {
  std::vector<double> t0, t1, t2, d0, d1, d2, length;
  std::vector<std::int64_t> i0, i1, i2, end;
  std::size_t size = 0;
  void resize(std::size_t n) {
    for (auto* v : {&t0, &t1, &t2, &d0, &d1, &d2, &length}) v->resize(n);
    for (auto* v : {&i0, &i1, &i2, &end}) v->resize(n);
  }
};

// Whether a lane's traversal stopped inside the box (at the end key, or at the key past the
// ray's length that the length rule refused): on each axis the steps taken, (tMax - tMax at the
// start) / tDelta (a whole number up to the additions' rounding, far below half a step), at
// most the steps from the origin's key to the box's side. Then the whole traversal was inside
// (every axis moves one way), and the lane's marks are the keys computeRayKeys gives.
bool stoppedInBox(const KeyBox& box, const OcTreeKey& origin_key, const double t_now[3],
                  const double t_start[3], const double t_delta[3], const std::int64_t inc[3]) {
  for (int d = 0; d < 3; ++d) {
    if (inc[d] == 0) continue;  // an axis the ray does not move along
    const int room = inc[d] > 0 ? box.lo[d] + static_cast<int>(box.n[d]) - 1 - origin_key[d]
                                : origin_key[d] - box.lo[d];
    if (!(t_now[d] < t_start[d] + (room + 0.5) * t_delta[d])) return false;
  }
  return true;
}

#ifdef OCTOFUSE_AVX2_TRACE
#pragma GCC push_options
#pragma GCC target("avx2,bmi2")

// computeRayKeys' incremental phase on four rays at once. Per lane and step: the axis test
// t0 < t1 ? (t0 < t2 ? x : z) : (t1 < t2 ? y : z) as masks, tMax += tDelta on that axis (0.0
// added to the others, which leaves them unchanged), the bit index moved by the axis's step;
// then the two stopping rules (the end key reached; the smallest tMax past the length); a
// lane still going marks its key. A lane that stops takes the next ray.
bool traceLanes(const PreparedRays& rays, std::int64_t origin_index, const OcTreeKey& origin_key,
                KeyBitmap& bitmap) {
  const KeyBox& box = bitmap.box();
  const std::uint64_t sink = bitmap.bits();
  const __m256i lane_mask[4] = {_mm256_setr_epi64x(-1, 0, 0, 0), _mm256_setr_epi64x(0, -1, 0, 0),
                                _mm256_setr_epi64x(0, 0, -1, 0), _mm256_setr_epi64x(0, 0, 0, -1)};
  __m256d t0 = _mm256_setzero_pd(), t1 = t0, t2 = t0, d0 = t0, d1 = t0, d2 = t0, len = t0;
  __m256i idx = _mm256_set1_epi64x(origin_index), end = _mm256_set1_epi64x(-1);
  __m256i i0 = _mm256_setzero_si256(), i1 = i0, i2 = i0;
  std::size_t next = 0, lane_ray[4] = {0, 0, 0, 0};
  int dead = 0;
  auto take = [&](int j) {
    if (next >= rays.size) {
      dead |= 1 << j;
      return;
    }
    const std::size_t r = lane_ray[j] = next++;
    const __m256d m = _mm256_castsi256_pd(lane_mask[j]);
    const __m256i mi = lane_mask[j];
    t0 = _mm256_blendv_pd(t0, _mm256_set1_pd(rays.t0[r]), m);
    t1 = _mm256_blendv_pd(t1, _mm256_set1_pd(rays.t1[r]), m);
    t2 = _mm256_blendv_pd(t2, _mm256_set1_pd(rays.t2[r]), m);
    d0 = _mm256_blendv_pd(d0, _mm256_set1_pd(rays.d0[r]), m);
    d1 = _mm256_blendv_pd(d1, _mm256_set1_pd(rays.d1[r]), m);
    d2 = _mm256_blendv_pd(d2, _mm256_set1_pd(rays.d2[r]), m);
    len = _mm256_blendv_pd(len, _mm256_set1_pd(rays.length[r]), m);
    idx = _mm256_blendv_epi8(idx, _mm256_set1_epi64x(origin_index), mi);
    end = _mm256_blendv_epi8(end, _mm256_set1_epi64x(rays.end[r]), mi);
    i0 = _mm256_blendv_epi8(i0, _mm256_set1_epi64x(rays.i0[r]), mi);
    i1 = _mm256_blendv_epi8(i1, _mm256_set1_epi64x(rays.i1[r]), mi);
    i2 = _mm256_blendv_epi8(i2, _mm256_set1_epi64x(rays.i2[r]), mi);
  };
  for (int j = 0; j < 4; ++j) take(j);
  alignas(32) std::int64_t lanes[4];
  alignas(32) double tx[4], ty[4], tz[4];
  std::uint64_t* const words = bitmap.data();
  auto markLane = [&](int j) {
    auto i = static_cast<std::uint64_t>(lanes[j]);
    if (i >= sink) i = sink;  // left the box: caught when the lane stops
    KeyBitmap::mark(words, i);
  };
  while (dead != 15) {
    const __m256d lt01 = _mm256_cmp_pd(t0, t1, _CMP_LT_OQ);
    const __m256d mx = _mm256_and_pd(lt01, _mm256_cmp_pd(t0, t2, _CMP_LT_OQ));
    const __m256d my = _mm256_andnot_pd(lt01, _mm256_cmp_pd(t1, t2, _CMP_LT_OQ));
    const __m256d mxy = _mm256_or_pd(mx, my);
    t0 = _mm256_add_pd(t0, _mm256_and_pd(mx, d0));
    t1 = _mm256_add_pd(t1, _mm256_and_pd(my, d1));
    t2 = _mm256_add_pd(t2, _mm256_andnot_pd(mxy, d2));
    const __m256i inc =
        _mm256_or_si256(_mm256_or_si256(_mm256_and_si256(_mm256_castpd_si256(mx), i0),
                                        _mm256_and_si256(_mm256_castpd_si256(my), i1)),
                        _mm256_andnot_si256(_mm256_castpd_si256(mxy), i2));
    idx = _mm256_add_epi64(idx, inc);
    const __m256d t_min = _mm256_min_pd(_mm256_min_pd(t0, t1), t2);
    const __m256d stop = _mm256_or_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(idx, end)),
                                      _mm256_cmp_pd(t_min, len, _CMP_GT_OQ));
    const int stopped = _mm256_movemask_pd(stop) | dead;
    _mm256_store_si256(reinterpret_cast<__m256i*>(lanes), idx);
    if (stopped == 0) [[likely]] {
      markLane(0);
      markLane(1);
      markLane(2);
      markLane(3);
      continue;
    }
    for (int j = 0; j < 4; ++j)
      if (!(stopped >> j & 1)) markLane(j);
    _mm256_store_pd(tx, t0);
    _mm256_store_pd(ty, t1);
    _mm256_store_pd(tz, t2);
    for (int j = 0; j < 4; ++j) {
      if (!((stopped & ~dead) >> j & 1)) continue;
      const std::size_t r = lane_ray[j];
      const double now[3] = {tx[j], ty[j], tz[j]};
      const double start[3] = {rays.t0[r], rays.t1[r], rays.t2[r]};
      const double delta[3] = {rays.d0[r], rays.d1[r], rays.d2[r]};
      const std::int64_t steps[3] = {rays.i0[r], rays.i1[r], rays.i2[r]};
      if (!stoppedInBox(box, origin_key, now, start, delta, steps)) return false;
      take(j);
    }
  }
  return true;
}


// computeRayKeys' initialisation (rayStart) of four rays at once, operation for operation:
// float direction, its float squared norm, the double square root cast to float, the float
// division; per axis the voxel border (the origin's key is every ray's), tMax and tDelta in
// double. Writes rays [n, n + 4) of `out`; a ray whose end key is the origin's (an empty ray
// for computeRayKeys) gets a lane that stops at its first step without a mark.
void startFour(const octomap::OcTree& tree, const octomap::point3d& origin,
               const OcTreeKey& origin_key, const Ray* rays, const bool trivial[4],
               const std::int64_t stride[3], const std::int64_t end_index[4],
               PreparedRays& out, std::size_t n) {
  const double resolution = tree.getResolution();
  const __m128 ex = _mm_setr_ps(rays[0].end.x(), rays[1].end.x(), rays[2].end.x(), rays[3].end.x());
  const __m128 ey = _mm_setr_ps(rays[0].end.y(), rays[1].end.y(), rays[2].end.y(), rays[3].end.y());
  const __m128 ez = _mm_setr_ps(rays[0].end.z(), rays[1].end.z(), rays[2].end.z(), rays[3].end.z());
  __m128 dx = _mm_sub_ps(ex, _mm_set1_ps(origin.x()));
  __m128 dy = _mm_sub_ps(ey, _mm_set1_ps(origin.y()));
  __m128 dz = _mm_sub_ps(ez, _mm_set1_ps(origin.z()));
  // Vector3::norm: sqrt(double(x*x + y*y + z*z)), the sum in float, left to right
  const __m128 norm_sq =
      _mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)), _mm_mul_ps(dz, dz));
  const __m128 length = _mm256_cvtpd_ps(_mm256_sqrt_pd(_mm256_cvtps_pd(norm_sq)));
  dx = _mm_div_ps(dx, length);
  dy = _mm_div_ps(dy, length);
  dz = _mm_div_ps(dz, length);
  const __m128 dirs[3] = {dx, dy, dz};
  const __m256d big = _mm256_set1_pd(std::numeric_limits<double>::max());
  const __m256d res = _mm256_set1_pd(resolution);
  __m256d t_max[3], t_delta[3];
  __m256i inc[3];
  for (int i = 0; i < 3; ++i) {
    const double centre = tree.keyToCoord(origin_key[i]);
    double up = centre, down = centre;
    up += static_cast<float>(1 * resolution * 0.5);
    down += static_cast<float>(-1 * resolution * 0.5);
    const __m256d dir = _mm256_cvtps_pd(dirs[i]);
    const __m256d zero = _mm256_setzero_pd();
    const __m256d pos = _mm256_cmp_pd(dir, zero, _CMP_GT_OQ);
    const __m256d neg = _mm256_cmp_pd(dir, zero, _CMP_LT_OQ);
    const __m256d moves = _mm256_or_pd(pos, neg);
    const __m256d border = _mm256_blendv_pd(_mm256_set1_pd(down), _mm256_set1_pd(up), pos);
    const __m256d num = _mm256_sub_pd(border, _mm256_set1_pd(static_cast<double>(origin(i))));
    const __m256d abs_dir = _mm256_andnot_pd(_mm256_set1_pd(-0.0), dir);
    t_max[i] = _mm256_blendv_pd(big, _mm256_div_pd(num, dir), moves);
    t_delta[i] = _mm256_blendv_pd(big, _mm256_div_pd(res, abs_dir), moves);
    const __m256i s = _mm256_set1_epi64x(stride[i]);
    inc[i] = _mm256_sub_epi64(_mm256_and_si256(_mm256_castpd_si256(pos), s),
                              _mm256_and_si256(_mm256_castpd_si256(neg), s));
  }
  _mm256_storeu_pd(&out.t0[n], t_max[0]);
  _mm256_storeu_pd(&out.t1[n], t_max[1]);
  _mm256_storeu_pd(&out.t2[n], t_max[2]);
  _mm256_storeu_pd(&out.d0[n], t_delta[0]);
  _mm256_storeu_pd(&out.d1[n], t_delta[1]);
  _mm256_storeu_pd(&out.d2[n], t_delta[2]);
  _mm256_storeu_pd(&out.length[n], _mm256_cvtps_pd(length));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(&out.i0[n]), inc[0]);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(&out.i1[n]), inc[1]);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(&out.i2[n]), inc[2]);
  for (int j = 0; j < 4; ++j) {
    out.end[n + j] = end_index[j];
    if (!trivial[j]) continue;
    out.t0[n + j] = out.t1[n + j] = out.t2[n + j] = 0.0;
    out.d0[n + j] = out.d1[n + j] = out.d2[n + j] = 1.0;
    out.i0[n + j] = out.i1[n + j] = out.i2[n + j] = 0;
    out.length[n + j] = -std::numeric_limits<double>::infinity();
  }
}

#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx2,bmi2,popcnt")
// (GCC 12's own AVX-512 headers warn of their undefined-vector idiom)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

// Whether no ray [from, to) of `rays` can leave the box, by its length alone: computeRayKeys
// steps an axis from a tMax that is the smallest, and after its first step only while the
// smallest is at most the length, so a ray takes at most 1 + (length - tMax at the start) /
// tDelta steps on an axis. Within the steps from the origin's key to the box's side (at least
// one: the box holds the origin with a voxel to spare), with half a step to spare for the
// additions' rounding, its keys stay in the box, however it stops.
bool boundedByBox(const KeyBox& box, const OcTreeKey& origin_key, const PreparedRays& rays,
                  std::size_t from, std::size_t to) {
  const std::vector<double>* t[3] = {&rays.t0, &rays.t1, &rays.t2};
  const std::vector<double>* d[3] = {&rays.d0, &rays.d1, &rays.d2};
  const std::vector<std::int64_t>* inc[3] = {&rays.i0, &rays.i1, &rays.i2};
  const double* length = rays.length.data();
  bool bounded = true;
  for (int a = 0; a < 3; ++a) {
    const double up = box.lo[a] + static_cast<int>(box.n[a]) - 1 - origin_key[a] - 0.5;
    const double down = origin_key[a] - box.lo[a] - 0.5;
    const double* ta = t[a]->data();
    const double* da = d[a]->data();
    const std::int64_t* ia = inc[a]->data();
    for (std::size_t k = from; k < to; ++k)
      bounded &= ia[k] == 0 || ta[k] + (ia[k] > 0 ? up : down) * da[k] > length[k];
  }
  return bounded;
}

// markRayKeys' preparation of eight rays at once (AVX-512), for the 8-lane trace: each end's
// key (KeySpace::toKey's formula, for ends whose coordinates are all below its bound), its
// bit index, the hits' end keys marked, and computeRayKeys' initialisation as startFour
// does it, operation for operation. Writes rays [n, n + 8) of `out`; adds to `bounded`
// whether the rays' lengths keep them in the box (boundedByBox). False, with nothing done,
// when an end lies beyond the bound (the caller prepares those rays one by one).
bool startEight(const KeySpace& space, const octomap::point3d& origin,
                const OcTreeKey& origin_key, const Ray* rays, const std::int64_t stride[3],
                const KeyBox& box, HitKeys& hits, PreparedRays& out, std::size_t n,
                bool& any, bool& bounded) {
  const EightEnds ends = loadEightEnds(rays);
  const __m256* e = ends.xyz;
  const __mmask8 hit = ends.hit;
  __m512i key[3];
  const __mmask8 near = eightKeys(space, e, key);
  if (near != 0xff) return false;
  // bit indices (an end key is inside the box), the empty rays (end key = origin key)
  __m512i rel[3];
  for (int a = 0; a < 3; ++a) rel[a] = _mm512_sub_epi64(key[a], _mm512_set1_epi64(box.lo[a]));
  const __m512i index = _mm512_add_epi64(
      rel[0], _mm512_mullo_epi64(_mm512_set1_epi64(box.n[0]),
                                 _mm512_add_epi64(rel[1], _mm512_mullo_epi64(
                                                              _mm512_set1_epi64(box.n[1]), rel[2]))));
  const __mmask8 trivial = _mm512_cmpeq_epi64_mask(key[0], _mm512_set1_epi64(origin_key[0])) &
                           _mm512_cmpeq_epi64_mask(key[1], _mm512_set1_epi64(origin_key[1])) &
                           _mm512_cmpeq_epi64_mask(key[2], _mm512_set1_epi64(origin_key[2]));
  any |= trivial != 0xff;
  alignas(64) std::uint64_t lanes[8];
  _mm512_store_si512(lanes, index);
  for (unsigned h = hit; h; h &= h - 1) hits.bits.mark(lanes[__builtin_ctz(h)]);
  // computeRayKeys' start: the float direction and length, then per axis in double
  __m256 d[3];
  for (int a = 0; a < 3; ++a) d[a] = _mm256_sub_ps(e[a], _mm256_set1_ps(origin(a)));
  const __m256 norm_sq =
      _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(d[0], d[0]), _mm256_mul_ps(d[1], d[1])),
                    _mm256_mul_ps(d[2], d[2]));
  const __m256 length = _mm512_cvtpd_ps(_mm512_sqrt_pd(_mm512_cvtps_pd(norm_sq)));
  const double resolution = space.resolution();
  const __m512d big = _mm512_set1_pd(std::numeric_limits<double>::max());
  const __m512d res = _mm512_set1_pd(resolution), zero = _mm512_setzero_pd();
  const __m512d len = _mm512_cvtps_pd(length);
  __m512d t_max[3], t_delta[3];
  __m512i inc[3];
  __mmask8 fits = 0xff;
  for (int a = 0; a < 3; ++a) {
    const double centre = space.tree().keyToCoord(origin_key[a]);
    double up = centre, down = centre;
    up += static_cast<float>(1 * resolution * 0.5);
    down += static_cast<float>(-1 * resolution * 0.5);
    const __m512d dir = _mm512_cvtps_pd(_mm256_div_ps(d[a], length));
    const __mmask8 pos = _mm512_cmp_pd_mask(dir, zero, _CMP_GT_OQ);
    const __mmask8 neg = _mm512_cmp_pd_mask(dir, zero, _CMP_LT_OQ);
    const __mmask8 moves = pos | neg;
    const __m512d border = _mm512_mask_blend_pd(pos, _mm512_set1_pd(down), _mm512_set1_pd(up));
    const __m512d num = _mm512_sub_pd(border, _mm512_set1_pd(static_cast<double>(origin(a))));
    t_max[a] = _mm512_mask_blend_pd(moves, big, _mm512_div_pd(num, dir));
    t_delta[a] = _mm512_mask_blend_pd(moves, big, _mm512_div_pd(res, _mm512_abs_pd(dir)));
    const __m512i s = _mm512_set1_epi64(stride[a]);
    inc[a] = _mm512_mask_mov_epi64(_mm512_mask_sub_epi64(_mm512_setzero_si512(), neg,
                                                         _mm512_setzero_si512(), s),
                                   pos, s);
    // boundedByBox: at most the steps to the box's side, half a step to spare
    const double room_up = box.lo[a] + static_cast<int>(box.n[a]) - 1 - origin_key[a] - 0.5;
    const double room_down = origin_key[a] - box.lo[a] - 0.5;
    const __m512d room =
        _mm512_mask_blend_pd(pos, _mm512_set1_pd(room_down), _mm512_set1_pd(room_up));
    fits &= ~moves | _mm512_cmp_pd_mask(_mm512_add_pd(t_max[a], _mm512_mul_pd(room, t_delta[a])),
                                        len, _CMP_GT_OQ);
  }
  bounded &= (fits | trivial) == 0xff;
  // an empty ray: a lane that stops at its first step without a mark
  const __m512d one = _mm512_set1_pd(1.0);
  double* t_out[3] = {&out.t0[n], &out.t1[n], &out.t2[n]};
  double* d_out[3] = {&out.d0[n], &out.d1[n], &out.d2[n]};
  std::int64_t* i_out[3] = {&out.i0[n], &out.i1[n], &out.i2[n]};
  for (int a = 0; a < 3; ++a) {
    _mm512_storeu_pd(t_out[a], _mm512_mask_blend_pd(trivial, t_max[a], zero));
    _mm512_storeu_pd(d_out[a], _mm512_mask_blend_pd(trivial, t_delta[a], one));
    _mm512_storeu_si512(i_out[a], _mm512_mask_blend_epi64(trivial, inc[a], _mm512_setzero_si512()));
  }
  _mm512_storeu_pd(&out.length[n], _mm512_mask_blend_pd(
                                       trivial, len,
                                       _mm512_set1_pd(-std::numeric_limits<double>::infinity())));
  _mm512_storeu_si512(&out.end[n], index);
  return true;
}

// The 8-lane trace's marks: a lane's bit tested by a gather of its word, set when not yet set
struct LaneBits {
  KeyBitmap& bitmap;
  void mark(__mmask8 active, __m512i bit_index) const {
    const __m512i word = _mm512_mask_i64gather_epi64(
        _mm512_setzero_si512(), active, _mm512_srli_epi64(bit_index, 6),
        reinterpret_cast<const long long*>(bitmap.data()), 8);
    const __m512i bit = _mm512_sllv_epi64(_mm512_set1_epi64(1),
                                          _mm512_and_si512(bit_index, _mm512_set1_epi64(63)));
    __mmask8 unset = _mm512_mask_testn_epi64_mask(active, word, bit);
    if (unset) [[unlikely]] {
      alignas(64) std::uint64_t lanes[8];
      _mm512_store_si512(lanes, bit_index);
      for (; unset; unset = static_cast<__mmask8>(unset & (unset - 1)))
        KeyBitmap::mark(bitmap.data(), lanes[__builtin_ctz(unset)]);
    }
  }
  void flush() const {}
};
// or a lane's byte stored, without a test (an idle lane's at the sink). The lanes' indices go
// through a ring of the last kDelay steps: a step's vector is stored, and read back as eight
// indices kDelay steps later, when the store has left the core's store buffer (read back at
// once, the loads would wait for it: a vector store does not forward to scalar loads), so
// the byte stores of earlier steps run beside the vector work of later ones.
struct LaneBytes {
  static constexpr unsigned kDelay = 16;
  std::uint8_t* bytes;
  std::uint64_t sink;
  alignas(64) std::uint64_t ring[kDelay][8];
  unsigned step = 0;
  LaneBytes(std::uint8_t* b, std::uint64_t sink_index) : bytes(b), sink(sink_index) {
    for (auto& lanes : ring)
      for (std::uint64_t& i : lanes) i = sink_index;
  }
  void store(const std::uint64_t* lanes) const {
    std::uint8_t* const b = bytes;
    const std::uint64_t l0 = lanes[0], l1 = lanes[1], l2 = lanes[2], l3 = lanes[3];
    const std::uint64_t l4 = lanes[4], l5 = lanes[5], l6 = lanes[6], l7 = lanes[7];
    b[l0] = 1;  // (all loads first: a byte store may alias any memory)
    b[l1] = 1;
    b[l2] = 1;
    b[l3] = 1;
    b[l4] = 1;
    b[l5] = 1;
    b[l6] = 1;
    b[l7] = 1;
  }
  void mark(__mmask8 active, __m512i bit_index) {
    std::uint64_t* slot = ring[step++ % kDelay];
    store(slot);
    _mm512_store_si512(slot, _mm512_mask_mov_epi64(_mm512_set1_epi64(static_cast<long long>(sink)),
                                                   active, bit_index));
  }
  void flush() const {
    for (const auto& lanes : ring) store(lanes);
  }
};

// traceLanes on eight rays at once (AVX-512), for rays bounded by the box (boundedByBox): the
// same steps and stopping rules. Every lane steps, whether it holds a ray or idles (an idle
// lane's steps change nothing: its marks are masked off), so that the next step waits only on
// the tMax additions. A lane that stops idles until kRefill lanes idle; then the idle lanes
// take the next rays, loaded side by side (expand loads).
template <class Marks>
void traceLanes8(const PreparedRays& rays, std::int64_t origin_index, std::uint64_t sink_index,
                 Marks& marks) {
  constexpr int kRefill = 3;
  const __m512i sink = _mm512_set1_epi64(static_cast<long long>(sink_index));
  const __m512i origin = _mm512_set1_epi64(origin_index);
  __m512d t0 = _mm512_setzero_pd(), t1 = t0, t2 = t0, d0 = t0, d1 = t0, d2 = t0, len = t0;
  __m512i idx = origin, end = _mm512_set1_epi64(-1), i0 = _mm512_setzero_si512(), i1 = i0, i2 = i0;
  __mmask8 active = 0;  // the lanes tracing
  std::size_t next = 0;
  auto refill = [&]() {
    const __mmask8 idle = _knot_mask8(active);
    const std::size_t room = static_cast<std::size_t>(__builtin_popcount(idle));
    const std::size_t taken = std::min(room, rays.size - next);
    const auto fill = static_cast<__mmask8>(_pdep_u32((1u << taken) - 1u, idle));
    t0 = _mm512_mask_expandloadu_pd(t0, fill, rays.t0.data() + next);
    t1 = _mm512_mask_expandloadu_pd(t1, fill, rays.t1.data() + next);
    t2 = _mm512_mask_expandloadu_pd(t2, fill, rays.t2.data() + next);
    d0 = _mm512_mask_expandloadu_pd(d0, fill, rays.d0.data() + next);
    d1 = _mm512_mask_expandloadu_pd(d1, fill, rays.d1.data() + next);
    d2 = _mm512_mask_expandloadu_pd(d2, fill, rays.d2.data() + next);
    len = _mm512_mask_expandloadu_pd(len, fill, rays.length.data() + next);
    i0 = _mm512_mask_expandloadu_epi64(i0, fill, rays.i0.data() + next);
    i1 = _mm512_mask_expandloadu_epi64(i1, fill, rays.i1.data() + next);
    i2 = _mm512_mask_expandloadu_epi64(i2, fill, rays.i2.data() + next);
    end = _mm512_mask_expandloadu_epi64(end, fill, rays.end.data() + next);
    idx = _mm512_mask_mov_epi64(idx, fill, origin);
    next += taken;
    active = _kor_mask8(active, fill);
  };
  refill();
  while (active) {
    const __mmask8 lt01 = _mm512_cmp_pd_mask(t0, t1, _CMP_LT_OQ);
    const __mmask8 lt02 = _mm512_cmp_pd_mask(t0, t2, _CMP_LT_OQ);
    const __mmask8 lt12 = _mm512_cmp_pd_mask(t1, t2, _CMP_LT_OQ);
    const __mmask8 mx = _kand_mask8(lt01, lt02);
    const __mmask8 my = _kandn_mask8(lt01, lt12);
    const __mmask8 mz = _knot_mask8(_kor_mask8(mx, my));
    t0 = _mm512_mask_add_pd(t0, mx, t0, d0);
    t1 = _mm512_mask_add_pd(t1, my, t1, d1);
    t2 = _mm512_mask_add_pd(t2, mz, t2, d2);
    idx = _mm512_add_epi64(
        idx, _mm512_mask_blend_epi64(mx, _mm512_mask_blend_epi64(my, i2, i1), i0));
    const __m512d t_min = _mm512_min_pd(_mm512_min_pd(t0, t1), t2);
    const __mmask8 stop = _kor_mask8(_mm512_mask_cmpeq_epi64_mask(active, idx, end),
                                     _mm512_mask_cmp_pd_mask(active, t_min, len, _CMP_GT_OQ));
    active = _kandn_mask8(stop, active);
    // the lanes still tracing mark their keys (a lane outside the box: never, but the sink)
    marks.mark(active, _mm512_min_epu64(idx, sink));
    if (__builtin_popcount(_knot_mask8(active)) >= kRefill && next < rays.size) refill();
  }
  marks.flush();
}

#pragma GCC diagnostic pop
#pragma GCC pop_options
#endif

// The vector traces: eight lanes where the CPU has AVX-512, four where it has AVX2, none
// without (util/vector_kernels.hpp; OCTOFUSE_TRACE takes the narrower ones).
using Trace = VectorKernels;
Trace vectorTrace() { return vectorKernels(); }

}  // namespace

bool markRayKeys(const KeySpace& space, const RaySet& set, std::size_t begin, std::size_t end,
                 const OcTreeKey& origin_key, VisitSink sink, HitKeys& hits) {
  const octomap::OcTree& tree = space.tree();
  const KeyBox& box = sink.box;
  auto mark = [&](std::uint64_t i) {
    if (sink.bytes) sink.bytes[i] = 1;
    else sink.bits->mark(i);
  };
  std::uint64_t origin_index = 0;
  box.index(origin_key[0], origin_key[1], origin_key[2], origin_index);
  const Trace trace = vectorTrace();
  auto traceScalar = [&]() {
    bool inside = true;
    for (std::size_t r = begin; r < end && inside; ++r) {
      const Ray& ray = set.rays[r];
      OcTreeKey end_key;
      space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), end_key);
      if (ray.hit) hits.add(end_key);
      traceRay(tree, set.origin, ray.end, origin_key, end_key, [&](int a, int b, int c) {
        std::uint64_t i;
        if (box.index(a, b, c, i)) mark(i);
        else inside = false;
      });
    }
    return inside;
  };
  if (trace == Trace::kScalar) return traceScalar();
#ifdef OCTOFUSE_AVX2_TRACE
  thread_local PreparedRays rays;
  rays.resize(end - begin + 8);
  std::size_t n = 0;
  bool any = false;      // a ray that is not empty
  bool bounded = true;   // (the 8-lane trace) every ray kept in the box by its length
  const std::int64_t stride[3] = {1, std::int64_t{box.n[0]},
                                  std::int64_t{box.n[0]} * std::int64_t{box.n[1]}};
  // one ray prepared alone: an empty one is left out
  auto prepareOne = [&](const Ray& ray) {
    OcTreeKey end_key;
    space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), end_key);
    if (ray.hit) hits.add(end_key);
    if (end_key == origin_key) return;  // computeRayKeys: an empty ray
    any = true;
    const RayStart s = rayStart(tree, set.origin, ray.end, origin_key);
    std::uint64_t end_index = 0;
    box.index(end_key[0], end_key[1], end_key[2], end_index);
    rays.t0[n] = s.t_max[0];
    rays.t1[n] = s.t_max[1];
    rays.t2[n] = s.t_max[2];
    rays.d0[n] = s.t_delta[0];
    rays.d1[n] = s.t_delta[1];
    rays.d2[n] = s.t_delta[2];
    rays.length[n] = s.length;
    rays.i0[n] = s.step[0] * stride[0];
    rays.i1[n] = s.step[1] * stride[1];
    rays.i2[n] = s.step[2] * stride[2];
    rays.end[n] = static_cast<std::int64_t>(end_index);
    ++n;
  };
  std::size_t r = begin;
  if (trace == Trace::kAvx512) {
    for (; r + 8 <= end; r += 8) {
      if (startEight(space, set.origin, origin_key, &set.rays[r], stride, box, hits, rays, n,
                     any, bounded)) {
        n += 8;
      } else {
        const std::size_t from = n;
        for (std::size_t j = r; j < r + 8; ++j) prepareOne(set.rays[j]);
        bounded &= boundedByBox(box, origin_key, rays, from, n);
      }
    }
    const std::size_t from = n;
    for (; r < end; ++r) prepareOne(set.rays[r]);
    bounded &= boundedByBox(box, origin_key, rays, from, n);
  } else {
    for (; r + 4 <= end; r += 4) {
      bool trivial[4];
      std::int64_t end_index[4];
      for (int j = 0; j < 4; ++j) {
        const Ray& ray = set.rays[r + j];
        OcTreeKey end_key;
        space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), end_key);
        if (ray.hit) hits.add(end_key);
        trivial[j] = end_key == origin_key;
        any |= !trivial[j];
        std::uint64_t i = 0;
        box.index(end_key[0], end_key[1], end_key[2], i);  // (an end key is inside)
        end_index[j] = static_cast<std::int64_t>(i);
      }
      startFour(tree, set.origin, origin_key, &set.rays[r], trivial, stride, end_index, rays, n);
      n += 4;
    }
    for (; r < end; ++r) prepareOne(set.rays[r]);
  }
  rays.size = n;
  if (!any) return true;
  mark(origin_index);  // every ray's first key
  if (trace == Trace::kAvx512) {
    // (a block with a ray its length does not keep in the box, never seen: traced key by key)
    if (!bounded) return traceScalar();
    const auto origin = static_cast<std::int64_t>(origin_index);
    if (sink.bytes) {
      LaneBytes marks(sink.bytes, box.voxels());
      traceLanes8(rays, origin, box.voxels(), marks);
    } else {
      LaneBits marks{*sink.bits};
      traceLanes8(rays, origin, sink.bits->bits(), marks);
    }
    return true;
  }
  return traceLanes(rays, static_cast<std::int64_t>(origin_index), origin_key, *sink.bits);
#else
  return true;
#endif
}

// ByteMarks: the calling thread's bytes, kept (zero) between its calls
namespace {
constexpr std::uint64_t kMaxByteVoxels = std::uint64_t{1} << 22;
// the parts' bytes of one call, and what a thread keeps between its calls, at most 64 MiB
constexpr std::size_t kMaxMarkBytes = std::size_t{64} << 20;
std::vector<std::unique_ptr<LargeArray<std::uint8_t>>>& keptBytes() {
  static thread_local std::vector<std::unique_ptr<LargeArray<std::uint8_t>>> kept;
  return kept;
}
// the voxels and the sink, in whole 64-byte chunks
std::size_t markBytes(const KeyBox& box) {
  return static_cast<std::size_t>(box.voxels() / 64 + 1) * 64;
}
}  // namespace

bool ByteMarks::fit(const KeyBox& box, std::size_t parts) {
  return vectorTrace() == Trace::kAvx512 && box.voxels() <= kMaxByteVoxels &&
         parts * markBytes(box) <= kMaxMarkBytes;
}

ByteMarks::ByteMarks(const KeyBox& box, std::size_t parts) : bytes_(markBytes(box)) {
  auto& kept = keptBytes();
  if (kept.size() < parts) kept.resize(parts);
  for (std::size_t p = 0; p < parts; ++p) {
    auto& bytes = kept[p];
    if (!bytes || bytes->size() < bytes_) {
      // (grown by half again: the next frames' boxes are alike)
      bytes.reset();
      bytes = std::make_unique<LargeArray<std::uint8_t>>(bytes_ + bytes_ / 2);
      std::memset(bytes->data(), 0, bytes->size());
    }
    marks_.push_back(bytes->data());
  }
}

ByteMarks::~ByteMarks() {
  if (!folded_)
    for (std::uint8_t* m : marks_) std::memset(m, 0, bytes_);
  auto& kept = keptBytes();
  std::size_t total = 0;
  for (const auto& bytes : kept) total += bytes ? bytes->size() : 0;
  if (total > kMaxMarkBytes) kept.clear();
}

// A word's 64 bits from its 64 bytes (each 0 or 1), the bytes zeroed: each 8 bytes give 8
// bits by a bit extract. (Only where the 8-lane trace runs: a CPU with BMI2.)
__attribute__((target("bmi2"))) void foldWords(const std::vector<std::uint8_t*>& marks,
                                                std::uint64_t* words, std::size_t from,
                                                std::size_t to) {
  constexpr std::uint64_t kLowBits = 0x0101010101010101ull;
  for (std::size_t w = from; w < to; ++w) {
    std::uint64_t bits = 0;
    for (std::uint8_t* m : marks) {
      std::uint64_t eight[8];
      std::memcpy(eight, m + 64 * w, 64);
      std::memset(m + 64 * w, 0, 64);
      for (int k = 0; k < 8; ++k) bits |= _pext_u64(eight[k], kLowBits) << (8 * k);
    }
    words[w] |= bits;
  }
}

void ByteMarks::fold(KeyBitmap& out, int threads) {
  std::uint64_t* words = out.data();
  forBlocks(out.words(), threads, 1 << 12, [&](std::size_t from, std::size_t to) {
    foldWords(marks_, words, from, to);
  });
  folded_ = true;
}

}  // namespace octofuse
