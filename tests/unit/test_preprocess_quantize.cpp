// Stability catalogue: quantization of constant fields (max == min), NaN/Inf in the input and
// ranges near FLT_MAX; the round-trip error bound (half a step) at 12 and 16 bits; --range.
#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <random>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {
namespace {

Grid box(int64_t x, int64_t y, int64_t z) {
  Grid g;
  g.dims = {x, y, z};
  return g;
}

TEST(Quantize, RoundTripErrorIsAtMostHalfAStepAt12And16Bits) {
  std::mt19937_64 rng(1);
  for (int bits : {12, 16}) {
    auto q = Quantizer::make(-0.5, 0.25, bits);
    ASSERT_TRUE(q.ok());
    EXPECT_DOUBLE_EQ(q->step(), 0.75 / ((1 << bits) - 1));
    std::uniform_real_distribution<float> u(-0.5f, 0.25f);
    double worst = 0;
    for (int i = 0; i < 200000; ++i) {
      const float x = u(rng);
      const uint16_t c = q->quantize(x);
      ASSERT_LE(c, q->max_code());
      worst = std::max(worst, std::fabs(q->dequantize(c) - x));
    }
    EXPECT_LE(worst, q->max_error() * (1 + 1e-9));
    EXPECT_GT(worst, q->max_error() * 0.99);  // the bound is attained, i.e. not loose
    EXPECT_EQ(q->quantize(-0.5f), 0);
    EXPECT_EQ(q->quantize(0.25f), q->max_code());
    EXPECT_EQ(q->dequantize(0), -0.5);
    EXPECT_EQ(q->dequantize(q->max_code()), 0.25);
  }
}

TEST(Quantize, OutOfRangeValuesClampAndCodesAreMonotone) {
  auto q = Quantizer::make(0, 10, 12);
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(q->quantize(-1e30f), 0);
  EXPECT_EQ(q->quantize(1e30f), 4095);
  EXPECT_EQ(q->quantize(-INFINITY), 0);
  EXPECT_EQ(q->quantize(INFINITY), 4095);
  EXPECT_EQ(q->quantize(NAN), 0);
  uint16_t prev = 0;
  for (float x = -1; x < 11; x += 0.001f) {
    const uint16_t c = q->quantize(x);
    ASSERT_GE(c, prev);
    prev = c;
  }
}

TEST(Quantize, ConstantFieldWithLoEqualHiMapsToZeroAndBackToLo) {
  auto q = Quantizer::make(3.25, 3.25, 16);
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(q->step(), 0.0);
  EXPECT_EQ(q->max_error(), 0.0);
  EXPECT_EQ(q->quantize(3.25f), 0);
  EXPECT_EQ(q->quantize(100.f), 0);
  EXPECT_EQ(q->dequantize(0), 3.25);
  EXPECT_EQ(q->dequantize(65535), 3.25);
  FieldData f{1, std::vector<float>(60, 3.25f)};
  auto codes = quantize_volume(box(5, 4, 3), f, *q, "p", 0);
  ASSERT_TRUE(codes.ok());
  for (uint16_t c : *codes) EXPECT_EQ(c, 0);
}

TEST(Quantize, RangesNearFltMaxDoNotOverflow) {
  auto q = Quantizer::make(-FLT_MAX, FLT_MAX, 16);
  ASSERT_TRUE(q.ok());
  EXPECT_TRUE(std::isfinite(q->step()));
  EXPECT_EQ(q->quantize(-FLT_MAX), 0);
  EXPECT_EQ(q->quantize(FLT_MAX), 65535);
  EXPECT_EQ(q->quantize(0.0f), 32768);  // 0 lies half a step above the middle code 32767.5
  for (float x : {-FLT_MAX, -1e38f, -1.0f, 0.0f, 2e37f, FLT_MAX}) {
    const double back = q->dequantize(q->quantize(x));
    EXPECT_TRUE(std::isfinite(back));
    EXPECT_TRUE(std::isfinite(static_cast<float>(back)));
    EXPECT_LE(std::fabs(back - x), q->max_error() * (1 + 1e-12)) << x;
  }
  auto tiny = Quantizer::make(FLT_MAX * 0.999999, FLT_MAX, 12);
  ASSERT_TRUE(tiny.ok());
  EXPECT_EQ(tiny->quantize(FLT_MAX), 4095);
  EXPECT_LE(std::fabs(tiny->dequantize(tiny->quantize(FLT_MAX * 0.9999995f)) - FLT_MAX * 0.9999995f),
            tiny->max_error() * (1 + 1e-9));
}

TEST(Quantize, InvalidMappingsAreRejected) {
  EXPECT_EQ(Quantizer::make(1, 0, 16).code(), ErrorCode::bad_argument);
  EXPECT_EQ(Quantizer::make(0, 1, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(Quantizer::make(0, 1, 17).code(), ErrorCode::bad_argument);
  EXPECT_EQ(Quantizer::make(NAN, 1, 16).code(), ErrorCode::not_finite);
  EXPECT_EQ(Quantizer::make(0, INFINITY, 16).code(), ErrorCode::not_finite);
  EXPECT_EQ(Quantizer::make(0, 1e39, 16).code(), ErrorCode::out_of_range);
}

TEST(Quantize, VolumeWithNaNOrInfIsRejectedNamingTheVoxel) {
  auto q = Quantizer::make(0, 1, 16);
  ASSERT_TRUE(q.ok());
  for (float bad : {NAN, INFINITY, -INFINITY}) {
    FieldData f{1, std::vector<float>(60, 0.5f)};
    f.values[(2 * 4 + 3) * 5 + 1] = bad;  // voxel (1,3,2)
    auto c = quantize_volume(box(5, 4, 3), f, *q, "lambda2", 4);
    ASSERT_EQ(c.code(), ErrorCode::not_finite);
    EXPECT_NE(c.error().message.find("(1,3,2)"), std::string::npos) << c.error().message;
    EXPECT_NE(c.error().message.find("step 4"), std::string::npos);
    EXPECT_NE(c.error().message.find("lambda2"), std::string::npos);
  }
  EXPECT_EQ(quantize_volume(box(5, 4, 3), FieldData{1, std::vector<float>(59)}, *q, "x", 0).code(),
            ErrorCode::bad_argument);
}

TEST(RangeSpec, ParsesNameLoHiAndRejectsMalformedText) {
  auto r = parse_range_spec("lambda2=-0.5:0");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->field, "lambda2");
  EXPECT_EQ(r->lo, -0.5);
  EXPECT_EQ(r->hi, 0);
  auto e = parse_range_spec("q=1e-3:+2.5e1");
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->hi, 25);
  EXPECT_TRUE(parse_range_spec("p=3:3").ok());
  for (const char* bad : {"", "=0:1", "q", "q=", "q=1", "q=1:", "q=:1", "q=2:1", "q=nan:1", "q=0:inf", "q=0:1x"})
    EXPECT_EQ(parse_range_spec(bad).code(), ErrorCode::bad_argument) << bad;
  EXPECT_TRUE(r->values_only());
  EXPECT_EQ(r->text(), "-0.5:0");
}

TEST(RangeSpec, PercentileEndsAreMarkedWithPAndKeptInCanonicalText) {
  auto r = parse_range_spec("lambda2=p0.5:p99.5");
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_TRUE(r->lo_percentile && r->hi_percentile);
  EXPECT_FALSE(r->values_only());
  EXPECT_EQ(r->lo, 0.5);
  EXPECT_EQ(r->hi, 99.5);
  EXPECT_EQ(r->text(), "p0.5:p99.5");
  auto mixed = parse_range_spec("q=P1:0.25");
  ASSERT_TRUE(mixed.ok());
  EXPECT_TRUE(mixed->lo_percentile);
  EXPECT_FALSE(mixed->hi_percentile);
  EXPECT_EQ(mixed->text(), "p1:0.25");
  // A mixed spec may have lo > hi as numbers (p99 of a negative field can be below 0.5).
  EXPECT_TRUE(parse_range_spec("q=p99:0.5").ok());
  for (const char* bad : {"q=p:1", "q=p-1:p50", "q=p0:p101", "q=p60:p40", "q=pp1:p2", "q=p1:px"})
    EXPECT_EQ(parse_range_spec(bad).code(), ErrorCode::bad_argument) << bad;
  auto e = parse_range_spec("q=p0:p101");
  EXPECT_NE(e.error().message.find("0..100"), std::string::npos) << e.error().message;
}

}  // namespace
}  // namespace tvz::preprocess
