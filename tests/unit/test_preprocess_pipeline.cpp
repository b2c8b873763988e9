// Streaming percentiles (exact when small, deterministic, bounded, accurate when large) and the
// per-step driver: one step at a time, one mapping for every step, errors stop the run.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {
namespace {

double numpy_percentile(std::vector<float> v, double p) {
  std::sort(v.begin(), v.end());
  const double pos = p / 100 * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  if (i + 1 >= v.size()) return v.back();
  return v[i] + (pos - i) * (double(v[i + 1]) - v[i]);
}

TEST(Percentiles, ExactWhileBelowCapacityAndNonFiniteValuesSkipped) {
  std::mt19937_64 rng(2);
  std::normal_distribution<float> n01;
  std::vector<float> v(5000);
  for (float& x : v) x = n01(rng);
  PercentileEstimator est(8192);
  est.add(v.data(), 2000);
  const float junk[3] = {NAN, INFINITY, -INFINITY};
  est.add(junk, 3);
  est.add(v.data() + 2000, 3000);
  EXPECT_TRUE(est.exact());
  EXPECT_EQ(est.count(), 5000u);
  EXPECT_EQ(est.non_finite(), 3u);
  for (double p : {0.0, 0.5, 1.0, 25.0, 50.0, 99.5, 100.0}) EXPECT_DOUBLE_EQ(est.percentile(p), numpy_percentile(v, p)) << p;
  EXPECT_EQ(est.min(), *std::min_element(v.begin(), v.end()));
  EXPECT_EQ(est.max(), *std::max_element(v.begin(), v.end()));
  EXPECT_TRUE(std::isnan(PercentileEstimator(4).percentile(50)));
}

TEST(Percentiles, LargeStreamsUseBoundedMemoryAreDeterministicAndAccurate) {
  // 20 M values through a 65536-sample reservoir: rank error ≈ 1/sqrt(65536) = 0.4 %.
  const size_t n = 20'000'000, chunk = 1'000'000;
  std::vector<float> buf(chunk);
  PercentileEstimator a(65536), b(65536);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> u(0, 1);
  for (size_t done = 0; done < n; done += chunk) {
    for (float& x : buf) x = u(rng);
    a.add(buf.data(), chunk);
    b.add(buf.data(), chunk);
  }
  EXPECT_FALSE(a.exact());
  EXPECT_EQ(a.count(), n);
  for (double p : {0.5, 5.0, 50.0, 95.0, 99.5}) {
    EXPECT_EQ(a.percentile(p), b.percentile(p));          // same input, same answer
    EXPECT_NEAR(a.percentile(p), p / 100, 0.006) << p;    // uniform on [0, 1]: percentile p is p/100
  }
  EXPECT_GE(a.min(), 0.0);
  EXPECT_LT(a.min(), 1e-5);  // exact extremes, not sampled ones
}

// A synthetic series held in memory: velocity (3) + pressure (1) on a 6×5×4 rectilinear grid.
struct Series {
  Grid grid;
  size_t steps = 5;
  int reads = 0;
  int max_step_seen = -1;
  bool out_of_order = false;
  std::optional<size_t> nan_at_step;

