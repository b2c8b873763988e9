// LRU brick cache policy (render/brick_cache.hpp): eviction order, budget, pinning of the
// current frame's bricks, hit/miss/eviction counts.
#include <gtest/gtest.h>

#include <set>

#include "render/brick_cache.hpp"

namespace tvz::render {
namespace {

BrickKey key(int64_t block, uint32_t level = 4, uint32_t field = 0, uint32_t node = 0) { return {node, field, block, level}; }

TEST(BrickCache, BudgetGivesTheSlotCountAndFreshSlotsAreDistinct) {
  EXPECT_EQ(BrickCache::slots_for_budget(10 * 8192 + 5, 8192, 100), 10u);
  EXPECT_EQ(BrickCache::slots_for_budget(UINT64_MAX, 8192, 100), 100u) << "capped at max_slots";
  EXPECT_EQ(BrickCache::slots_for_budget(1000, 0, 100), 0u);
  BrickCache c(4);
  c.begin_frame();
  std::set<uint32_t> slots;
  for (int b = 0; b < 4; ++b) {
    auto a = c.acquire(key(b));
    ASSERT_TRUE(a.ok());
    EXPECT_FALSE(a->hit);
    EXPECT_LT(a->slot, 4u);
    slots.insert(a->slot);
  }
  EXPECT_EQ(slots.size(), 4u);
  EXPECT_EQ(c.resident(), 4u);
  EXPECT_EQ(c.counters().misses, 4);
  EXPECT_EQ(c.counters().evictions, 0);
}

TEST(BrickCache, KeysDifferingInNodeFieldOrLevelAreDifferentBricks) {
  BrickCache c(8);
  c.begin_frame();
  ASSERT_TRUE(c.acquire(key(3, 4, 0, 0)).ok());
  EXPECT_FALSE(c.acquire(key(3, 8, 0, 0))->hit);
  EXPECT_FALSE(c.acquire(key(3, 4, 1, 0))->hit);
  EXPECT_FALSE(c.acquire(key(3, 4, 0, 1))->hit);
  EXPECT_TRUE(c.acquire(key(3, 4, 0, 0))->hit);
  EXPECT_EQ(c.counters().hits, 1);
  EXPECT_EQ(c.counters().misses, 4);
}

TEST(BrickCache, EvictsTheLeastRecentlyUsedUnpinnedBrick) {
  BrickCache c(3);
  c.begin_frame();
  const uint32_t s0 = c.acquire(key(0))->slot;
  ASSERT_TRUE(c.acquire(key(1)).ok());
  ASSERT_TRUE(c.acquire(key(2)).ok());
  c.begin_frame();
  EXPECT_TRUE(c.acquire(key(1))->hit);  // 1 and 2 used again: 0 is the oldest
  EXPECT_TRUE(c.acquire(key(2))->hit);
  auto a = c.acquire(key(7));
  ASSERT_TRUE(a.ok());
  EXPECT_FALSE(a->hit);
  EXPECT_EQ(a->slot, s0) << "the new brick takes the evicted brick's slot";
  EXPECT_FALSE(c.find(key(0)).has_value());
  EXPECT_EQ(c.counters().evictions, 1);
  const auto order = c.lru_order();
  ASSERT_EQ(order.size(), 3u);
  EXPECT_EQ(order[0], key(7));
  EXPECT_EQ(order[1], key(2));
  EXPECT_EQ(order[2], key(1));
}

TEST(BrickCache, BricksOfTheCurrentFrameArePinnedAndAFullFrameFailsCleanly) {
  BrickCache c(2);
  c.begin_frame();
  ASSERT_TRUE(c.acquire(key(0)).ok());
  ASSERT_TRUE(c.acquire(key(1)).ok());
  EXPECT_TRUE(c.is_pinned(key(0)));
  EXPECT_EQ(c.pinned(), 2u);
  auto a = c.acquire(key(2));
  EXPECT_EQ(a.code(), ErrorCode::too_large) << "both slots hold bricks this frame needs";
  EXPECT_TRUE(c.find(key(0)).has_value());
  EXPECT_TRUE(c.find(key(1)).has_value());
  EXPECT_EQ(c.resident(), 2u);
  c.begin_frame();
  EXPECT_FALSE(c.is_pinned(key(0)));
  EXPECT_EQ(c.pinned(), 0u);
  EXPECT_TRUE(c.acquire(key(1))->hit);
  EXPECT_TRUE(c.acquire(key(2)).ok()) << "block 0 is unpinned now and is evicted";
  EXPECT_FALSE(c.find(key(0)).has_value());
  EXPECT_TRUE(c.find(key(1)).has_value());
}

TEST(BrickCache, EraseFreesTheSlotAndZeroSlotsHoldNothing) {
  BrickCache c(1);
  c.begin_frame();
  const uint32_t s = c.acquire(key(5))->slot;
  c.erase(key(5));
  EXPECT_EQ(c.resident(), 0u);
  EXPECT_EQ(c.pinned(), 0u);
  auto a = c.acquire(key(6));
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->slot, s);
  EXPECT_EQ(c.counters().evictions, 0) << "the erased slot was free";
  c.erase(key(99));  // absent: no-op
  c.clear();
  EXPECT_EQ(c.resident(), 0u);
  EXPECT_TRUE(c.acquire(key(1)).ok());
  BrickCache none(0);
  none.begin_frame();
  EXPECT_EQ(none.acquire(key(0)).code(), ErrorCode::too_large);
}

TEST(BrickCache, RepeatedFramesOfTheSameSetAreAllHits) {
  BrickCache c(16);
  for (int frame = 0; frame < 3; ++frame) {
    c.begin_frame();
    for (int b = 0; b < 10; ++b) ASSERT_TRUE(c.acquire(key(b)).ok());
  }
  EXPECT_EQ(c.counters().misses, 10);
  EXPECT_EQ(c.counters().hits, 20);
  EXPECT_EQ(c.counters().evictions, 0);
}


TEST(LevelBrickCache, EachLevelHasItsOwnPoolAndAFullPoolFailsOnlyItsLevel) {
  // Pools: level 1 holds 2 bricks, level 2 none, level 4 one.
  LevelBrickCache c({2, 0, 1});
  EXPECT_EQ(c.slot_count(), 3u);
  EXPECT_EQ(c.slot_count(2), 1u);
  c.begin_frame();
  auto a = c.acquire(key(0, 4));
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->slot, 0u) << "slots are numbered within the level's pool";
  EXPECT_EQ(c.acquire(key(1, 4)).code(), ErrorCode::too_large) << "the level-4 pool is full of this frame's bricks";
  EXPECT_EQ(c.acquire(key(1, 2)).code(), ErrorCode::too_large) << "level 2 has no slots";
  EXPECT_EQ(c.acquire(key(1, 3)).code(), ErrorCode::too_large) << "not a level";
  EXPECT_EQ(c.acquire(key(1, 64)).code(), ErrorCode::too_large) << "beyond the pools";
  auto m0 = c.acquire(key(5, 1)), m1 = c.acquire(key(6, 1));
  ASSERT_TRUE(m0.ok() && m1.ok());
  EXPECT_NE(m0->slot, m1->slot);
  EXPECT_EQ(c.pinned(), 3u);
  EXPECT_EQ(c.pinned(0), 2u);
  EXPECT_EQ(c.resident(), 3u);
  EXPECT_TRUE(c.find(key(0, 4)).has_value());
  EXPECT_FALSE(c.find(key(0, 1)).has_value()) << "the same block at another level is another brick";
  // The next frame evicts within the level's pool only.
  c.begin_frame();
  auto e = c.acquire(key(7, 4));
  ASSERT_TRUE(e.ok());
  EXPECT_FALSE(e->hit);
  EXPECT_FALSE(c.find(key(0, 4)).has_value());
  EXPECT_TRUE(c.find(key(5, 1)).has_value());
  EXPECT_EQ(c.counters().evictions, 1);
  EXPECT_EQ(c.counters().misses, 4);
  c.erase(key(5, 1));
  EXPECT_EQ(c.resident(), 2u);
  c.clear();
  EXPECT_EQ(c.resident(), 0u);
}

}  // namespace
}  // namespace tvz::render
