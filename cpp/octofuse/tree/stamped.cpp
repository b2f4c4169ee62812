// Commits of colour and stamped maps and of maps with change detection on (commit()'s other
// branch), time stamps (OcTreeStamped) and OctoMap's change detection.
#include <algorithm>
#include <atomic>
#include <ctime>
#include <mutex>
#include <shared_mutex>

#include "octofuse/occupancy_map.hpp"
#include "octofuse/util/parallel.hpp"
#include "octofuse/util/stopwatch.hpp"
#include "octofuse/ops/parity_detail.hpp"
#include "octofuse/tree/sharded_update.hpp"
#include "octofuse/ops/pruned_ops.hpp"

namespace octofuse {

namespace {

using octomap::OcTreeKey;

constexpr std::int8_t kUnknown = -1;

// OctoMap's record of a state flip (updateNodeRecurs with use_change_detection): a key not
// recorded is added as changed, one recorded as changed (not created) is dropped: it flipped
// back.
using ChangeMap = std::unordered_map<OcTreeKey, bool, OcTreeKey::KeyHash>;

void recordFlip(ChangeMap& changed, const OcTreeKey& key) {
  auto it = changed.find(key);
  if (it == changed.end())
    changed.emplace(key, false);
  else if (!it->second)
    changed.erase(it);
}

}  // namespace

void OccupancyMap::applyToTree(std::vector<KeyUpdate>& updates, UpdateTimes* times) {
  const std::size_t n = updates.size();
  // Change detection, as OctoMap's updateNodeRecurs does it per key: a key unknown before
  // gets a node created for it (recorded as created); a known one is recorded when its state
  // flips. Each key is updated once, so its state before and after the whole update set are
  // its state before and after its own update.
  std::vector<std::int8_t> before;
  auto stateOf = [&](const OcTreeKey& key) -> std::int8_t {
    const octomap::OcTreeNode* node = withTree([&](const auto& t) -> const octomap::OcTreeNode* {
      return t.search(key);
    });
    return node ? (occupancyTree().isNodeOccupied(node) ? 1 : 0) : kUnknown;
  };
  if (track_changes_) {
    before.resize(n);
    forBlocks(n, threads_, 8192, [&](std::size_t from, std::size_t to) {
      for (std::size_t i = from; i < to; ++i) before[i] = stateOf(updates[i].key);
    });
  }
  const unsigned int stamp = currentStamp();
  // the sharded update of the map's tree (exactly OctoMap's serial updateNode calls on that
  // tree type; a stamped tree stamps each updated leaf with `stamp`)
  if (stamped_) stamped_->stamp = stamp;
  withTree([&](auto& tree) { applyUpdates(tree, updates, threads_, times); });
  if (track_updates_)
    for (const KeyUpdate& u : updates) updated_.insert(u.key);
  if (track_changes_) {
    for (std::size_t i = 0; i < n; ++i) {
      if (before[i] == kUnknown)
        changed_.emplace(updates[i].key, true);
      else if (before[i] != stateOf(updates[i].key))
        recordFlip(changed_, updates[i].key);
    }
  }
  if (color_ && pending_colors_) {
    Stopwatch clock;
    integrateColors(*pending_colors_);
    if (times) times->color_ms += clock.lap();
  }
  if (stamped_ && auto_decay_ >= 0)
    decayLocked(static_cast<unsigned int>(std::min(auto_decay_, 4294967295.0)), stamp);
}

unsigned int OccupancyMap::currentStamp() const {
  return has_time_ ? time_ : static_cast<unsigned int>(std::time(nullptr));
}

void OccupancyMap::setTime(bool has_time, unsigned int seconds) {
  std::unique_lock lock(mutex_);
  if (!stamped_) throw InvalidArgument("time stamps need a stamped map (stamped=True)");
  has_time_ = has_time;
  time_ = seconds;
}

bool OccupancyMap::time(unsigned int& seconds) const {
  std::shared_lock lock(mutex_);
  seconds = time_;
  return has_time_;
}

void OccupancyMap::setAutoDecay(double older_than) {
  std::unique_lock lock(mutex_);
  if (!stamped_) throw InvalidArgument("decay needs a stamped map (stamped=True)");
  auto_decay_ = older_than;
}

std::size_t OccupancyMap::decay(unsigned int older_than, unsigned int now) {
  std::unique_lock lock(mutex_);
  if (!stamped_) throw InvalidArgument("decay needs a stamped map (stamped=True)");
  return decayLocked(older_than, now);
}

// OcTreeStamped::degradeOutdatedNodes with `now` for time(NULL): one miss without a new
// stamp (integrateMissNoTime) for each occupied leaf older than older_than, leaves only (the
// inner nodes keep their values, as in OctoMap). While recording, every finest voxel of those
// leaves is recorded.
std::size_t OccupancyMap::decayLocked(unsigned int older_than, unsigned int now) {
  std::size_t decayed = 0;
  for (auto it = stamped_->begin_leafs(), end = stamped_->end_leafs(); it != end; ++it) {
    if (!stamped_->isNodeOccupied(*it) || !((now - it->getTimestamp()) > older_than)) continue;
    stamped_->integrateMissNoTime(&*it);
    ++decayed;
    if (!track_changes_ && !track_updates_) continue;
    const bool flipped = !stamped_->isNodeOccupied(*it);
    detail::forEachFinestKey(it.getKey(), it.getDepth(), detail::kAllLo, detail::kAllHi,
                             [&](const OcTreeKey& k) {
                               if (track_changes_ && flipped) recordFlip(changed_, k);
                               markUpdated(k);
                             });
  }
  return decayed;
}

void OccupancyMap::stamps(const double* xyz, std::size_t n, std::int64_t* out) const {
  std::shared_lock lock(mutex_);
  if (!stamped_) throw InvalidArgument("time stamps need a stamped map (stamped=True)");
  for (std::size_t i = 0; i < n; ++i) {
    OcTreeKey key;
    const octomap::OcTreeNodeStamped* node = nullptr;
    if (toKey(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], key)) node = stamped_->search(key);
    out[i] = node ? static_cast<std::int64_t>(node->getTimestamp()) : -1;
  }
}

