// integer_tolerance: the rule that turns a physical error bound into the codec's integer
// tolerance, so codec error + 16-bit quantization error stays within the bound.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "codec/block_codec.hpp"

namespace {

using tvz::ErrorCode;
namespace codec = tvz::codec;

TEST(CodecTolerance, LargestIntegerWhoseBoundWithQuantizationFitsTheError) {
  const double lo = -3.0, hi = 5.0;
  const double delta = (hi - lo) / 65535.0;
  for (double e : {0.5 * delta, 0.51 * delta, 1.5 * delta, 7.49 * delta, 7.5 * delta, 1e-3, 1e-2, 0.37}) {
    auto q = codec::integer_tolerance(e, lo, hi);
    ASSERT_TRUE(q.ok()) << e;
    EXPECT_LE((*q + 0.5) * delta, e * (1 + 1e-12)) << e;  // the guarantee
    EXPECT_GT((*q + 1.5) * delta, e) << e;                // and nothing left on the table
    EXPECT_LE(codec::tolerance_error(*q, lo, hi), e * (1 + 1e-12));
  }
  EXPECT_EQ(codec::integer_tolerance(7.5 * delta, lo, hi).value(), 7u);
  EXPECT_EQ(codec::integer_tolerance(0.5 * delta, lo, hi).value(), 0u);
}

TEST(CodecTolerance, ExactBoundaryDoesNotRoundUp) {
  // error = (q + ½)·Δ exactly, with Δ = 1: q must come back, not q + 1.
  for (uint32_t q : {0u, 1u, 10u, 1000u}) {
    auto r = codec::integer_tolerance(q + 0.5, 0.0, 65535.0);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(*r, q);
  }
}

TEST(CodecTolerance, ErrorBelowHalfAStepIsRejected) {
  EXPECT_EQ(codec::integer_tolerance(0.49, 0.0, 65535.0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::integer_tolerance(0.0, 0.0, 1.0).code(), ErrorCode::bad_argument);
}

TEST(CodecTolerance, ConstantFieldGetsTheLargestTolerance) {
  EXPECT_EQ(codec::integer_tolerance(0.0, 2.0, 2.0).value(), codec::kMaxTolerance);
  EXPECT_EQ(codec::tolerance_error(5, 2.0, 2.0), 0.0);
}

TEST(CodecTolerance, HugeErrorIsCappedAtTheMaximum) {
  EXPECT_EQ(codec::integer_tolerance(1e30, 0.0, 1.0).value(), codec::kMaxTolerance);
}

TEST(CodecTolerance, NonFiniteOrInvertedArgumentsAreRejected) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(codec::integer_tolerance(nan, 0, 1).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::integer_tolerance(1, nan, 1).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::integer_tolerance(1, 0, inf).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::integer_tolerance(-1, 0, 1).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::integer_tolerance(1, 1, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(codec::integer_tolerance(1, 0, 1, 0).code(), ErrorCode::bad_argument);
  // Widths 17 .. 24 are the wide sample grids (codec/README.md, "Sample width"); 25 is refused.
  EXPECT_EQ(codec::integer_tolerance(1, 0, 1, 25).code(), ErrorCode::bad_argument);
  EXPECT_TRUE(codec::integer_tolerance(1, 0, 1, 17).ok());
  // A range too wide for doubles.
  EXPECT_EQ(codec::integer_tolerance(1, -1.7e308, 1.7e308).code(), ErrorCode::bad_argument);
}

TEST(CodecTolerance, FewerBitsMeanCoarserSteps) {
  // 8-bit: Δ = 1/255 over [0, 1]; error 2.5/255 → q = 2.
  EXPECT_EQ(codec::integer_tolerance(2.5 / 255.0, 0.0, 1.0, 8).value(), 2u);
}

}  // namespace