  Series() {
    grid.rectilinear = true;
    grid.coords[0] = {0, 0.5, 1.5, 2, 3, 3.2};
    grid.coords[1] = {0, 1, 1.5, 2.5, 4};
    grid.coords[2] = {0, 0.3, 0.6, 1};
    for (int a = 0; a < 3; ++a) grid.dims[a] = static_cast<int64_t>(grid.coords[a].size());
  }
  SeriesInput input() {
    SeriesInput in;
    in.grid = grid;
    in.fields = {{"pressure", 1}, {"velocity", 3}};
    in.steps = steps;
    in.where = "mem";
    in.read = [this](size_t step, size_t field) -> Result<FieldData> {
      ++reads;
      if (static_cast<int>(step) < max_step_seen) out_of_order = true;
      max_step_seen = std::max(max_step_seen, static_cast<int>(step));
      FieldData d;
      d.components = field == 0 ? 1 : 3;
      for (int64_t k = 0; k < grid.dims[2]; ++k)
        for (int64_t j = 0; j < grid.dims[1]; ++j)
          for (int64_t i = 0; i < grid.dims[0]; ++i) {
            const double x = grid.position(0, i), y = grid.position(1, j), z = grid.position(2, k);
            if (field == 0) {
              d.values.push_back(static_cast<float>(step * 10 + x));
            } else {
              const double w = 1.0 + static_cast<double>(step);  // solid-body rotation, rate w
              d.values.insert(d.values.end(), {float(-w * y), float(w * x), float(z)});
            }
          }
      if (nan_at_step == step) d.values[7] = NAN;
      return d;
    };
    return in;
  }
};

PipelineOptions options(const char* features) {
  PipelineOptions o;
  o.features = parse_feature_list(features).value();
  o.grid_dims = {7, 6, 3};
  return o;
}

TEST(Pipeline, RangesComeFromTheWholeSeriesAndExplicitRangesWin) {
  Series s;
  PipelineOptions o = options("q,pressure,vorticity");
  o.bits = 12;
  o.ranges.push_back(parse_range_spec("vorticity=-1:1").value());
  auto q = estimate_ranges(s.input(), o);
  ASSERT_TRUE(q.ok()) << q.error().message;
  ASSERT_EQ(q->size(), 3u);
  // Q of rotation at rate w plus w = z is w² − ½: w = 1..5 over the series, so 0.5 .. 24.5.
  EXPECT_NEAR((*q)[0].lo, 0.5, 1e-4);
  EXPECT_NEAR((*q)[0].hi, 24.5, 1e-3);
  EXPECT_NEAR((*q)[1].lo, 0, 1e-6);
  EXPECT_NEAR((*q)[1].hi, 43.2, 1e-4);
  EXPECT_EQ((*q)[2].lo, -1);
  EXPECT_EQ((*q)[2].bits, 12);
  o.range_step_stride = 2;  // steps 0, 2, 4
  auto q2 = estimate_ranges(s.input(), o);
  ASSERT_TRUE(q2.ok());
  EXPECT_NEAR((*q2)[1].hi, 43.2, 1e-4);
}

TEST(Pipeline, DefaultRangeIsTheFullMinMaxSoNoVoxelIsClippedAndPercentilesComeOnlyWhenAsked) {
  Series s;
  // pressure = 10·step + x over x in {0 .. 3.2}, steps 0..4: every value is exact in float.
  PipelineOptions o = options("pressure,lambda2,speed");
  o.resample = false;
  o.ranges.push_back(parse_range_spec("lambda2=p30:p70").value());
  o.ranges.push_back(parse_range_spec("speed=0:2").value());
  auto r = estimate_field_ranges(s.input(), o);
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->size(), 3u);
  EXPECT_EQ((*r)[0].kind, FieldRange::Kind::full);
  EXPECT_EQ((*r)[0].quantizer.lo, 0);
  EXPECT_EQ((*r)[0].quantizer.hi, static_cast<double>(static_cast<float>(43.2)));
  EXPECT_EQ((*r)[0].min, (*r)[0].quantizer.lo);
  EXPECT_EQ((*r)[0].max, (*r)[0].quantizer.hi);
  // λ2 of rotation at rate w is −w²: the percentiles lie strictly inside [min, max] = [−25, −1].
  std::vector<float> all;
  Status st = run_series(s.input(), o, {}, [&](const StepFeature& f) -> Status {
    if (f.feature == 1) all.insert(all.end(), f.values->values.begin(), f.values->values.end());
    return {};
  });
  ASSERT_TRUE(st.ok());
  EXPECT_EQ((*r)[1].kind, FieldRange::Kind::percentiles);
  EXPECT_EQ((*r)[1].spec, "p30:p70");
  EXPECT_DOUBLE_EQ((*r)[1].quantizer.lo, numpy_percentile(all, 30));
  EXPECT_DOUBLE_EQ((*r)[1].quantizer.hi, numpy_percentile(all, 70));
  EXPECT_EQ((*r)[1].min, *std::min_element(all.begin(), all.end()));
  EXPECT_GT((*r)[1].quantizer.lo, (*r)[1].min);
  EXPECT_EQ((*r)[2].kind, FieldRange::Kind::values);
  EXPECT_EQ((*r)[2].spec, "0:2");
  EXPECT_TRUE(std::isnan((*r)[2].min));  // not read: the range was given
  EXPECT_STREQ(range_kind_name((*r)[1].kind), "percentiles");