void OccupancyMap::setChangeDetection(bool enable) {
  std::unique_lock lock(mutex_);
  track_changes_ = enable;
}

bool OccupancyMap::changeDetection() const {
  std::shared_lock lock(mutex_);
  return track_changes_;
}

std::vector<ChangedKey> OccupancyMap::changedKeys(bool reset) {
  std::unique_lock lock(mutex_);
  std::vector<ChangedKey> out;
  out.reserve(changed_.size());
  for (const auto& [key, created] : changed_) out.push_back(ChangedKey{key, created});
  if (reset) changed_.clear();
  return out;
}

void OccupancyMap::resetChangeDetection() {
  std::unique_lock lock(mutex_);
  changed_.clear();
}

void OccupancyMap::setUpdateTracking(bool enable) {
  std::unique_lock lock(mutex_);
  track_updates_ = enable;
}

bool OccupancyMap::updateTracking() const {
  std::shared_lock lock(mutex_);
  return track_updates_;
}

std::vector<OcTreeKey> OccupancyMap::updatedKeys(bool reset) {
  std::unique_lock lock(mutex_);
  std::vector<OcTreeKey> out(updated_.begin(), updated_.end());
  if (reset) updated_.clear();
  return out;
}

void OccupancyMap::beginNativeTracking() {
  if (!track_changes_) return;
  withTree([](auto& tree) {
    tree.resetChangeDetection();
    tree.enableChangeDetection(true);
  });
}

// The records OctoMap made on the tree during one operation, added to changed_ by the same rule
// (a created key is added unless recorded; a flip is recorded or drops a recorded flip).
void OccupancyMap::endNativeTracking() {
  if (!track_changes_) return;
  withTree([&](auto& tree) {
    for (auto it = tree.changedKeysBegin(); it != tree.changedKeysEnd(); ++it) {
      if (it->second)
        changed_.emplace(it->first, true);
      else
        recordFlip(changed_, it->first);
    }
    tree.resetChangeDetection();
    tree.enableChangeDetection(false);
  });
}

void OccupancyMap::markChanged(const OcTreeKey& key) {
  if (track_changes_) changed_.emplace(key, false);
}

}  // namespace octofuse
