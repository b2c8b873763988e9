#include "render/brick_cache.hpp"

#include <algorithm>
#include <string>

namespace tvz::render {

size_t BrickKeyHash::operator()(const BrickKey& k) const noexcept {
  // splitmix64 finaliser over the packed key: cheap, and well mixed for sequential blocks.
  uint64_t h = static_cast<uint64_t>(k.block) * 0x9E3779B97F4A7C15ull;
  h ^= (static_cast<uint64_t>(k.node) << 32) ^ (static_cast<uint64_t>(k.field) << 8) ^ k.level;
  h ^= h >> 30;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 27;
  h *= 0x94D049BB133111EBull;
  h ^= h >> 31;
  return static_cast<size_t>(h);
}

BrickCache::BrickCache(uint32_t slot_count) : slot_count_(slot_count) {
  free_.reserve(slot_count);
  // Taken from the back: slot 0 first, so a fresh cache fills the atlas in order.
  for (uint32_t s = slot_count; s > 0; --s) free_.push_back(s - 1);
}

uint32_t BrickCache::slots_for_budget(uint64_t budget_bytes, uint64_t slot_bytes, uint32_t max_slots) {
  if (slot_bytes == 0) return 0;
  return static_cast<uint32_t>(std::min<uint64_t>(budget_bytes / slot_bytes, max_slots));
}

void BrickCache::begin_frame() {
  ++frame_;
  pinned_ = 0;
}

Result<BrickAcquire> BrickCache::acquire(const BrickKey& key) {
  if (auto it = map_.find(key); it != map_.end()) {
    Entry& e = *it->second;
    if (e.frame != frame_) {
      e.frame = frame_;
      ++pinned_;
    }
    lru_.splice(lru_.begin(), lru_, it->second);
    ++counters_.hits;
    return BrickAcquire{e.slot, true};
  }
  uint32_t slot = 0;
  if (!free_.empty()) {
    slot = free_.back();
    free_.pop_back();
  } else {
    // Bricks this frame acquired were all moved to the front, so the tail is unpinned unless
    // every resident brick is pinned.
    if (lru_.empty() || lru_.back().frame == frame_)
      return Error{ErrorCode::too_large, "brick cache: the frame needs more than the " + std::to_string(slot_count_) +
                                             " bricks the cache budget holds"};
    slot = lru_.back().slot;
    map_.erase(lru_.back().key);
    lru_.pop_back();
    ++counters_.evictions;
  }
  lru_.push_front(Entry{key, slot, frame_});
  map_.emplace(key, lru_.begin());
  ++pinned_;
  ++counters_.misses;
  return BrickAcquire{slot, false};
}

std::optional<uint32_t> BrickCache::find(const BrickKey& key) const {
  const auto it = map_.find(key);
  if (it == map_.end()) return std::nullopt;
  return it->second->slot;
}

bool BrickCache::is_pinned(const BrickKey& key) const {
  const auto it = map_.find(key);
  return it != map_.end() && it->second->frame == frame_;
}

void BrickCache::erase(const BrickKey& key) {
  const auto it = map_.find(key);
  if (it == map_.end()) return;
  if (it->second->frame == frame_) --pinned_;
  free_.push_back(it->second->slot);
  lru_.erase(it->second);
  map_.erase(it);
}

void BrickCache::clear() {
  map_.clear();
  lru_.clear();
  pinned_ = 0;
  free_.clear();
  for (uint32_t s = slot_count_; s > 0; --s) free_.push_back(s - 1);
}

std::vector<BrickKey> BrickCache::lru_order() const {
  std::vector<BrickKey> out;
  out.reserve(lru_.size());
  for (const Entry& e : lru_) out.push_back(e.key);
  return out;
}

LevelBrickCache::LevelBrickCache(const std::vector<uint32_t>& capacity) {
  const size_t n = std::min<size_t>(capacity.size(), kMaxPools);
  for (size_t l = 0; l < n; ++l) pools_.emplace_back(capacity[l]);
}

int LevelBrickCache::pool_of(uint32_t level) const {
  if (level == 0 || (level & (level - 1)) != 0) return -1;
  int l = 0;
  while ((1u << l) < level) ++l;
  return l < static_cast<int>(pools_.size()) ? l : -1;
}

void LevelBrickCache::begin_frame() {
  for (auto& p : pools_) p.begin_frame();
}

Result<BrickAcquire> LevelBrickCache::acquire(const BrickKey& key) {
  const int l = pool_of(key.level);
  if (l < 0) return Error{ErrorCode::too_large, "brick cache: no slots for level " + std::to_string(key.level)};
  return pools_[static_cast<size_t>(l)].acquire(key);
}

std::optional<uint32_t> LevelBrickCache::find(const BrickKey& key) const {
  const int l = pool_of(key.level);
  if (l < 0) return std::nullopt;
  return pools_[static_cast<size_t>(l)].find(key);
}

void LevelBrickCache::erase(const BrickKey& key) {
  const int l = pool_of(key.level);
  if (l >= 0) pools_[static_cast<size_t>(l)].erase(key);
}

void LevelBrickCache::clear() {
  for (auto& p : pools_) p.clear();
}

uint32_t LevelBrickCache::slot_count() const {
  uint32_t n = 0;
  for (const auto& p : pools_) n += p.slot_count();
  return n;
}

uint32_t LevelBrickCache::slot_count(int pool) const {
  return pool >= 0 && pool < static_cast<int>(pools_.size()) ? pools_[static_cast<size_t>(pool)].slot_count() : 0;
}

size_t LevelBrickCache::resident() const {
  size_t n = 0;
  for (const auto& p : pools_) n += p.resident();
  return n;
}

size_t LevelBrickCache::resident(int pool) const {
  return pool >= 0 && pool < static_cast<int>(pools_.size()) ? pools_[static_cast<size_t>(pool)].resident() : 0;
}

std::vector<BrickKey> LevelBrickCache::lru_order(int pool) const {
  return pool >= 0 && pool < static_cast<int>(pools_.size()) ? pools_[static_cast<size_t>(pool)].lru_order() : std::vector<BrickKey>{};
}

size_t LevelBrickCache::pinned() const {
  size_t n = 0;
  for (const auto& p : pools_) n += p.pinned();
  return n;
}

size_t LevelBrickCache::pinned(int pool) const {
  return pool >= 0 && pool < static_cast<int>(pools_.size()) ? pools_[static_cast<size_t>(pool)].pinned() : 0;
}

BrickCacheCounters LevelBrickCache::counters() const {
  BrickCacheCounters c;
  for (const auto& p : pools_) {
    c.hits += p.counters().hits;
    c.misses += p.counters().misses;
    c.evictions += p.counters().evictions;
  }
  return c;
}

void LevelBrickCache::reset_counters() {
  for (auto& p : pools_) p.reset_counters();
}

}  // namespace tvz::render
