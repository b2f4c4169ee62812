// Distance maps: the Euclidean distance to the nearest occupied voxel in a box, by
// OctoMap's own DynamicEDT3D (Debian's libdynamicedt3d-dev), built on a copy of the tree.
#include "octofuse/occupancy_map.hpp"
#include "octofuse/ops/pruned_ops.hpp"

#include <dynamicEDT3D/dynamicEDTOctomap.h>

#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>
#include <mutex>

namespace octofuse {

using octomap::OcTreeKey;

DistanceField OccupancyMap::distanceField(const Box& box, double max_distance,
                                          bool unknown_occupied, const double* xyz,
                                          std::size_t n, bool grid, double max_voxels) const {
  if (!std::isfinite(max_distance) || max_distance <= 0)
    throw InvalidArgument("max_distance must be finite and > 0");
  std::shared_lock lock(mutex_);
  OcTreeKey lo, hi;
  checkBox(box, lo, hi);
  const detail::KeyBox keys = detail::keyBox(lo, hi);
  const double cells = keys.voxels();
  if (!(cells <= max_voxels)) {
    std::ostringstream msg;
    msg << std::setprecision(3) << "the box holds " << cells << " voxels (a distance map keeps "
        << "about 30 bytes for each: " << cells * 30 / 1e9 << " GB), more than the limit of "
        << max_voxels << " (max_voxels): use a smaller box, or raise max_voxels";
    throw InvalidArgument(msg.str());
  }
  // DynamicEDT3D enables change detection on its tree, and walks every voxel of each
  // occupied leaf overlapping the box: give it a copy of the box alone (leaves cut at its
  // faces, values unchanged), whose leaves hold no voxel outside the box.
  octomap::OcTree copy(resolution());
  withTree([&](const auto& tree) {
    detail::copyModel(tree, copy);
    detail::copyBox(tree, keys, false, std::numeric_limits<double>::infinity(), copy);
  });
  lock.unlock();
  const octomap::point3d bmin = copy.keyToCoord(lo), bmax = copy.keyToCoord(hi);
  DynamicEDTOctomap edt(static_cast<float>(max_distance), &copy, bmin, bmax, unknown_occupied);
  edt.update();
  DistanceField out;
  out.max_distance = edt.getMaxDist();
  out.distances.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const octomap::point3d p(static_cast<float>(xyz[3 * i]), static_cast<float>(xyz[3 * i + 1]),
                             static_cast<float>(xyz[3 * i + 2]));
    OcTreeKey k;
    bool inside = std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z()) &&
                  copy.coordToKeyChecked(p, k);
    for (int a = 0; a < 3 && inside; ++a) inside = k[a] >= lo[a] && k[a] <= hi[a];
    out.distances[i] = inside ? edt.getDistance(k) : std::nanf("");
  }
  if (grid) {
    for (int a = 0; a < 3; ++a) {
      out.shape[a] = static_cast<std::size_t>(hi[a] - lo[a] + 1);
      out.first_center[a] = bmin(a);
    }
    out.grid.reserve(out.shape[0] * out.shape[1] * out.shape[2]);
    OcTreeKey k;
    for (unsigned x = lo[0]; x <= hi[0]; ++x)
      for (unsigned y = lo[1]; y <= hi[1]; ++y)
        for (unsigned z = lo[2]; z <= hi[2]; ++z) {
          k[0] = static_cast<octomap::key_type>(x);
          k[1] = static_cast<octomap::key_type>(y);
          k[2] = static_cast<octomap::key_type>(z);
          out.grid.push_back(edt.getDistance(k));
        }
  }
  return out;
}

}  // namespace octofuse
