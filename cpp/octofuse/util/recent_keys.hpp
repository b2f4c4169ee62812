// A direct-mapped cache of recently seen octree keys, in front of a hash set: neighbouring
// rays and pixels share most of their voxels, and a cache probe costs far less than a
// hash-set insert of a key already there.
#pragma once

#include <octomap/OcTreeKey.h>

#include <cstdint>
#include <vector>

namespace octofuse {

class RecentKeys {
 public:
  static constexpr int kBits = 15;

  RecentKeys() : slots_(std::size_t{1} << kBits, ~std::uint64_t{0}) {}

  /// True if `key` was passed before and is still cached; otherwise caches it. A key is
  /// reported seen only if it was passed before, so skipping its insert loses nothing.
  bool seen(const octomap::OcTreeKey& key) {
    const std::uint64_t packed =
        key[0] | (std::uint64_t{key[1]} << 16) | (std::uint64_t{key[2]} << 32);
    std::uint64_t& slot = slots_[(packed * 0x9E3779B97F4A7C15ull) >> (64 - kBits)];
    if (slot == packed) return true;
    slot = packed;
    return false;
  }

 private:
  std::vector<std::uint64_t> slots_;
};

}  // namespace octofuse
