// The exact trace into a dense key set: the keys computeRayKeys gives for every ray of a set,
// marked as bits of the set's key box instead of inserted into a hash set. A voxel visit is
// then the traversal step and a bit test; on CPUs with AVX2 four rays are traversed at once,
// one per vector lane, with computeRayKeys' own double arithmetic in each lane (IEEE
// additions and comparisons give the same results in a lane as in a scalar register).
#pragma once

#include "octofuse/rays/rays.hpp"
#include "octofuse/util/key_box.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/recent_keys.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace octofuse {

/// The box of `set` (whose rays finishRays checked), with the origin's key, and about the
/// voxel visits its rays make (the ends' L1 distances from the origin, in voxels).
KeyBox keyBoxOf(const KeySpace& space, const RaySet& set, octomap::OcTreeKey& origin_key,
                std::uint64_t& visits);

/// The occupied keys: the end keys of the hits traced, as bits of the box (every thread marks
/// the same bitmap; an end key is always inside the box).
struct HitKeys {
  KeyBitmap& bits;
  void add(const octomap::OcTreeKey& key) {
    std::uint64_t i;
    if (bits.box().index(key[0], key[1], key[2], i)) bits.mark(i);
  }
};

/// The marks of the voxels a trace's rays visit, as one byte per voxel of a box for each part
/// of the work (a thread's): the 8-lane trace stores a lane's byte without a test, cheaper
/// than testing and setting a bit. The bytes belong to the calling thread and are kept by it
/// between its calls, all zero when not in use: the pool's workers run parts of other
/// threads' calls too, so none of them may keep marks of its own across a call.
class ByteMarks {
 public:
  /// Whether the trace marks bytes for `box` in `parts` parts (the 8-lane trace; a box of at
  /// most 2^22 voxels, whose bytes stay in a core's cache; at most 64 MiB of bytes in all).
  static bool fit(const KeyBox& box, std::size_t parts);
  /// Zero marks of `box`'s voxels and the sink byte for `parts` parts.
  ByteMarks(const KeyBox& box, std::size_t parts);
  /// Zeroes the marks not folded (a trace that left its box, or threw).
  ~ByteMarks();
  ByteMarks(const ByteMarks&) = delete;
  ByteMarks& operator=(const ByteMarks&) = delete;
  std::uint8_t* part(std::size_t p) { return marks_[p]; }
  /// Or-s the parts' bytes into the bits of `out` (as KeyBitmap::mark would have set them)
  /// and zeroes them, in parallel by chunks.
  void fold(KeyBitmap& out, int threads);

 private:
  std::size_t bytes_;
  std::vector<std::uint8_t*> marks_;
  bool folded_ = false;
};

/// Where a thread's trace marks the keys: bits of a bitmap, or bytes (ByteMarks).
struct VisitSink {
  const KeyBox& box;
  KeyBitmap* bits = nullptr;
  std::uint8_t* bytes = nullptr;
};

/// Marks in `sink` the keys computeRayKeys gives for rays [begin, end) of `set` (every key
/// of every ray, the origin's included; `origin_key` is the origin's), and adds the hits' end
/// keys to `hits`. False when a ray's
/// traversal left the box (float error beyond a voxel: never seen, but not excluded): some
/// marks may then be wrong, and the caller must trace the set another way.
bool markRayKeys(const KeySpace& space, const RaySet& set, std::size_t begin, std::size_t end,
                 const octomap::OcTreeKey& origin_key, VisitSink sink, HitKeys& hits);

}  // namespace octofuse
