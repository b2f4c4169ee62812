// The exact trace into a dense key set: the keys computeRayKeys gives for every ray of a set,
// marked as bits of the set's key box instead of inserted into a hash set. A voxel visit is
// then the traversal step and a bit test; on CPUs with AVX2 four rays are traversed at once,
// one per vector lane, with computeRayKeys' own double arithmetic in each lane (IEEE
// additions and comparisons give the same results in a lane as in a scalar register).
#pragma once

#include "octofuse/rays/rays.hpp"
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/recent_keys.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

namespace octofuse {

/// The keys' bounding box of one ray set (its origin and every end), one voxel wider on each
/// side: computeRayKeys' float error can take a ray one voxel past its end key.
struct KeyBox {
  int lo[3] = {0, 0, 0};
  std::uint32_t n[3] = {0, 0, 0};

  std::uint64_t voxels() const { return std::uint64_t{n[0]} * n[1] * n[2]; }
  /// The bit index of a key (as ints: a step past the key range's edge is outside), or false
  /// when it lies outside the box.
  bool index(int a, int b, int c, std::uint64_t& i) const {
    const auto ra = static_cast<std::uint32_t>(a - lo[0]);
    const auto rb = static_cast<std::uint32_t>(b - lo[1]);
    const auto rc = static_cast<std::uint32_t>(c - lo[2]);
    if (ra >= n[0] || rb >= n[1] || rc >= n[2]) return false;
    i = ra + std::uint64_t{n[0]} * (rb + std::uint64_t{n[1]} * rc);
    return true;
  }
  /// The key of a bit index (16-bit keys: the box may reach one past the key range's edge,
  /// where OctoMap's key arithmetic wraps around, and so does this).
  /// The keys of increasing bit indices: a step within the row (x) is an addition, a longer
  /// one two divisions.
  class Walk {
   public:
    explicit Walk(const KeyBox& box) : box_(box) {}
    octomap::OcTreeKey to(std::uint64_t i) {
      const std::uint64_t step = i - at_;
      if (started_ && step < box_.n[0] - a_) {
        a_ += static_cast<std::uint32_t>(step);
      } else {
        const std::uint64_t row = i / box_.n[0];
        a_ = static_cast<std::uint32_t>(i - row * box_.n[0]);
        b_ = static_cast<std::uint32_t>(row % box_.n[1]);
        c_ = static_cast<std::uint32_t>(row / box_.n[1]);
        started_ = true;
      }
      at_ = i;
      return octomap::OcTreeKey(static_cast<octomap::key_type>(box_.lo[0] + static_cast<int>(a_)),
                                static_cast<octomap::key_type>(box_.lo[1] + static_cast<int>(b_)),
                                static_cast<octomap::key_type>(box_.lo[2] + static_cast<int>(c_)));
    }

   private:
    const KeyBox& box_;
    std::uint64_t at_ = 0;
    std::uint32_t a_ = 0, b_ = 0, c_ = 0;
    bool started_ = false;
  };

  octomap::OcTreeKey key(std::uint64_t i) const {
    const auto a = static_cast<int>(i % n[0]);
    i /= n[0];
    const auto b = static_cast<int>(i % n[1]);
    const auto c = static_cast<int>(i / n[1]);
    return octomap::OcTreeKey(static_cast<octomap::key_type>(lo[0] + a),
                              static_cast<octomap::key_type>(lo[1] + b),
                              static_cast<octomap::key_type>(lo[2] + c));
  }
};

/// The box of `set` (whose rays finishRays checked), with the origin's key, and about the
/// voxel visits its rays make (the ends' L1 distances from the origin, in voxels).
KeyBox keyBoxOf(const KeySpace& space, const RaySet& set, octomap::OcTreeKey& origin_key,
                std::uint64_t& visits);

/// A set of a box's keys as bits, marked by several threads at once (a bit is tested before
/// it is set with an atomic or, and most visits find their voxel's bit set already).
class KeyBitmap {
 public:
  explicit KeyBitmap(const KeyBox& box);
  const KeyBox& box() const { return box_; }
  std::uint64_t bits() const { return bits_; }
  std::size_t words() const { return words_; }
  /// The words; bit i of the set is bit i % 64 of word i / 64 (bits() and above: never keys).
  std::uint64_t* data() { return data_.get(); }
  const std::uint64_t* data() const { return data_.get(); }
  void mark(std::uint64_t i) { mark(data_.get(), i); }
  static void mark(std::uint64_t* words, std::uint64_t i) {
    std::uint64_t* word = words + (i >> 6);
    const std::uint64_t bit = std::uint64_t{1} << (i & 63);
    if (!(__atomic_load_n(word, __ATOMIC_RELAXED) & bit))
      __atomic_fetch_or(word, bit, __ATOMIC_RELAXED);
  }
  /// (with no thread marking)
  void unmark(std::uint64_t i) { data_[i >> 6] &= ~(std::uint64_t{1} << (i & 63)); }

 private:
  struct Free {
    void operator()(std::uint64_t* p) const;
  };
  KeyBox box_;
  std::uint64_t bits_ = 0;
  std::size_t words_ = 0;
  std::unique_ptr<std::uint64_t[], Free> data_;
};

/// The occupied keys: the end keys of the hits traced, as bits of the box (every thread marks
/// the same bitmap; an end key is always inside the box).
struct HitKeys {
  KeyBitmap& bits;
  void add(const octomap::OcTreeKey& key) {
    std::uint64_t i;
    if (bits.box().index(key[0], key[1], key[2], i)) bits.mark(i);
  }
};

/// A thread's marks of the voxels its rays visit, as one byte per voxel of a box: the 8-lane
/// trace stores a lane's byte without a test, cheaper than testing and setting a bit. Kept by
/// the thread between inserts, all zero when not in use (fold() zeroes what it reads).
class ByteMarks {
 public:
  /// Whether the trace marks bytes for `box` (the 8-lane trace; a box of at most 2^22 voxels,
  /// whose bytes stay in a core's cache).
  static bool fit(const KeyBox& box);
  /// This thread's marks, zero, for at least `box`'s voxels and the sink byte.
  static std::uint8_t* forThread(const KeyBox& box);
  /// Or-s the bytes of the threads' marks `marks` into the bits of `out` (as KeyBitmap::mark
  /// would have set them) and zeroes the bytes, in parallel by chunks.
  static void fold(const std::vector<std::uint8_t*>& marks, KeyBitmap& out, int threads);
  /// Zeroes the marks without reading them (a trace that left its box).
  static void clear(const std::vector<std::uint8_t*>& marks, const KeyBox& box);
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
