// The last step of stage 1, shared by every ray source: discretize, the Euclidean cut, the
// rays OctoMap cannot trace.
#include "octofuse/util/flat_table.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/rays/rays.hpp"
#include "octofuse/rays/sources.hpp"
#include "octofuse/util/recent_keys.hpp"
#include "octofuse/util/key_box.hpp"

#include <algorithm>
#include <cstring>
#include <memory>

namespace octofuse {

namespace {

using octomap::OcTreeKey;
using octomap::point3d;

// OctoMap's computeDiscreteUpdate: one ray per end voxel (the first seen, hits and rays
// without return apart), ending at the voxel's centre. The de-duplication runs on several
// threads over slices of the rays; a slice's first ray of a voxel is kept unless an earlier
// slice has one, so the kept ray is the first overall. Rays keep their order, so
// neighbouring rays stay neighbours (the integrators' key caches rely on it). Each slice's
// voxels seen are bits of the ends' key box (the source measured the ends' extent), or hash
// sets where the box is too large.
constexpr std::uint64_t kMaxDiscreteBoxVoxels = std::uint64_t{1} << 26;  // 8 MiB of bits

void discretize(const KeySpace& space, RaySet& set, int threads) {
  const std::size_t n = set.rays.size();
  const std::size_t parts =
      std::max<std::size_t>(1, std::min<std::size_t>(threads, n / 65536 + 1));
  OcTreeKey key_lo, key_hi;
  space.toKey(set.extent.lo[0], set.extent.lo[1], set.extent.lo[2], key_lo);
  space.toKey(set.extent.hi[0], set.extent.hi[1], set.extent.hi[2], key_hi);
  const KeyBox box = KeyBox::between(key_lo, key_hi, 0);
  const bool dense = box.voxels() <= kMaxDiscreteBoxVoxels;
  // per slice: the voxels seen, hits' and rays' without return (bits or hash sets)
  std::vector<std::unique_ptr<KeyBitmap>> hit_bits(dense ? parts : 0), free_bits(dense ? parts : 0);
  std::vector<FlatKeySet> hit_keys(dense ? 0 : parts), free_keys(dense ? 0 : parts);
  std::vector<std::vector<std::size_t>> firsts(parts);
  auto indexOf = [&](const OcTreeKey& key) {
    std::uint64_t i = 0;
    box.index(key[0], key[1], key[2], i);  // (every end's key is in the box)
    return i;
  };
  runParallel(parts, [&](std::size_t part) {
    std::vector<std::size_t> order;
    if (dense) {
      auto hits = std::make_unique<KeyBitmap>(box), frees = std::make_unique<KeyBitmap>(box);
      for (std::size_t i = n * part / parts; i < n * (part + 1) / parts; ++i) {
        const Ray& ray = set.rays[i];
        OcTreeKey key;
        space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), key);  // (sources checked the range)
        if (!(ray.hit ? *hits : *frees).testAndSet(indexOf(key))) order.push_back(i);
      }
      hit_bits[part] = std::move(hits);
      free_bits[part] = std::move(frees);
    } else {
      // local containers: the shared vectors' elements sit on one cache line
      FlatKeySet hits, frees;
      RecentKeys recent;  // neighbouring rays share voxels: most never reach a set
      for (std::size_t i = n * part / parts; i < n * (part + 1) / parts; ++i) {
        const Ray& ray = set.rays[i];
        OcTreeKey key;
        space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), key);
        // one cache for both kinds: a ray without return's key is cached with a bit flipped
        OcTreeKey tagged = key;
        if (!ray.hit) tagged[1] ^= 0x8000;
        if (recent.seen(tagged)) continue;
        if ((ray.hit ? hits : frees).insert(key)) order.push_back(i);
      }
      hit_keys[part] = std::move(hits);
      free_keys[part] = std::move(frees);
    }
    firsts[part] = std::move(order);
  });
  // the kept rays, in order, into a vector of their own (the set's goes back to the thread's
  // spares whole, its rays constructed for the next insert)
  RayVector rays;
  std::vector<float> sigma;
  for (std::size_t t = 0; t < parts; ++t) {
    for (std::size_t i : firsts[t]) {
      const Ray& ray = set.rays[i];
      OcTreeKey key;
      space.toKey(ray.end.x(), ray.end.y(), ray.end.z(), key);
      bool earlier = false;
      for (std::size_t s = 0; s < t && !earlier; ++s)
        earlier = dense ? (ray.hit ? hit_bits[s] : free_bits[s])->test(indexOf(key))
                        : (ray.hit ? hit_keys[s] : free_keys[s]).contains(key);
      if (earlier) continue;
      rays.push_back(Ray{space.tree().keyToCoord(key), ray.index, ray.hit});
      if (!set.sigma.empty()) sigma.push_back(set.sigma[i]);
    }
  }
  std::swap(set.rays, rays);
  keepRays(std::move(rays));
  set.sigma = std::move(sigma);
}

}  // namespace

