// Open-addressing hash tables for octree keys and shard codes (48-bit values packed into 64).
//
// octomap::KeySet is a node-based unordered_set (tr1 on Debian's OctoMap, which has no move
// constructor: moving one copies it): a malloc per key, a pointer chase per probe. These
// keep the keys in one array (linear probing, at most half full), so an insert is a
// multiply, a shift and usually one cache line, and iterating is a scan of an array that
// threads can split by slot ranges.
#pragma once

#include <octomap/OcTreeKey.h>

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

namespace octofuse {

inline std::uint64_t packKey(const octomap::OcTreeKey& key) {
  return key[0] | (std::uint64_t{key[1]} << 16) | (std::uint64_t{key[2]} << 32);
}

inline octomap::OcTreeKey unpackKey(std::uint64_t packed) {
  return octomap::OcTreeKey(static_cast<octomap::key_type>(packed),
                            static_cast<octomap::key_type>(packed >> 16),
                            static_cast<octomap::key_type>(packed >> 32));
}

/// A map from packed 48-bit values to `Value` (an empty struct for a set: the slots are
/// then 8 bytes). Not thread-safe for writes; concurrent reads are fine.
template <typename Value>
class FlatTable {
 public:
  static constexpr std::uint64_t kEmpty = ~std::uint64_t{0};  // no packed value: 48 bits

  struct Slot : Value {
    std::uint64_t packed = kEmpty;
  };

  explicit FlatTable(std::size_t expected = 0) {
    std::size_t capacity = 64;
    while (capacity < 2 * expected) capacity *= 2;
    reset(capacity);
  }

  /// The value of `packed`, inserted (value-initialised) when absent; .second is whether
  /// it was. The reference lives until the next insert.
  std::pair<Value*, bool> emplace(std::uint64_t packed) {
    std::size_t i = probe(packed);
    if (slots_[i].packed == packed) return {&slots_[i], false};
    if (2 * (size_ + 1) > slots_.size()) {
      grow();
      i = probe(packed);
    }
    slots_[i].packed = packed;
    ++size_;
    return {&slots_[i], true};
  }

  bool insert(std::uint64_t packed) { return emplace(packed).second; }

  const Value* find(std::uint64_t packed) const {
    const std::size_t i = probe(packed);
    return slots_[i].packed == packed ? &slots_[i] : nullptr;
  }

  bool contains(std::uint64_t packed) const { return slots_[probe(packed)].packed == packed; }

  std::size_t size() const { return size_; }

  /// The slot array, for scans (skip slots whose .packed is kEmpty); threads may scan
  /// disjoint ranges of it.
  const std::vector<Slot>& slots() const { return slots_; }

 private:
  std::size_t probe(std::uint64_t packed) const {
    std::size_t i = static_cast<std::size_t>((packed * 0x9E3779B97F4A7C15ull) >> shift_);
    while (slots_[i].packed != packed && slots_[i].packed != kEmpty) i = (i + 1) & mask_;
    return i;
  }

  void reset(std::size_t capacity) {
    slots_.assign(capacity, Slot{});
    mask_ = capacity - 1;
    shift_ = 64;
    for (std::size_t c = capacity; c > 1; c >>= 1) --shift_;
    size_ = 0;
  }

  void grow() {
    std::vector<Slot> old = std::move(slots_);
    reset(2 * old.size());
    for (const Slot& s : old)
      if (s.packed != kEmpty) {
        const std::size_t i = probe(s.packed);
        slots_[i] = s;
        ++size_;
      }
  }

  std::vector<Slot> slots_;
  std::size_t mask_ = 0, size_ = 0;
  int shift_ = 64;
};

namespace detail {
struct NoValue {};
}  // namespace detail

/// A set of octree keys.
class FlatKeySet {
 public:
  using Table = FlatTable<detail::NoValue>;

  explicit FlatKeySet(std::size_t expected = 0) : table_(expected) {}
  bool insert(const octomap::OcTreeKey& key) { return table_.insert(packKey(key)); }
  bool contains(const octomap::OcTreeKey& key) const { return table_.contains(packKey(key)); }
  bool containsPacked(std::uint64_t packed) const { return table_.contains(packed); }
  std::size_t size() const { return table_.size(); }
  const std::vector<Table::Slot>& slots() const { return table_.slots(); }

  /// Calls f(key) for every key, in slot order.
  template <typename F>
  void forEach(F&& f) const {
    for (const auto& s : table_.slots())
      if (s.packed != Table::kEmpty) f(unpackKey(s.packed));
  }

 private:
  Table table_;
};

}  // namespace octofuse
