// The colour points of a colour insert (OctoMap's ColorOcTree): the points a ColorOcTree
// user hands to integrateNodeColor after insertPointCloud (each hit not beyond the Euclidean
// max range, with a key), with their colours. The ray sources collect them as they write
// the rays (stage 1), each voxel's points linked in input order, for the colour pass that
// follows the occupancy update (tree/color.cpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include <octomap/OcTreeKey.h>
#include <octomap/octomap_types.h>

#include "octofuse/rays/key_space.hpp"
#include "octofuse/util/flat_table.hpp"

namespace octofuse {

struct Ray;

/// A colour point: its colour (r | g << 8 | b << 16) and the place of the next point of its
/// voxel (kLast: none).
struct ColorPoint {
  static constexpr std::uint32_t kLast = ~std::uint32_t{0};
  std::uint32_t color;
  std::uint32_t next;
};

/// One chunk of the input: its voxels' keys, in the order first seen, its points' places,
/// and each voxel's points there, linked in input order: the first and last (places).
struct ColorSegment {
  std::vector<octomap::OcTreeKey> keys;
  std::size_t first = 0, points = 0;  ///< places [first, first + points)
  std::vector<std::uint32_t> head, tail;
  struct Voxel {
    std::uint32_t voxel;
  };
  FlatTable<Voxel> table;  ///< (the writer's: each key's voxel)
};

/// A colour insert's points: one segment per chunk of the input (in input order), whose
/// points have places in `points` in input order (a chunk's from where its input starts),
/// and the colours they came from (rgb + 3 * index: a cloud's points, a depth image's
/// pixels). Its memory is kept by the thread that made it for its next batch (fresh
/// allocations of a frame's size are page faults).
class ColorBatch {
 public:
  ColorBatch() = default;
  /// A batch for colours `rgb` (null: an insert without colours), without segments.
  explicit ColorBatch(const std::uint8_t* rgb) : rgb_(rgb) {}
  ~ColorBatch();
  ColorBatch(ColorBatch&& other) noexcept;
  ColorBatch& operator=(ColorBatch&& other) noexcept;
  ColorBatch(const ColorBatch&) = delete;
  ColorBatch& operator=(const ColorBatch&) = delete;

  /// Makes `segments` empty segments, with `places` places for their points.
  void start(std::size_t segments, std::size_t places);
  const std::uint8_t* rgb() const { return rgb_; }
  std::vector<ColorSegment>& segments() { return segments_; }
  const std::vector<ColorSegment>& segments() const { return segments_; }
  ColorPoint* points() { return points_.data(); }
  /// The number of points (of all segments).
  std::size_t count() const;

 private:
  const std::uint8_t* rgb_ = nullptr;
  std::vector<ColorSegment> segments_;
  std::vector<ColorPoint> points_;
};

/// Adds one chunk's colour points, in input order, to its (empty) segment of `batch`, at the
/// places from `first` on (up to where the next chunk's start), each linked to the previous
/// point of its voxel as it comes.
class ColorWriter {
 public:
  ColorWriter(const KeySpace& space, ColorBatch& batch, std::size_t segment, std::size_t first);
  ~ColorWriter();
  ColorWriter(const ColorWriter&) = delete;
  ColorWriter& operator=(const ColorWriter&) = delete;

  /// The point `end` of input element `index`, with its key as integrateNodeColor computes
  /// it from the float point (a point without one has no colour).
  [[gnu::always_inline]] void add(const octomap::point3d& end, std::uint32_t index) {
    octomap::OcTreeKey key;
    if (space_.toKey(end.x(), end.y(), end.z(), key)) add(key, index);
  }
  /// The point of input element `index` in voxel `key`; true if the segment had no point in
  /// that voxel before.
  [[gnu::always_inline]] bool add(const octomap::OcTreeKey& key, std::uint32_t index) {
    return put(recent_.data(), static_cast<std::uint32_t>(next_++), packKey(key), index);
  }
  /// The points of the hits among `rays` [from, to): eight at a time where the CPU runs the
  /// AVX-512 kernels (util/vector_kernels.hpp), one at a time otherwise. Unless `all`, it
  /// may stop before `to` (where a block of 64 rays would not be whole): returns where it
  /// stopped, for the next call to go on from.
  std::size_t addHits(const Ray* rays, std::size_t from, std::size_t to, bool all);

 private:
  /// A recent voxel: its key, its index, and the place of its last point so far (kept here
  /// while it is recent, in the segment's tails after).
  struct Recent {
    std::uint64_t packed = ~std::uint64_t{0};  // no key's: keys use 48 bits
    std::uint32_t voxel = 0, tail = 0;
  };
  static constexpr unsigned kRecentBits = 10;
  /// The point of input element `index` in voxel `packed` (packKey), at place `at`; true if
  /// the voxel is new to the segment.
  [[gnu::always_inline]] bool put(Recent* recents, std::uint32_t at, std::uint64_t packed,
                                  std::uint32_t index) {
    const std::uint8_t* c = rgb_ + 3 * std::size_t{index};
    return putColor(recents, at, packed,
                    c[0] | (std::uint32_t{c[1]} << 8) | (std::uint32_t{c[2]} << 16));
  }
  /// put's point with its colour (r | g << 8 | b << 16).
  [[gnu::always_inline]] bool putColor(Recent* recents, std::uint32_t at, std::uint64_t packed,
                                       std::uint32_t color) {
    points_[at] = ColorPoint{color, ColorPoint::kLast};
    // neighbouring points share voxels, or alternate between a few, and the next row sees
    // the same ones: a cache of the recent ones before the segment's table (one branch,
    // rarely taken: a test of the last voxel first would be a branch taken at random)
    Recent& recent = recents[(packed * 0x9E3779B97F4A7C15ull) >> (64 - kRecentBits)];
    if (recent.packed != packed) return replace(recent, packed, at);
    points_[recent.tail].next = at;
    recent.tail = at;
    return false;
  }
  /// addHits one ray at a time (rays [from, to)), and eight at a time.
  void addHitsOne(const Ray* rays, std::size_t from, std::size_t to);
  std::size_t addHitsEight(const Ray* rays, std::size_t from, std::size_t to, bool all);
  /// `recent` (written back to the segment's tails) replaced by voxel `packed`, with the point
  /// at `at` added; true if the voxel is new to the segment.
  [[gnu::noinline]] bool replace(Recent& recent, std::uint64_t packed, std::uint32_t at);
  const KeySpace& space_;
  const std::uint8_t* rgb_;
  ColorSegment& segment_;
  ColorPoint* points_;
  std::size_t next_;
  std::vector<Recent> recent_;
};

}  // namespace octofuse