  // Only ranges of two values: the pass reads nothing.
  PipelineOptions given = options("pressure");
  given.ranges.push_back(parse_range_spec("pressure=-1:1").value());
  s.reads = 0;
  ASSERT_TRUE(estimate_field_ranges(s.input(), given).ok());
  EXPECT_EQ(s.reads, 0);
  // A mixed spec whose ends cross on this data is refused, naming the field and the input.
  PipelineOptions crossed = options("pressure");
  crossed.ranges.push_back(parse_range_spec("pressure=p90:5").value());
  auto bad = estimate_field_ranges(s.input(), crossed);
  ASSERT_EQ(bad.code(), ErrorCode::bad_argument);
  EXPECT_NE(bad.error().message.find("pressure=p90:5"), std::string::npos) << bad.error().message;
  EXPECT_NE(bad.error().message.find("mem"), std::string::npos) << bad.error().message;
}

TEST(Pipeline, RunsStepByStepWithOneMappingAndQuantizedCodes) {
  Series s;
  PipelineOptions o = options("lambda2,pressure,speed");
  auto q = estimate_ranges(s.input(), o);
  ASSERT_TRUE(q.ok());
  s.reads = 0;
  s.max_step_seen = -1;
  std::vector<std::pair<size_t, size_t>> calls;
  Status st = run_series(s.input(), o, *q, [&](const StepFeature& f) -> Status {
    calls.emplace_back(f.step, f.feature);
    EXPECT_EQ(f.grid->dims, (std::array<int64_t, 3>{7, 6, 3}));
    EXPECT_EQ(f.values->values.size(), 126u);
    EXPECT_EQ(f.codes->size(), 126u);
    EXPECT_EQ(f.quantizer, &(*q)[f.feature]);
    if (f.spec->kind == FeatureKind::lambda2) {
      const double w = 1.0 + static_cast<double>(f.step);
      EXPECT_NEAR(f.values->values[50], -w * w, 1e-4);
    }
    for (size_t i = 0; i < 126; ++i)
      EXPECT_LE(std::fabs(f.quantizer->dequantize((*f.codes)[i]) -
                          std::clamp<double>(f.values->values[i], f.quantizer->lo, f.quantizer->hi)),
                f.quantizer->max_error() * (1 + 1e-9));
    return {};
  });
  ASSERT_TRUE(st.ok()) << st.message();
  EXPECT_FALSE(s.out_of_order);
  EXPECT_EQ(s.reads, 10);  // each input field once per step, though two features share velocity
  ASSERT_EQ(calls.size(), 15u);
  EXPECT_EQ(calls[0].first, 0u);
  EXPECT_EQ(calls.back().first, 4u);
}

TEST(Pipeline, NaNInAStepIsRejectedOrReplacedAndSinkErrorsStopTheRun) {
  Series s;
  s.nan_at_step = 3;
  PipelineOptions o = options("vorticity");
  o.resample = false;
  Status st = run_series(s.input(), o, {}, [](const StepFeature&) { return Status{}; });
  ASSERT_EQ(st.code(), ErrorCode::not_finite);
  EXPECT_NE(st.message().find("step 3"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("velocity"), std::string::npos);
  EXPECT_NE(st.message().find("(2,0,0)"), std::string::npos) << st.message();
  o.nan = parse_nan_policy("0").value();
  EXPECT_TRUE(run_series(s.input(), o, {}, [](const StepFeature&) { return Status{}; }).ok());
  int n = 0;
  st = run_series(s.input(), o, {}, [&](const StepFeature&) {
    return ++n == 2 ? Status(ErrorCode::io, "disk full") : Status{};
  });
  EXPECT_EQ(st.code(), ErrorCode::io);
  EXPECT_EQ(n, 2);
}

TEST(Pipeline, PlanRejectsUnknownFieldsVectorPassThroughAndStrayRanges) {
  Series s;
  EXPECT_EQ(plan(s.input(), options("temperature")).code(), ErrorCode::bad_argument);
  EXPECT_EQ(plan(s.input(), options("velocity")).code(), ErrorCode::bad_argument);
  PipelineOptions o = options("q");
  o.ranges.push_back(parse_range_spec("lambda2=-1:0").value());
  EXPECT_EQ(plan(s.input(), o).code(), ErrorCode::bad_argument);
  SeriesInput scalar_only = s.input();
  scalar_only.fields = {{"pressure", 1}};
  EXPECT_EQ(plan(scalar_only, options("lambda2")).code(), ErrorCode::bad_argument);
  auto g = plan(s.input(), options("q"));
  ASSERT_TRUE(g.ok());
  EXPECT_FALSE(g->rectilinear);
  EXPECT_DOUBLE_EQ(g->upper(0), 3.2);
}

}  // namespace
}  // namespace tvz::preprocess
