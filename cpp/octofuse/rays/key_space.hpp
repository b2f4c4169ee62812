// The key space of a tree (OctoMap's 16-bit keys at its resolution) and the per-point checks
// every stage uses: a point's key, the float point OctoMap sees, whether a ray can be traced.
#pragma once

#include <octomap/OcTree.h>

#include "octofuse/util/constants.hpp"

#include <cmath>
#include <memory>

namespace octofuse {

class KeySpace {
 public:
  KeySpace() = default;  ///< no resolution yet: assign before use
  /// The key space at `resolution` (its own empty OcTree does OctoMap's key arithmetic, the
  /// same for every tree kind at that resolution).
  explicit KeySpace(double resolution) : KeySpace(std::make_shared<octomap::OcTree>(resolution)) {}
  explicit KeySpace(std::shared_ptr<const octomap::OcTree> keys)
      : tree_(std::move(keys)),
        key_factor_(1.0 / tree_->getResolution()),
        // A coordinate c with |c| < (2^15 - 1) res has floor(c / res) in [-2^15 + 1, 2^15 - 2],
        // and so has its float (which moves it by at most 2^-24 |c|, far below a voxel): its
        // key and its float's key lie inside the key range, and OctoMap's int conversion is
        // defined.
        key_safe_((kKeyOffset - 1) * tree_->getResolution()) {}

  /// An empty tree at the resolution, for OctoMap's key arithmetic (coordToKey, keyToCoord,
  /// computeRayKeys); it holds no map.
  const octomap::OcTree& tree() const { return *tree_; }
  double resolution() const { return tree_->getResolution(); }

  // Each check takes one comparison per axis against key_safe_ and computes the key with
  // OctoMap's formula; only a point outside it (near the key range's border, far away or not
  // finite) takes the slow path, which decides exactly. Both give the same answer.
  bool inKeyRange(const octomap::point3d& p) const {
    return nearOrigin(p.x(), p.y(), p.z()) || inKeyRangeSlow(p);
  }
  /// coordToKeyChecked, after a check in double that keeps OctoMap's int conversion of
  /// far-away coordinates (undefined behaviour) from ever running.
  bool toKey(double x, double y, double z, octomap::OcTreeKey& key) const {
    if (!nearOrigin(x, y, z)) return toKeySlow(x, y, z, key);
    key = octomap::OcTreeKey(keyOf(x), keyOf(y), keyOf(z));
    return true;
  }
  /// toKey's key packed as flat_table.hpp's packKey packs it (in registers: no key in memory).
  bool toPackedKey(double x, double y, double z, std::uint64_t& packed) const {
    if (!nearOrigin(x, y, z)) {
      octomap::OcTreeKey key;
      if (!toKeySlow(x, y, z, key)) return false;
      packed = key[0] | (std::uint64_t{key[1]} << 16) | (std::uint64_t{key[2]} << 32);
      return true;
    }
    packed = keyOf(x) | (std::uint64_t{keyOf(y)} << 16) | (std::uint64_t{keyOf(z)} << 32);
    return true;
  }
  /// The float point OctoMap sees for a double one; false if outside the key range. A point
  /// inside the key range in double that float rounding moves out of it (-2^15 res exactly,
  /// say) is moved back by one float step towards the origin.
  bool floatPoint(double x, double y, double z, octomap::point3d& out) const {
    if (!nearOrigin(x, y, z)) return floatPointSlow(x, y, z, out);
    out = octomap::point3d(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
    return true;
  }
  /// Whether OctoMap's computeRayKeys can trace origin -> end: within its KeyRay buffer, end
  /// inside the key range, a float length that neither over- nor underflows.
  bool rayFits(const octomap::point3d& origin, const octomap::point3d& end) const;
  /// OctoMap's resolution factor (1 / resolution) and the fast checks' bound: |c| below it
  /// has the key keyOf gives (for vector versions of toKey).
  double keyFactor() const { return key_factor_; }
  double keySafe() const { return key_safe_; }
  /// The key range's half width, metres (for messages).
  double extent() const { return kKeyOffset * tree_->getResolution(); }

 private:
  /// |x|, |y|, |z| < key_safe_ (false for NaN).
  bool nearOrigin(double x, double y, double z) const {
    return std::abs(x) < key_safe_ && std::abs(y) < key_safe_ && std::abs(z) < key_safe_;
  }
  /// OctoMap's coordToKey, (int) floor(c / res) + 2^15, for |c| < key_safe_: the product is
  /// OctoMap's (resolution_factor * c, in double) and floor is taken without a libm call.
  octomap::key_type keyOf(double c) const {
    const double s = key_factor_ * c;
    int i = static_cast<int>(s);
    i -= s < static_cast<double>(i);
    return static_cast<octomap::key_type>(i + kKeyOffset);
  }
  bool inKeyRangeSlow(const octomap::point3d& p) const;
  bool toKeySlow(double x, double y, double z, octomap::OcTreeKey& key) const;
  bool floatPointSlow(double x, double y, double z, octomap::point3d& out) const;

  std::shared_ptr<const octomap::OcTree> tree_;
  double key_factor_ = 0;  ///< OctoMap's resolution_factor, 1 / resolution
  double key_safe_ = 0;    ///< (2^15 - 1) resolutions: the fast checks' bound
};

/// OctoMap's KeyRay holds at most 100000 keys and writes past its end without a check in
/// release builds; a ray visits at most |dkx| + |dky| + |dkz| + 1 keys.
constexpr long kMaxRayKeys = 100000 - 2;

}  // namespace octofuse
