// Open-addressing hash tables for octree keys and shard codes (48-bit values packed into 64).
//
// octomap::KeySet is a node-based unordered_set (tr1 on Debian's OctoMap, which has no move
// constructor: moving one copies it): a malloc per key, a pointer chase per probe. These
// keep the keys in one array (linear probing, at most half full), so an insert is a
// multiply, a shift and usually one cache line, and iterating is a scan of an array that
// threads can split by slot ranges.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include <octomap/OcTreeKey.h>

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

  /// An empty table; slots are allocated by the first insert (or for `expected` entries).
  explicit FlatTable(std::size_t expected = 0) {
    if (expected > 0) rehash(capacityFor(expected));
  }

  // a moved-from table is empty (and valid)
  FlatTable(FlatTable&& other) noexcept { swap(other); }
  FlatTable& operator=(FlatTable&& other) noexcept {
    FlatTable moved;
    moved.swap(other);
    swap(moved);
    return *this;
  }
  FlatTable(const FlatTable&) = default;
  FlatTable& operator=(const FlatTable&) = default;

  /// The value of `packed`, inserted (value-initialised) when absent; .second is whether
  /// it was. The reference lives until the next insert.
  std::pair<Value*, bool> emplace(std::uint64_t packed) {
    if (slots_.empty()) rehash(capacityFor(0));
    std::size_t i = probe(packed);
    if (slots_[i].packed == packed) return {&slots_[i], false};
    if (2 * (size_ + 1) > slots_.size()) {
      rehash(2 * slots_.size());
      i = probe(packed);
    }
    slots_[i].packed = packed;
    ++size_;
    return {&slots_[i], true};
  }

  /// Room for `n` entries without growing, and at least `slots` slots. Before inserting
  /// another table's entries (in its slot order, so in its hash order) reserve its slot
  /// count: a smaller table would take them in one long probe run.
  void reserve(std::size_t n, std::size_t slots = 0) {
    const std::size_t capacity = std::max(capacityFor(n), slots);
    if (capacity > slots_.size()) rehash(capacity);
  }

  bool insert(std::uint64_t packed) { return emplace(packed).second; }

  /// Empties the table, keeping its slots.
  void clear() {
    std::fill(slots_.begin(), slots_.end(), Slot{});
    size_ = 0;
  }

  const Value* find(std::uint64_t packed) const {
    if (slots_.empty()) return nullptr;
    const std::size_t i = probe(packed);
    return slots_[i].packed == packed ? &slots_[i] : nullptr;
  }

  bool contains(std::uint64_t packed) const {
    return !slots_.empty() && slots_[probe(packed)].packed == packed;
  }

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

  static std::size_t capacityFor(std::size_t n) {
    std::size_t capacity = 64;  // a power of two, at most half full
    while (capacity < 2 * n) capacity *= 2;
    return capacity;
  }

  // Moves the entries into `capacity` (a power of two) slots; the table is unchanged when
  // the allocation fails.
  void rehash(std::size_t capacity) {
    FlatTable bigger(capacity, 0);
    for (const Slot& s : slots_)
      if (s.packed != kEmpty) {
        bigger.slots_[bigger.probe(s.packed)] = s;
        ++bigger.size_;
      }
    swap(bigger);
  }

  FlatTable(std::size_t capacity, int) : slots_(capacity, Slot{}), mask_(capacity - 1) {
    for (std::size_t c = capacity; c > 1; c >>= 1) --shift_;
  }

  void swap(FlatTable& other) noexcept {
    slots_.swap(other.slots_);
    std::swap(mask_, other.mask_);
    std::swap(size_, other.size_);
    std::swap(shift_, other.shift_);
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

  /// Adds every key of `other`.
  void merge(const FlatKeySet& other) {
    table_.reserve(size() + other.size(), other.slots().size());
    for (const auto& s : other.slots())
      if (s.packed != Table::kEmpty) table_.insert(s.packed);
  }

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
