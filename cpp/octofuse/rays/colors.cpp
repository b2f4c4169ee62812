// The colour points of a colour insert (rays/colors.hpp): the batch's kept memory and the
// writer's new voxels.
#include "octofuse/rays/colors.hpp"

#include <utility>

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
  for (ColorSegment& s : segments_) {
    s.keys.clear();
    s.head.clear();
    s.tail.clear();
    s.table.clear();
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
  segment_.first = first;
  segment_.points = 0;
}

ColorWriter::~ColorWriter() {
  segment_.points = next_ - segment_.first;
  for (const Recent& r : recent_)
    if (r.packed != ~std::uint64_t{0}) segment_.tail[r.voxel] = r.tail;
}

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
