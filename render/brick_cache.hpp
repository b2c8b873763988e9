#pragma once
// LRU brick cache policy (GL-free): which decoded brick lives in which atlas slot. A brick is
// one block of one field of one archive time node at one level, so a brick reused by the next
// frame, or by the next time step through a shared TSP-tree node, is a cache hit. Every slot has
// the same size (the atlas's slot of B³ samples), so the byte budget is a slot count.
//
// Frames: begin_frame() starts a frame; every brick the frame touches (acquire) is pinned until
// the next begin_frame(), so filling the frame's misses never evicts a brick the same frame
// needs. Misses take a free slot, else the least recently used unpinned brick's slot.
//
// Usage per frame:
//   cache.begin_frame();
//   for each needed brick k: auto a = cache.acquire(k);   // a->slot, a->hit
//     if (!a) the frame needs more bricks than the cache holds (too_large);
//     if (!a->hit) decode into a->slot (on failure: cache.erase(k)).
#include <cstdint>
#include <list>
#include <optional>
#include <unordered_map>
#include <vector>

#include "core/status.hpp"

namespace tvz::render {

struct BrickKey {
  uint32_t node = 0;   // archive time node
  uint32_t field = 0;  // archive field index
  int64_t block = 0;   // block index, x fastest over the block grid
  uint32_t level = 0;  // 1, 2, ..., B
  bool operator==(const BrickKey&) const = default;
};

struct BrickKeyHash {
  size_t operator()(const BrickKey& k) const noexcept;
};

struct BrickCacheCounters {
  int64_t hits = 0;       // acquire found the brick
  int64_t misses = 0;     // acquire assigned a slot (the caller decodes)
  int64_t evictions = 0;  // misses that took a slot from another brick
};

struct BrickAcquire {
  uint32_t slot = 0;
  bool hit = false;
};

class BrickCache {
 public:
  // A cache of `slot_count` slots (≥ 0; 0 holds nothing: every acquire fails).
  explicit BrickCache(uint32_t slot_count = 0);
  // Slots that fit in `budget_bytes` when one slot takes `slot_bytes` (> 0; 0 gives 0 slots),
  // capped at `max_slots`.
  static uint32_t slots_for_budget(uint64_t budget_bytes, uint64_t slot_bytes, uint32_t max_slots);

  // Starts a new frame: unpins every brick.
  void begin_frame();
  // The slot of `key`, pinned for this frame and made most recently used. A miss assigns a free
  // slot or evicts the least recently used unpinned brick. Error too_large when every slot is
  // pinned by this frame (the frame needs more bricks than the cache holds); nothing changes then.
  Result<BrickAcquire> acquire(const BrickKey& key);
  // Slot of `key` if resident (does not touch recency, pins or counters).
  std::optional<uint32_t> find(const BrickKey& key) const;
  // Drops `key` (e.g. its decode failed); its slot becomes free. No-op when absent.
  void erase(const BrickKey& key);
  // Drops everything (slots stay; counters stay).
  void clear();

  uint32_t slot_count() const { return slot_count_; }
  size_t resident() const { return map_.size(); }
  size_t pinned() const { return pinned_; }
  bool is_pinned(const BrickKey& key) const;
  const BrickCacheCounters& counters() const { return counters_; }
  void reset_counters() { counters_ = {}; }
  // Resident keys from most to least recently used (tests, diagnostics).
  std::vector<BrickKey> lru_order() const;

 private:
  struct Entry {
    BrickKey key;
    uint32_t slot = 0;
    uint64_t frame = 0;  // last frame that acquired it: pinned while == frame_
  };
  using List = std::list<Entry>;
  uint32_t slot_count_ = 0;
  uint64_t frame_ = 1;
  size_t pinned_ = 0;
  List lru_;  // front: most recently used
  std::unordered_map<BrickKey, List::iterator, BrickKeyHash> map_;
  std::vector<uint32_t> free_;  // free slots, taken from the back
  BrickCacheCounters counters_;
};

// One BrickCache per level, for an atlas whose slots are sized by level (gpu::VolumeRenderer:
// a level-λ brick takes a λ³ slot, so GPU memory is the sum of the bricks at their levels). A
// key goes to the pool of its level (pool l holds level 2^l); slots are numbered within a pool.
// Frames, pins and LRU order are per pool, with begin_frame() starting a frame in all of them.
class LevelBrickCache {
 public:
  LevelBrickCache() = default;
  // capacity[l]: slots of the pool for level 2^l (at most kMaxPools pools).
  explicit LevelBrickCache(const std::vector<uint32_t>& capacity);
  static constexpr int kMaxPools = 8;

  void begin_frame();
  // BrickCache::acquire in the key's pool. too_large when the pool is full of this frame's
  // bricks or the key's level has no pool (not a power of two, or beyond the pools).
  Result<BrickAcquire> acquire(const BrickKey& key);
  std::optional<uint32_t> find(const BrickKey& key) const;
  void erase(const BrickKey& key);
  void clear();  // every pool (slots and counters stay)

  int pools() const { return static_cast<int>(pools_.size()); }
  uint32_t slot_count() const;            // all pools
  uint32_t slot_count(int pool) const;    // 0 for a pool that does not exist
  size_t resident() const;
  size_t resident(int pool) const;        // 0 for a pool that does not exist
  // Resident keys of a pool from most to least recently used (empty for no pool).
  std::vector<BrickKey> lru_order(int pool) const;
  size_t pinned() const;
  size_t pinned(int pool) const;
  BrickCacheCounters counters() const;    // summed over the pools
  void reset_counters();

 private:
  int pool_of(uint32_t level) const;      // -1: no pool
  std::vector<BrickCache> pools_;
};

}  // namespace tvz::render
