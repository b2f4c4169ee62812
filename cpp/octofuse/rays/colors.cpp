// The colour points of a colour insert (rays/colors.hpp): the batch's kept memory and the
// writer's new voxels.
#include "octofuse/rays/colors.hpp"

#include <utility>

#include "octofuse/rays/eight_ends.hpp"
#include "octofuse/rays/rays.hpp"
#include "octofuse/util/vector_kernels.hpp"

namespace octofuse {

namespace {

// What a thread keeps between colour inserts: places for up to 2^21 points (16 MB; a Kinect
// frame has 307k) and up to 2^18 voxels (their tables ~16 MB), released after a bigger insert.
constexpr std::size_t kKeptColorPoints = std::size_t{1} << 21;
constexpr std::size_t kKeptColorVoxels = std::size_t{1} << 18;

struct Kept {
  std::vector<ColorSegment> segments;
  std::vector<ColorPoint> points;
};

Kept& kept() {
  static thread_local Kept k;
  return k;
}

}  // namespace

void ColorBatch::start(std::size_t segments, std::size_t places) {
  if (segments_.empty() && points_.empty()) {
    segments_.swap(kept().segments);
    points_.swap(kept().points);
  }
  segments_.resize(segments);
  for (ColorSegment& s : segments_) {  // (empty: the rest is cleared by the segment's writer)
    s.keys.clear();
    s.first = s.points = 0;
  }
  // (kept places are written by the writers only: a vector grows, written once, past them)
  if (points_.size() < places) points_.resize(places);
}

ColorBatch::~ColorBatch() {
  if (segments_.empty() && points_.empty()) return;
  std::size_t voxels = 0;
  for (const ColorSegment& s : segments_) voxels += s.keys.capacity();
  Kept& spare = kept();
  if (points_.capacity() <= kKeptColorPoints && voxels <= kKeptColorVoxels &&
      spare.segments.empty() && spare.points.empty()) {
    spare.segments.swap(segments_);
    spare.points.swap(points_);
  }
}

ColorBatch::ColorBatch(ColorBatch&& other) noexcept
    : rgb_(other.rgb_),
      segments_(std::move(other.segments_)),
      points_(std::move(other.points_)) {
  other.segments_.clear();
  other.points_.clear();
}

ColorBatch& ColorBatch::operator=(ColorBatch&& other) noexcept {
  if (this != &other) {
    rgb_ = other.rgb_;
    segments_.swap(other.segments_);
    points_.swap(other.points_);
  }
  return *this;
}

std::size_t ColorBatch::count() const {
  std::size_t n = 0;
  for (const ColorSegment& s : segments_) n += s.points;
  return n;
}

ColorWriter::ColorWriter(const KeySpace& space, ColorBatch& batch, std::size_t segment,
                         std::size_t first)
    : space_(space),
      rgb_(batch.rgb()),
      segment_(batch.segments()[segment]),
      points_(batch.points()),
      next_(first),
      recent_(std::size_t{1} << kRecentBits) {
  // (here, on the thread that writes the segment: its table's slots are written where they
  // are used, not on the thread that started the batch)
  segment_.keys.clear();
  segment_.head.clear();
  segment_.tail.clear();
  segment_.table.clear();
  segment_.first = first;
  segment_.points = 0;
}

ColorWriter::~ColorWriter() {
  segment_.points = next_ - segment_.first;
  for (const Recent& r : recent_)
    if (r.packed != ~std::uint64_t{0}) segment_.tail[r.voxel] = r.tail;
}

std::size_t ColorWriter::addHits(const Ray* rays, std::size_t from, std::size_t to, bool all) {
#ifdef OCTOFUSE_EIGHT_ENDS
  if (vectorKernels() == VectorKernels::kAvx512) return addHitsEight(rays, from, to, all);
#endif
  (void)all;
  addHitsOne(rays, from, to);
  return to;
}

void ColorWriter::addHitsOne(const Ray* rays, std::size_t from, std::size_t to) {
  // (in locals: the loop keeps them in registers, which the rare call to replace does not
  // touch; as members they would be stored and loaded again for every point)
  std::uint32_t at = static_cast<std::uint32_t>(next_);
  Recent* recent = recent_.data();
  for (std::size_t i = from; i < to; ++i) {
    if (!rays[i].hit) continue;
    const octomap::point3d end = rays[i].end;
    std::uint64_t packed;
    if (space_.toPackedKey(end.x(), end.y(), end.z(), packed))
      put(recent, at++, packed, rays[i].index);
  }
  next_ = at;
}

#ifdef OCTOFUSE_EIGHT_ENDS
OCTOFUSE_AVX512_BEGIN

// The keys of eight rays' ends at once, packed (packKey), and their colours, for a block of
// 64 rays; then the block's points one by one (the keys' arithmetic was most of a point's
// instructions; the points read the keys once the stores of the whole block are done, not
// from a store still in flight).
std::size_t ColorWriter::addHitsEight(const Ray* rays, std::size_t from, std::size_t to,
                                      bool all) {
  constexpr std::size_t kBlock = 64;
  std::uint32_t at = static_cast<std::uint32_t>(next_);
  Recent* recent = recent_.data();
  alignas(64) std::uint64_t packed[kBlock];
  alignas(64) std::uint32_t colors[kBlock];
  std::size_t i = from;
  while (i + kBlock <= to) {
    std::uint64_t hits = 0;
    bool slow = false;
    for (std::size_t g = 0; g < kBlock / 8; ++g) {
      const EightEnds ends = loadEightEnds(rays + i + 8 * g);
      __m512i key[3];
      const __mmask8 near = eightKeys(space_, ends.xyz, key);
      slow |= (near & ends.hit) != ends.hit;  // (an end beyond toKey's fast bound)
      hits |= std::uint64_t{ends.hit} << (8 * g);
      _mm512_store_si512(packed + 8 * g,
                         _mm512_or_si512(_mm512_or_si512(key[0], _mm512_slli_epi64(key[1], 16)),
                                         _mm512_slli_epi64(key[2], 32)));
      // each hit's colour: the 32 bits from the byte before its 3, shifted (the input's
      // first element has no byte before it: the one-by-one path)
      const __m512i index =
          _mm512_cvtepu32_epi64(_mm256_and_si256(ends.bits, _mm256_set1_epi32(0x7fffffff)));
      slow |= _mm512_mask_cmpeq_epi64_mask(ends.hit, index, _mm512_setzero_si512()) != 0;
      const __m512i offset = _mm512_sub_epi64(_mm512_mullo_epi64(index, _mm512_set1_epi64(3)),
                                              _mm512_set1_epi64(1));
      const __m256i word =
          _mm512_mask_i64gather_epi32(_mm256_setzero_si256(), ends.hit & ~_mm512_cmpeq_epi64_mask(index, _mm512_setzero_si512()),
                                      offset, rgb_, 1);
      _mm256_store_si256(reinterpret_cast<__m256i*>(colors + 8 * g), _mm256_srli_epi32(word, 8));
    }
    if (slow) {
      next_ = at;
      addHitsOne(rays, i, i + kBlock);
      at = static_cast<std::uint32_t>(next_);
    } else {
      for (; hits; hits &= hits - 1) {
        const int k = __builtin_ctzll(hits);
        putColor(recent, at++, packed[k], colors[k]);
      }
    }
    i += kBlock;
  }
  next_ = at;
  if (!all) return i;
  addHitsOne(rays, i, to);
  return to;
}

OCTOFUSE_AVX512_END
#endif

bool ColorWriter::replace(Recent& recent, std::uint64_t packed, std::uint32_t at) {
  ColorSegment& s = segment_;
  if (recent.packed != ~std::uint64_t{0}) s.tail[recent.voxel] = recent.tail;
  const auto [slot, fresh] = s.table.emplace(packed);
  if (fresh) {
    slot->voxel = static_cast<std::uint32_t>(s.keys.size());
    s.keys.push_back(unpackKey(packed));
    s.head.push_back(at);
    s.tail.push_back(at);
    recent = Recent{packed, slot->voxel, at};
    return true;
  }
  const std::uint32_t v = slot->voxel;
  points_[s.tail[v]].next = at;
  recent = Recent{packed, v, at};
  return false;
}

}  // namespace octofuse
