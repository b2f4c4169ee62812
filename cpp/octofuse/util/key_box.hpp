// A box of keys and a set of its keys as bits: the dense key sets of discretize and of the
// exact trace.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include <octomap/OcTreeKey.h>  // (which needs <cstdint> and <vector> before it)

namespace octofuse {

/// A box of keys, as the voxels of a bitmap: a ray set's (its origin and every end, one voxel
/// wider on each side: computeRayKeys' float error can take a ray one voxel past its end
/// key).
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

  /// The box of the keys from `lo` to `hi`, `margin` keys wider on each side.
  static KeyBox between(const octomap::OcTreeKey& lo, const octomap::OcTreeKey& hi, int margin) {
    KeyBox box;
    for (int d = 0; d < 3; ++d) {
      box.lo[d] = int{lo[d]} - margin;
      box.n[d] = static_cast<std::uint32_t>(int{hi[d]} - int{lo[d]} + 1 + 2 * margin);
    }
    return box;
  }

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
  bool test(std::uint64_t i) const { return data_[i >> 6] >> (i & 63) & 1; }
  /// Sets bit i (with no other thread marking); whether it was set before.
  bool testAndSet(std::uint64_t i) {
    std::uint64_t& word = data_[i >> 6];
    const std::uint64_t bit = std::uint64_t{1} << (i & 63);
    const bool was = word & bit;
    word |= bit;
    return was;
  }

 private:
  struct Free {
    void operator()(std::uint64_t* p) const;
  };
  KeyBox box_;
  std::uint64_t bits_ = 0;
  std::size_t words_ = 0;
  std::unique_ptr<std::uint64_t[], Free> data_;
};

}  // namespace octofuse
