// Playback state of the viewer (viewer/playback.hpp): the clock is passed in.
#include <gtest/gtest.h>

#include <cmath>

#include "viewer/playback.hpp"

namespace {

using tvz::viewer::Playback;
using tvz::viewer::PlaybackOptions;

PlaybackOptions opts(double fps, bool loop) {
  PlaybackOptions o;
  o.fps = fps;
  o.loop = loop;
  return o;
}

TEST(ViewerPlayback, StartsPausedAtStepZeroAndDoesNotAdvance) {
  Playback p(5, opts(10, true));
  EXPECT_FALSE(p.playing());
  EXPECT_EQ(p.step(), 0u);
  EXPECT_FALSE(p.tick(100.0));
  EXPECT_EQ(p.step(), 0u);
  EXPECT_LT(p.seconds_until_due(100.0), 0) << "nothing is due while paused";
}

TEST(ViewerPlayback, AdvancesOneStepPerPeriodAtTheRate) {
  Playback p(5, opts(4, true));  // a step every 0.25 s
  p.play(10.0);
  EXPECT_FALSE(p.tick(10.2));
  EXPECT_NEAR(p.seconds_until_due(10.2), 0.05, 1e-12);
  EXPECT_TRUE(p.tick(10.25));
  EXPECT_EQ(p.step(), 1u);
  EXPECT_FALSE(p.tick(10.4));
  EXPECT_TRUE(p.tick(10.5));
  EXPECT_EQ(p.step(), 2u);
}

TEST(ViewerPlayback, ASlowFrameDelaysButNeverSkipsSteps) {
  Playback p(10, opts(4, true));  // a step every 0.25 s
  p.play(0.0);
  EXPECT_TRUE(p.tick(5.0));  // 20 periods late
  EXPECT_EQ(p.step(), 1u) << "at most one step per tick";
  EXPECT_FALSE(p.tick(5.125)) << "the next step's period starts now, no catch-up burst";
  EXPECT_TRUE(p.tick(5.25));
  EXPECT_EQ(p.step(), 2u);
}

TEST(ViewerPlayback, WrapsPastTheLastStepWithLoop) {
  Playback p(3, opts(1, true));
  p.play(0);
  EXPECT_TRUE(p.tick(1));
  EXPECT_TRUE(p.tick(2));
  EXPECT_EQ(p.step(), 2u);
  EXPECT_TRUE(p.tick(3));
  EXPECT_EQ(p.step(), 0u);
  EXPECT_TRUE(p.playing());
}

TEST(ViewerPlayback, StopsAtTheLastStepWithoutLoopAndPlayRestarts) {
  Playback p(3, opts(1, false));
  p.play(0);
  EXPECT_TRUE(p.tick(1));
  EXPECT_TRUE(p.tick(2));
  EXPECT_EQ(p.step(), 2u);
  EXPECT_FALSE(p.playing());
  EXPECT_FALSE(p.tick(10));
  EXPECT_EQ(p.step(), 2u);
  p.play(20);
  EXPECT_EQ(p.step(), 0u);
  EXPECT_TRUE(p.playing());
}

TEST(ViewerPlayback, PauseHoldsTheStep) {
  Playback p(4, opts(2, true));
  p.play(0);
  EXPECT_TRUE(p.tick(0.5));
  p.toggle(0.6);
  EXPECT_FALSE(p.playing());
  EXPECT_FALSE(p.tick(100));
  EXPECT_EQ(p.step(), 1u);
  p.toggle(100);
  EXPECT_FALSE(p.tick(100.4)) << "resuming starts a fresh period";
  EXPECT_TRUE(p.tick(100.5));
  EXPECT_EQ(p.step(), 2u);
}

TEST(ViewerPlayback, ArrowsWrapWithLoopAndClampWithout) {
  Playback looped(3, opts(10, true));
  EXPECT_TRUE(looped.previous(0));
  EXPECT_EQ(looped.step(), 2u);
  EXPECT_TRUE(looped.next(0));
  EXPECT_EQ(looped.step(), 0u);
  Playback clamped(3, opts(10, false));
  EXPECT_FALSE(clamped.previous(0));
  EXPECT_EQ(clamped.step(), 0u);
  EXPECT_TRUE(clamped.last(0));
  EXPECT_FALSE(clamped.next(0));
  EXPECT_EQ(clamped.step(), 2u);
  EXPECT_TRUE(clamped.first(0));
  EXPECT_EQ(clamped.step(), 0u);
  EXPECT_TRUE(clamped.seek(99, 0));
  EXPECT_EQ(clamped.step(), 2u);
}

TEST(ViewerPlayback, OneStepSeriesNeverMovesAndDoesNotPlay) {
  for (bool loop : {true, false}) {
    Playback p(1, opts(10, loop));
    p.play(0);
    EXPECT_FALSE(p.playing());
    EXPECT_FALSE(p.next(0));
    EXPECT_FALSE(p.previous(0));
    EXPECT_FALSE(p.last(0));
    EXPECT_FALSE(p.tick(5));
    EXPECT_EQ(p.step(), 0u);
  }
  Playback zero(0);
  EXPECT_EQ(zero.steps(), 1u);
}

TEST(ViewerPlayback, RateIsClampedAndNonFiniteRateFallsBackToTheDefault) {
  Playback p(3, opts(1e9, true));
  EXPECT_EQ(p.fps(), tvz::viewer::kMaxFps);
  p.set_fps(0);
  EXPECT_EQ(p.fps(), tvz::viewer::kMinFps);
  p.set_fps(std::nan(""));
  EXPECT_EQ(p.fps(), PlaybackOptions{}.fps);
}

}  // namespace