namespace {

// What a thread keeps of its ray vectors: at most 8, holding at most 2^22 rays (80 MB).
constexpr std::size_t kKeptVectors = 8;
constexpr std::size_t kKeptRays = std::size_t{1} << 22;
struct Spare {
  std::vector<RayVector> vectors;
  std::size_t rays = 0;
};
Spare& spare() {
  static thread_local Spare kept;
  return kept;
}

}  // namespace

RayVector spareRays() {
  Spare& s = spare();
  if (s.vectors.empty()) return {};
  auto largest = std::max_element(s.vectors.begin(), s.vectors.end(),
                                  [](const auto& a, const auto& b) { return a.capacity() < b.capacity(); });
  RayVector out = std::move(*largest);
  s.vectors.erase(largest);
  s.rays -= out.capacity();
  out.clear();
  return out;
}

void keepRays(RayVector&& rays) {
  if (rays.capacity() == 0) return;
  Spare& s = spare();
  if (s.vectors.size() >= kKeptVectors || s.rays + rays.capacity() > kKeptRays) return;
  s.rays += rays.capacity();
  s.vectors.push_back(std::move(rays));
}

void finishRays(const KeySpace& space, RaySet& set, bool discretize_rays, int threads) {
  if (set.finished) return;  // (the source applied the last rule as it wrote the rays)
  if (discretize_rays) discretize(space, set, threads);
  const point3d origin = set.origin;
  const bool weighted = !set.sigma.empty();
  const detail::RayFinish finish(space, origin, set.cut_range);
  // chunks of the rays, each kept in place at its chunk's start, on several threads; then the
  // chunks' kept rays are moved together (nothing moves when none was dropped)
  const std::size_t n = set.rays.size();
  const std::size_t parts = std::clamp<std::size_t>(n / 65536, 1, std::max(threads, 1));
  std::vector<std::size_t> kept(parts, 0);
  std::vector<InsertStats> counts(parts);
  std::vector<RaySet::Extent> extents(parts);
  runParallel(parts, [&](std::size_t p) {
    const std::size_t begin = n * p / parts, end = n * (p + 1) / parts;
    std::size_t out = begin;
    InsertStats c;
    RaySet::Extent e{
        {origin.x(), origin.y(), origin.z()}, {origin.x(), origin.y(), origin.z()}, 0.0};
    for (std::size_t i = begin; i < end; ++i) {
      const Ray& ray = set.rays[i];
      point3d end = ray.end;
      bool hit = ray.hit;
      const std::uint32_t index = ray.index;
      float sigma = weighted ? set.sigma[i] : 0.0f;
      if (!finish.apply(end, hit, sigma, c, e)) continue;
      detail::RayWriter::store(&set.rays[out], end, index, hit);
      if (weighted) set.sigma[out] = sigma;
      ++out;
    }
    kept[p] = out - begin;
    counts[p] = c;
    extents[p] = e;
  });
  std::size_t total = 0;
  set.extent = extents[0];
  for (std::size_t p = 0; p < parts; ++p) {
    const std::size_t begin = n * p / parts;
    if (total != begin) {
      std::move(set.rays.begin() + begin, set.rays.begin() + begin + kept[p],
                set.rays.begin() + total);
      if (weighted)
        std::move(set.sigma.begin() + begin, set.sigma.begin() + begin + kept[p],
                  set.sigma.begin() + total);
    }
    total += kept[p];
    set.stats.dropped += counts[p].dropped;
    set.stats.hits += counts[p].hits;
    set.stats.free_rays += counts[p].free_rays;
    if (p > 0) set.extent.merge(extents[p]);
  }
  set.rays.resize(total);
  if (weighted) set.sigma.resize(total);
  set.finished = true;
}

}  // namespace octofuse
