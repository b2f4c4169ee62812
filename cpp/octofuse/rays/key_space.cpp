#include "octofuse/rays/key_space.hpp"

#include <cfloat>

namespace octofuse {

using octomap::OcTreeKey;
using octomap::point3d;

bool KeySpace::toKeySlow(double x, double y, double z, OcTreeKey& key) const {
  // OctoMap computes (int) floor(c / resolution): keep |c / resolution| far below INT_MAX.
  const double limit = 2.0 * kKeyOffset * tree_->getResolution();
  if (!(std::abs(x) < limit && std::abs(y) < limit && std::abs(z) < limit)) return false;
  return tree_->coordToKeyChecked(x, y, z, key);
}

bool KeySpace::inKeyRangeSlow(const point3d& p) const {
  OcTreeKey key;
  return toKeySlow(p.x(), p.y(), p.z(), key);
}

bool KeySpace::floatPointSlow(double x, double y, double z, point3d& out) const {
  out = point3d(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
  if (inKeyRange(out)) return true;
  const double limit = 2.0 * kKeyOffset * tree_->getResolution();
  auto axisInRange = [&](double c) {
    octomap::key_type k;
    return std::abs(c) < limit && tree_->coordToKeyChecked(c, k);
  };
  const double in[3] = {x, y, z};
  for (int i = 0; i < 3; ++i)
    for (int step = 0; step < 2 && axisInRange(in[i]) && !axisInRange(out(i)); ++step)
      out(i) = std::nextafter(out(i), 0.0f);
  return inKeyRange(out);
}

bool KeySpace::rayFits(const point3d& origin, const point3d& end) const {
  // A ray visits at most |dx| + |dy| + |dz| (in voxels) + 1 keys; keep a margin of 4.
  const point3d d = end - origin;
  const double steps =
      (std::abs(d.x()) + std::abs(d.y()) + std::abs(d.z())) / tree_->getResolution() + 4.0;
  if (!(steps < static_cast<double>(kMaxRayKeys))) return false;
  // computeRayKeys divides by the ray's length, computed in float (Vector3::norm squares in
  // float): a length that underflows (points a few float steps apart across a voxel border
  // near the origin) gives infinite or NaN directions and a ray that never ends. Such a ray
  // crosses at most a voxel border; OctoMap cannot trace it.
  if (!inKeyRange(end)) return false;  // computeRayKeys would refuse it, with a warning
  const float length = static_cast<float>(d.norm());
  return std::isfinite(length) && (length >= FLT_MIN || origin == end ||
                                   tree_->coordToKey(origin) == tree_->coordToKey(end));
}

}  // namespace octofuse
