// OctoMap's ray traversal (OcTreeBaseImpl::computeRayKeys, Amanatides & Woo's 3D DDA) with
// each key handed to a visitor instead of stored in a KeyRay: the same float set-up, the same
// double steps, the same tie rule and the same two stopping rules, so the keys visited are
// exactly computeRayKeys' keys, in its order. The loop picks the axis without branches (the
// axis changes unpredictably from one step to the next; a mispredicted branch costs more than
// the step).
#pragma once

#include <octomap/OcTree.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace octofuse {

/// computeRayKeys' initialisation of one ray, operation for operation (float vectors, double
/// tMax): per axis the step (-1, 0, 1), the ray parameter at the first voxel border (tMax) and
/// between borders (tDelta); and the ray's float length.
struct RayStart {
  int step[3];
  double t_max[3], t_delta[3];
  double length;
};

inline RayStart rayStart(const octomap::OcTree& tree, const octomap::point3d& origin,
                         const octomap::point3d& end, const octomap::OcTreeKey& key_origin) {
  RayStart r;
  octomap::point3d direction = (end - origin);
  const float length = static_cast<float>(direction.norm());
  direction /= length;
  const double resolution = tree.getResolution();
  for (unsigned i = 0; i < 3; ++i) {
    if (direction(i) > 0.0) r.step[i] = 1;
    else if (direction(i) < 0.0) r.step[i] = -1;
    else r.step[i] = 0;
    if (r.step[i] != 0) {
      double voxel_border = tree.keyToCoord(key_origin[i]);
      voxel_border += static_cast<float>(r.step[i] * resolution * 0.5);
      r.t_max[i] = (voxel_border - origin(i)) / direction(i);
      r.t_delta[i] = resolution / std::fabs(direction(i));
    } else {
      r.t_max[i] = std::numeric_limits<double>::max();
      r.t_delta[i] = std::numeric_limits<double>::max();
    }
  }
  r.length = length;
  return r;
}

/// The ray origin -> end as computeRayKeys traces it, with `key_origin` and `key_end` the
/// two points' keys (the caller checked both are in the key range: KeySpace::rayFits).
/// Calls visit(k0, k1, k2) with each key computeRayKeys would return (the origin's first;
/// ints holding OctoMap's 16-bit keys).
template <class Visit>
inline void traceRay(const octomap::OcTree& tree, const octomap::point3d& origin,
                     const octomap::point3d& end, const octomap::OcTreeKey& key_origin,
                     const octomap::OcTreeKey& key_end, Visit&& visit) {
  if (key_origin == key_end) return;  // same cell: computeRayKeys returns an empty ray
  visit(int{key_origin[0]}, int{key_origin[1]}, int{key_origin[2]});
  const RayStart start = rayStart(tree, origin, end, key_origin);
  const int* step = start.step;
  const double* t_max = start.t_max;
  const double* t_delta = start.t_delta;

  // the incremental phase: computeRayKeys' axis choice (t0 < t1 ? (t0 < t2 ? 0 : 2) :
  // (t1 < t2 ? 1 : 2)) as masks; adding 0.0 to the axes not taken leaves them unchanged
  double t0 = t_max[0], t1 = t_max[1], t2 = t_max[2];
  const double d0 = t_delta[0], d1 = t_delta[1], d2 = t_delta[2];
  int k0 = key_origin[0], k1 = key_origin[1], k2 = key_origin[2];
  const int e0 = key_end[0], e1 = key_end[1], e2 = key_end[2];
  const double len = start.length;
  for (;;) {
    const bool lt01 = t0 < t1;
    const bool x = lt01 & (t0 < t2);
    const bool y = !lt01 & (t1 < t2);
    const bool z = !(x | y);
    k0 += x ? step[0] : 0;
    k1 += y ? step[1] : 0;
    k2 += z ? step[2] : 0;
    t0 += x ? d0 : 0.0;
    t1 += y ? d1 : 0.0;
    t2 += z ? d2 : 0.0;
    // OctoMap's keys are 16 bits: a step past the key range's edge wraps around
    k0 &= 0xFFFF;
    k1 &= 0xFFFF;
    k2 &= 0xFFFF;
    if (k0 == e0 && k1 == e1 && k2 == e2) return;  // reached the end voxel
    // past the ray's length without meeting the end voxel (float error): stop
    if (std::min(std::min(t0, t1), t2) > len) return;
    visit(k0, k1, k2);
  }
}

}  // namespace octofuse
