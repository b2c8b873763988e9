// Transfer functions placed with a field's statistics: field_statistics from block statistics
// against the exact moments; presets that know their field (thresholds in σ, misfit warnings)
// and leave at most 10 % of the voxels visible on the built-in flows (one step) and on every
// step of isoturb (../shared/data, skipped when absent), measured through the `tvz convert` and
// `tvz render` path (features, percentile quantization over the series, 16³ block statistics,
// thresholds from the statistics of every step); tvz TF JSON shape errors; ParaView maps
// rescaled to a field's range with their opacity points; exact JSON round trips and ParaView export.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <unistd.h>
#include <vector>

#include "formats/dataset.hpp"
#include "preprocess/blocks.hpp"
#include "preprocess/preprocess.hpp"
#include "render/field_stats.hpp"
#include "render/transfer_function.hpp"
#include "synth/synth.hpp"

using namespace tvz;
using namespace tvz::render;
namespace fs = std::filesystem;

namespace {

std::string tmp(const std::string& name) {
  return (fs::temp_directory_path() / ("tvz_test_tf_" + std::to_string(::getpid()) + "_" + name)).string();
}

// A quantized field as `tvz convert` stores it by default: its full [min, max], 16 bits (or,
// with `percentiles`, over its 0.5–99.5 percentiles, clamped, as `--range F=p0.5:p99.5` does).
struct Quantized {
  std::array<int64_t, 3> dims{};
  preprocess::Quantizer q;
  std::vector<uint16_t> codes;
  std::vector<float> decoded;  // dequantized codes: what the renderer samples
};
Quantized quantize(const std::array<int64_t, 3>& dims, const std::vector<float>& values, bool percentiles = false) {
  Quantized out;
  out.dims = dims;
  std::vector<float> sorted = values;
  std::sort(sorted.begin(), sorted.end());
  const auto at = [&](double p) { return static_cast<double>(sorted[static_cast<size_t>(p * static_cast<double>(sorted.size() - 1))]); };
  auto q = percentiles ? preprocess::Quantizer::make(at(0.005), at(0.995), 16) : preprocess::Quantizer::make(sorted.front(), sorted.back(), 16);
  EXPECT_TRUE(q.ok()) << q.error().message;
  if (!q.ok()) return out;
  out.q = *q;
  for (float v : values) {
    out.codes.push_back(q->quantize(v));
    out.decoded.push_back(static_cast<float>(q->dequantize(out.codes.back())));
  }
  return out;
}

// Block statistics of a quantized volume (blocks of B, x fastest) and the field's statistics.
std::vector<archive::BlockStats> blocks_of(const Quantized& v, int B) {
  const auto grid = preprocess::block_grid(v.dims, B);
  std::vector<archive::BlockStats> out;
  std::vector<uint16_t> block(static_cast<size_t>(B) * B * B);
  for (int64_t bz = 0; bz < grid[2]; ++bz)
    for (int64_t by = 0; by < grid[1]; ++by)
      for (int64_t bx = 0; bx < grid[0]; ++bx) {
        const auto extent = preprocess::extract_block(v.codes.data(), v.dims, B, bx, by, bz, block.data());
        out.push_back(preprocess::block_stats(block.data(), B, extent));
      }
  return out;
}
FieldStatistics stats_of(const Quantized& v, int B = 16) {
  const auto blocks = blocks_of(v, B);
  return field_statistics({blocks.data()}, v.dims, B, v.q.lo, v.q.hi, 16);
}

struct Exact {
  double mean = 0, stddev = 0;
};
Exact exact(const std::vector<float>& v) {
  double s = 0, s2 = 0;
  for (float x : v) s += x;
  const double m = s / static_cast<double>(v.size());
  for (float x : v) s2 += (x - m) * (x - m);
  return {m, std::sqrt(s2 / static_cast<double>(v.size()))};
}

// Visible fraction of a field under its default preset (after) and under the range-placed
// preset `tvz render` used before (before: vortex for lambda2 and for --tf q=vortex,
// disturbance for udist, grey otherwise), per step of a series quantized with one mapping over
// the series and placed with the statistics of every step's blocks, as `tvz render` does.
struct Measured {
  std::string field;
  std::vector<double> before, after;  // per step
  double core_opacity = 0;   // mean opacity of the series' 1 % strongest voxels (the cores must show)
  std::string warning;
};
Measured measure(const std::string& feature, const std::array<int64_t, 3>& dims, const std::vector<std::vector<float>>& steps) {
  Measured m;
  m.field = feature;
  std::vector<float> all;
  for (const auto& v : steps) all.insert(all.end(), v.begin(), v.end());
  const Quantized series = quantize(dims, all);  // the series' full range, convert's default
  std::vector<Quantized> q;
  std::vector<std::vector<archive::BlockStats>> blocks;
  std::vector<const archive::BlockStats*> nodes;
  for (const auto& v : steps) {
    Quantized one;
    one.dims = dims;
    one.q = series.q;
    for (float x : v) {
      one.codes.push_back(series.q.quantize(x));
      one.decoded.push_back(static_cast<float>(series.q.dequantize(one.codes.back())));
    }
    blocks.push_back(blocks_of(one, 16));
    q.push_back(std::move(one));
  }
  for (const auto& b : blocks) nodes.push_back(b.data());
  const FieldStatistics stats = field_statistics(nodes, dims, 16, series.q.lo, series.q.hi, 16);
  const FieldKind kind = field_kind(feature, feature);
  const char* old_name = kind == FieldKind::lambda2 || kind == FieldKind::q ? "vortex" : kind == FieldKind::udist ? "disturbance" : "grey";
  auto before = preset(old_name, series.q.lo, series.q.hi);
  auto placed = place_preset(default_preset(kind), kind, stats, feature);
  EXPECT_TRUE(before.ok() && placed.ok()) << feature;
  if (!before.ok() || !placed.ok()) return m;
  m.warning = placed->warning;
  for (const auto& one : q) {
    m.before.push_back(visible_fraction(*before, one.decoded.data(), one.decoded.size()));
    m.after.push_back(visible_fraction(placed->tf, one.decoded.data(), one.decoded.size()));
  }
  // The strongest 1 %: lowest λ2, highest Q, |ω|, speed, largest |u′|.
  std::vector<float> key = series.decoded;
  for (auto& x : key) x = kind == FieldKind::lambda2 ? -x : kind == FieldKind::udist ? std::abs(x) : x;
  std::vector<size_t> idx(key.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  const size_t top = std::max<size_t>(1, idx.size() / 100);
  std::partial_sort(idx.begin(), idx.begin() + static_cast<std::ptrdiff_t>(top), idx.end(), [&](size_t a, size_t b) { return key[a] > key[b]; });
  double sum = 0;
  for (size_t i = 0; i < top; ++i) sum += placed->tf(series.decoded[idx[i]])[3];
  m.core_opacity = sum / static_cast<double>(top);
  return m;
}

void expect_fits(const std::vector<Measured>& ms, const std::string& what) {
  for (const auto& m : ms) {
    if (m.after.empty()) continue;
    auto range = [](const std::vector<double>& v) {
      const auto [lo, hi] = std::minmax_element(v.begin(), v.end());
      char buf[64];
      std::snprintf(buf, sizeof buf, *lo == *hi ? "%5.1f %%" : "%.1f-%.1f %%", 100 * *lo, 100 * *hi);
      return std::string(buf);
    };
    std::printf("  %-14s %-10s visible before %-12s after %-12s strongest 1 %% opacity %.2f\n", what.c_str(), m.field.c_str(),
                range(m.before).c_str(), range(m.after).c_str(), m.core_opacity);
    const double most = *std::max_element(m.after.begin(), m.after.end());
    EXPECT_LE(most, 0.10) << what << " " << m.field << ": the default preset leaves more than 10 % of the voxels visible";
    EXPECT_GT(most, 0.001) << what << " " << m.field << ": nothing visible";
    EXPECT_GE(m.core_opacity, 0.5) << what << " " << m.field << ": the strongest features are not clearly visible";
    EXPECT_TRUE(m.warning.empty()) << m.warning;
  }
}

// Features of velocity steps on `grid`, resampled to the uniform grid convert would use.
std::vector<Measured> measure_features(const formats::Grid& grid, const std::vector<formats::FieldData>& velocity,
                                       const std::vector<std::string>& names) {
  std::vector<Measured> out;
  auto uni = preprocess::uniform_target(grid);
  EXPECT_TRUE(uni.ok());
  if (!uni.ok()) return out;
  for (const auto& name : names) {
    auto spec = preprocess::parse_feature(name);
    EXPECT_TRUE(spec.ok());
    std::vector<std::vector<float>> steps;
    for (const auto& vel : velocity) {
      auto feature = preprocess::compute_feature(grid, vel, *spec);
      EXPECT_TRUE(feature.ok()) << name << ": " << feature.error().message;
      if (!feature.ok()) return out;
      if (grid.rectilinear) {
        auto r = preprocess::resample_trilinear(grid, *feature, *uni);
        EXPECT_TRUE(r.ok());
        if (!r.ok()) return out;
        feature = std::move(r);
      }
      steps.push_back(std::move(feature->values));
    }
    out.push_back(measure(name, uni->dims, steps));
  }
  return out;
}

}  // namespace

TEST(FieldStatistics, MeanAndDeviationFromBlockStatisticsMatchTheVoxels) {
  // A skewed, heavy-tailed field (like λ2) on a grid that is not a multiple of the block size,
  // with a smooth large-scale trend so blocks differ in their means.
  const std::array<int64_t, 3> dims{37, 29, 21};
  std::mt19937 rng(7);
  std::exponential_distribution<float> tail(3.0f);
  std::normal_distribution<float> noise(0.0f, 0.1f);
  std::vector<float> values;
  for (int64_t k = 0; k < dims[2]; ++k)
    for (int64_t j = 0; j < dims[1]; ++j)
      for (int64_t i = 0; i < dims[0]; ++i) values.push_back(0.3f * std::sin(0.2f * static_cast<float>(i)) + noise(rng) - tail(rng));
  const Quantized v = quantize(dims, values, /*percentiles=*/true);
  const Exact e = exact(v.decoded);
  for (int B : {8, 16}) {
    const FieldStatistics s = stats_of(v, B);
    EXPECT_EQ(s.voxels, dims[0] * dims[1] * dims[2]) << "edge blocks count only their real voxels";
    const double code = (v.q.hi - v.q.lo) / 65535.0;
    EXPECT_NEAR(s.mean, e.mean, 1.0 * code) << B;  // block means are rounded to a code
    EXPECT_NEAR(s.stddev, e.stddev, 0.08 * e.stddev) << B;  // the simplified histograms flatten the tails
    EXPECT_DOUBLE_EQ(s.min, v.q.lo);
    EXPECT_DOUBLE_EQ(s.max, v.q.hi);
  }
  // Several nodes: the statistics of all their voxels together.
  const auto blocks = blocks_of(v, 16);
  const FieldStatistics twice = field_statistics({blocks.data(), blocks.data()}, dims, 16, v.q.lo, v.q.hi, 16);
  EXPECT_EQ(twice.voxels, 2 * dims[0] * dims[1] * dims[2]);
  EXPECT_NEAR(twice.stddev, stats_of(v).stddev, 1e-9);
}

// The robust deviation (presets are placed with it) follows the bulk of a field whose full
// range is set by a few extreme voxels, as λ2's is under convert's default full-range mapping:
// it matches the exact deviation of the values winsorized at their 0.5 and 99.5 percentiles,
// while the plain deviation is several times larger.
TEST(FieldStatistics, RobustDeviationFollowsTheBulkNotAHeavyTail) {
  const std::array<int64_t, 3> dims{40, 36, 28};
  std::mt19937 rng(11);
  std::normal_distribution<float> bulk(0.0f, 0.5f);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  // Three small cores (radius 2 voxels, 0.25 % of the voxels) of extreme values in a noisy bulk:
  // like vortex cores, the extremes sit in a few blocks, the other blocks have narrow ranges.
  const std::array<std::array<int64_t, 3>, 3> cores{{{5, 6, 7}, {30, 20, 10}, {18, 30, 22}}};
  std::vector<float> values;
  for (int64_t k = 0; k < dims[2]; ++k)
    for (int64_t j = 0; j < dims[1]; ++j)
      for (int64_t i = 0; i < dims[0]; ++i) {
        bool core = false;
        for (const auto& c : cores) core |= (i - c[0]) * (i - c[0]) + (j - c[1]) * (j - c[1]) + (k - c[2]) * (k - c[2]) <= 4;
        values.push_back(core ? -60.0f - 40.0f * u(rng) : bulk(rng) + 0.2f * std::sin(0.1f * static_cast<float>(i)));
      }
  const Quantized v = quantize(dims, values);  // full range: about -100 ... 2
  std::vector<float> sorted = v.decoded;
  std::sort(sorted.begin(), sorted.end());
  const auto at = [&](double p) { return sorted[static_cast<size_t>(p * static_cast<double>(sorted.size() - 1))]; };
  const float p_low = at(0.005), p_high = at(0.995);
  std::vector<float> winsorized = v.decoded;
  for (auto& x : winsorized) x = std::clamp(x, p_low, p_high);
  const Exact robust = exact(winsorized), plain = exact(v.decoded);
  // In the blocks that hold a core, 8 histogram segments over a range of ~100 smear the bulk:
  // measured 13 % (B = 8) and 42 % (B = 16) above the exact winsorized deviation here, and the
  // percentiles 0.3-0.9 too far out; still 5 times below the plain deviation, which is what
  // keeps a heavy tail from setting the presets' thresholds.
  for (int B : {8, 16}) {
    const FieldStatistics s = stats_of(v, B);
    EXPECT_GE(s.robust_stddev, 0.9 * robust.stddev) << B;
    EXPECT_LE(s.robust_stddev, (B == 8 ? 1.2 : 1.5) * robust.stddev) << B;
    EXPECT_GT(s.stddev, 5 * s.robust_stddev) << B << ": the tail dominates the plain deviation";
    EXPECT_NEAR(s.p_low, p_low, (B == 8 ? 0.4 : 1.0)) << B;
    EXPECT_NEAR(s.p_high, p_high, (B == 8 ? 0.25 : 0.6)) << B;
    EXPECT_LT(s.p_low, 0.0);
    EXPECT_GT(s.p_high, 0.0);
  }
  std::printf("  robust deviation %.4f (exact winsorized %.4f), plain %.4f (exact %.4f), p0.5 %.3f p99.5 %.3f\n",
              stats_of(v).robust_stddev, robust.stddev, stats_of(v).stddev, plain.stddev, stats_of(v).p_low, stats_of(v).p_high);
}

// The display histogram (the viewer's TF editor draws it) follows the voxels' distribution:
// bins of the exact histogram of the decoded values, compared as cumulative fractions (the block
// histograms smear each block's mass over its range, so single bins may move by a few).
TEST(FieldStatistics, HistogramFollowsTheVoxelDistribution) {
  const std::array<int64_t, 3> dims{40, 32, 24};
  std::mt19937 rng(5);
  std::normal_distribution<float> a(-1.0f, 0.3f), b(2.0f, 0.5f);
  std::vector<float> values;
  for (int64_t n = 0; n < dims[0] * dims[1] * dims[2]; ++n) values.push_back(n % 4 == 0 ? b(rng) : a(rng));
  // Blocks of a spatially mixed field: every block holds both modes, the hardest case here.
  const Quantized v = quantize(dims, values);
  const FieldStatistics s = stats_of(v, 8);
  ASSERT_EQ(s.histogram.size(), static_cast<size_t>(kHistogramBins));
  double sum = 0;
  for (double h : s.histogram) sum += h;
  EXPECT_NEAR(sum, 1.0, 1e-9);
  std::vector<double> exact_h(kHistogramBins, 0.0);
  for (float x : v.decoded)
    exact_h[static_cast<size_t>(std::clamp(static_cast<int>((x - s.min) / (s.max - s.min) * kHistogramBins), 0, kHistogramBins - 1))] +=
        1.0 / static_cast<double>(v.decoded.size());
  double ca = 0, cb = 0, worst = 0;
  for (int i = 0; i < kHistogramBins; ++i) {
    ca += s.histogram[static_cast<size_t>(i)];
    cb += exact_h[static_cast<size_t>(i)];
    worst = std::max(worst, std::abs(ca - cb));
  }
  EXPECT_LT(worst, 0.1) << "cumulative fractions differ by " << worst;
  // Two modes: the bin at -1 holds far more than the trough between the modes at 0.8.
  auto bin = [&](double x) { return s.histogram[static_cast<size_t>((x - s.min) / (s.max - s.min) * kHistogramBins)]; };
  EXPECT_GT(bin(-1.0), 5 * bin(0.8));
  EXPECT_TRUE(field_statistics({}, dims, 8, 0, 1, 16).histogram.empty());
}

TEST(FieldStatistics, ConstantEmptyAndHostileStatistics) {
  const std::array<int64_t, 3> dims{16, 16, 16};
  Quantized v = quantize(dims, std::vector<float>(4096, 2.5f));
  const auto blocks = blocks_of(v, 16);
  const FieldStatistics c = field_statistics({blocks.data()}, dims, 16, 0.0, 10.0, 16);
  EXPECT_EQ(c.stddev, 0.0);
  EXPECT_EQ(c.voxels, 4096);
  EXPECT_EQ(field_statistics({}, dims, 16, 0, 1, 16).voxels, 0);
  EXPECT_EQ(field_statistics({nullptr}, dims, 16, 0, 1, 16).voxels, 0);
  EXPECT_EQ(field_statistics({blocks.data()}, {0, 16, 16}, 16, 0, 1, 16).voxels, 0);
  EXPECT_EQ(field_statistics({blocks.data()}, dims, 16, 0, 1, 17).voxels, 0);
  EXPECT_EQ(field_statistics({blocks.data()}, dims, 16, NAN, 1, 16).voxels, 0);
  // Garbage statistics: finite results within the mapping, no reads outside the blocks given.
  std::mt19937 rng(3);
  std::vector<archive::BlockStats> junk(64);
  for (auto& s : junk) {
    auto* bytes = reinterpret_cast<uint8_t*>(&s);
    for (size_t i = 0; i < sizeof s; ++i) bytes[i] = static_cast<uint8_t>(rng());
  }
  const FieldStatistics j = field_statistics({junk.data()}, {64, 64, 64}, 16, -1.0, 1.0, 16);
  EXPECT_TRUE(std::isfinite(j.mean) && std::isfinite(j.stddev));
  EXPECT_GE(j.min, -1.0);
  EXPECT_LE(j.max, 1.0);
  EXPECT_LE(j.stddev, 1.0);
}

TEST(Presets, KnowTheirFieldAndPlaceThresholdsInStandardDeviations) {
  FieldStatistics s;
  s.voxels = 1000;
  s.min = -40;
  s.max = 10;
  s.mean = 0.5;
  s.stddev = 9;  // the plain deviation, dominated by the tail; presets use the robust one
  s.robust_stddev = 4;
  auto l2 = place_preset("vortex", FieldKind::lambda2, s, "lambda2");
  ASSERT_TRUE(l2.ok());
  EXPECT_TRUE(l2->warning.empty());
  EXPECT_EQ(l2->tf(-kVortexLambda2Sigmas * 4 + 1e-9)[3], 0.0f) << "weaker than -k sigma is clear";
  EXPECT_GT(l2->tf(-kVortexLambda2Sigmas * 4 - 0.5)[3], 0.0f);
  EXPECT_GT(l2->tf(-40)[3], 0.8f) << "the strongest cores are nearly opaque";
  EXPECT_GT(l2->tf(-40)[1], l2->tf(-40)[0]) << "and green";
  EXPECT_TRUE(l2->tf.transparent_on(-kVortexLambda2Sigmas * 4, 10));
  // Q: the cores are Q > 0, and Q < 0 (strain) is never shown.
  FieldStatistics q = s;
  q.min = -10;
  q.max = 40;
  auto qv = place_preset("vortex", FieldKind::q, q, "q");
  ASSERT_TRUE(qv.ok());
  EXPECT_TRUE(qv->warning.empty());
  EXPECT_TRUE(qv->tf.transparent_on(-10, kVortexQSigmas * 4));
  EXPECT_GT(qv->tf(40)[3], 0.8f);
  // Used on a field it is not made for: placed as for λ2, with a warning naming the field.
  auto wrong = place_preset("vortex", FieldKind::vorticity, s, "omega");
  ASSERT_TRUE(wrong.ok());
  EXPECT_NE(wrong->warning.find("\"omega\""), std::string::npos) << wrong->warning;
  EXPECT_NE(wrong->warning.find("vorticity"), std::string::npos) << wrong->warning;
  for (auto [name, kind] : {std::pair{"disturbance", FieldKind::lambda2}, {"vorticity", FieldKind::speed}, {"speed", FieldKind::other}}) {
    auto p = place_preset(name, kind, s, "f");
    ASSERT_TRUE(p.ok()) << name;
    EXPECT_FALSE(p->warning.empty()) << name;
  }
  for (auto [name, kind] : {std::pair{"disturbance", FieldKind::udist}, {"vorticity", FieldKind::vorticity}, {"speed", FieldKind::speed},
                            {"grey", FieldKind::lambda2}, {"transparent", FieldKind::q}}) {
    auto p = place_preset(name, kind, s, "f");
    ASSERT_TRUE(p.ok()) << name;
    EXPECT_TRUE(p->warning.empty()) << name << ": " << p->warning;
  }
  auto d = place_preset("disturbance", FieldKind::udist, s, "udist");
  EXPECT_TRUE(d->tf.transparent_on(-kDisturbanceSigmas * 4, kDisturbanceSigmas * 4));
  EXPECT_GT(d->tf(-20)[2], d->tf(-20)[0]) << "u' < 0 blue";
  EXPECT_GT(d->tf(20)[0], d->tf(20)[2]) << "u' > 0 red";
  auto w = place_preset("vorticity", FieldKind::vorticity, s, "vorticity");
  EXPECT_TRUE(w->tf.transparent_on(-40, s.mean + kVorticitySigmas * 4));
  EXPECT_GT(w->tf(10)[3], 0.0f);
  // No spread, no features; bad names and statistics are errors.
  FieldStatistics flat = s;
  flat.stddev = 0;
  flat.robust_stddev = 0;
  EXPECT_TRUE(place_preset("vortex", FieldKind::lambda2, flat, "l")->tf.transparent_on(-40, 10));
  EXPECT_EQ(place_preset("rainbow", FieldKind::lambda2, s, "l").code(), ErrorCode::bad_argument);
  FieldStatistics bad = s;
  bad.stddev = NAN;
  EXPECT_EQ(place_preset("vortex", FieldKind::lambda2, bad, "l").code(), ErrorCode::bad_argument);
  bad = s;
  bad.robust_stddev = INFINITY;
  EXPECT_EQ(place_preset("vortex", FieldKind::lambda2, bad, "l").code(), ErrorCode::bad_argument);
  EXPECT_EQ(field_kind("lambda2", "x"), FieldKind::lambda2);
  EXPECT_EQ(field_kind("passthrough", "q"), FieldKind::q);
  EXPECT_EQ(field_kind("", "udist_x"), FieldKind::udist);
  EXPECT_EQ(field_kind("", "pressure"), FieldKind::other);
  EXPECT_STREQ(default_preset(FieldKind::q), "vortex");
  EXPECT_TRUE(is_preset_name("speed"));
  EXPECT_FALSE(is_preset_name("rainbow"));
}

TEST(Presets, LeaveAtMostTenPercentVisibleOnTheBuiltInFlows) {
  for (synth::Flow flow : {synth::Flow::boundary_layer, synth::Flow::taylor_green, synth::Flow::burgers, synth::Flow::lamb_oseen}) {
    synth::Options o;
    o.flow = flow;
    if (flow == synth::Flow::boundary_layer) o.dims = {128, 48, 32};
    o = synth::with_defaults(o);
    auto info = synth::describe(o);
    ASSERT_TRUE(info.ok()) << info.error().message;
    const int step = std::max(0, o.steps / 2);
    auto vel = synth::velocity_step(o, *info, step);
    ASSERT_TRUE(vel.ok()) << vel.error().message;
    std::vector<std::string> names = {"lambda2", "q", "vorticity"};
    if (flow == synth::Flow::boundary_layer) names.push_back("udist");
    expect_fits(measure_features(info->grid, {*vel}, names), synth::flow_name(flow));
  }
}

TEST(Presets, LeaveAtMostTenPercentVisibleOnIsoturb) {
  const fs::path pvd = fs::path(TVZ_SHARED_DATA_DIR) / "isoturb" / "isoturb.pvd";
  if (!fs::exists(pvd)) GTEST_SKIP() << pvd.string() << " is absent: isoturb check skipped";
  auto ds = formats::open_dataset(pvd.string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  size_t velocity = 0;
  while (velocity < (*ds)->info().fields.size() && (*ds)->info().fields[velocity].components != 3) ++velocity;
  ASSERT_LT(velocity, (*ds)->info().fields.size()) << "isoturb has no vector field";
  // Every step: the thresholds come from the whole series, as `tvz render` places them, so the
  // visible fraction follows the flow's energy, which falls by half over the stored window.
  std::vector<formats::FieldData> steps;
  for (size_t step = 0; step < (*ds)->step_count(); ++step) {
    auto vel = (*ds)->read(step, velocity);
    ASSERT_TRUE(vel.ok()) << vel.error().message;
    steps.push_back(std::move(*vel));
  }
  expect_fits(measure_features((*ds)->info().grid, steps, {"lambda2", "q", "vorticity", "speed"}), "isoturb");
}

TEST(TransferFunctionFile, WrongShapesNameTheFileTheKeyAndTheShape) {
  const auto path = tmp("shape.json");
  struct Case {
    const char* text;
    const char* key;
  };
  for (const Case& c : {Case{R"([1, 2])", "[0]"}, Case{R"({"points": {"value": 0}})", "\"points\""}, Case{R"({"points": []})", "\"points\""},
                        Case{R"({"points": [1]})", "\"points[0]\""}, Case{R"({"points": [{"rgba": [0,0,0,0]}]})", "\"points[0].value\""},
                        Case{R"({"points": [{"value": 0, "rgba": [0,0,0]}]})", "\"points[0].rgba\""},
                        Case{R"({"points": [{"value": 0, "rgba": [0,0,0,"a"]}]})", "\"points[0].rgba[3]\""},
                        Case{R"({"points": [{"value": 0, "rgba": [0,0,0,0], "colour": 1}]})", "\"colour\""},
                        Case{R"({"points": [{"value": 0, "rgba": [0,0,0,0]}], "name": "x"})", "\"name\""},
                        Case{R"([{"RGBPoints": {"x": 1}}])", "\"RGBPoints\""}, Case{R"([{"RGBPoints": [0, 1, 1, "r"]}])", "\"RGBPoints[3]\""},
                        Case{R"([{"RGBPoints": [0, 1, 1, 1], "Points": [0, 1]}])", "\"Points\""}, Case{R"([{"Name": "x"}])", "RGBPoints"},
                        Case{R"([])", "empty"}, Case{R"("text")", "expected"}}) {
    std::ofstream(path) << c.text;
    auto r = read_transfer_function_file(path);
    ASSERT_FALSE(r.ok()) << c.text;
    const std::string& m = r.error().message;
    EXPECT_NE(m.find(path), std::string::npos) << m;
    EXPECT_NE(m.find(c.key), std::string::npos) << c.text << " -> " << m;
    EXPECT_EQ(m.find("json.exception"), std::string::npos) << "no library message: " << m;
  }
  // The README example reads as documented.
  std::ofstream(path) << R"({"points": [{"value": -2.0, "rgba": [0.05, 0.55, 0.1, 0.9]},
                                        {"value": -0.5, "rgba": [0.2, 0.9, 0.2, 0.0]},
                                        {"value": 10.0, "rgba": [0.2, 0.9, 0.2, 0.0]}]})";
  auto ok = read_transfer_function_file(path);
  ASSERT_TRUE(ok.ok()) << ok.error().message;
  EXPECT_EQ(ok->format, TfFileFormat::tvz);
  EXPECT_EQ(ok->lo, -2.0);
  EXPECT_EQ(ok->hi, 10.0);
  EXPECT_NEAR(ok->tf(-1.25)[3], 0.45, 1e-6);
}

TEST(TransferFunctionFile, ParaViewMapsRescaleToTheFieldRangeWithTheirOpacity) {
  // "Cool to Warm" as ParaView exports it, over 0..1, with an opacity ramp that hides the middle.
  const auto path = tmp("cool_to_warm.json");
  std::ofstream(path) << R"([{"ColorSpace": "Diverging", "Name": "Cool to Warm", "NanColor": [1, 1, 0],
      "RGBPoints": [0, 0.23, 0.299, 0.754, 0.5, 0.865, 0.865, 0.865, 1, 0.706, 0.016, 0.15],
      "Points": [0, 1, 0.5, 0, 0.4, 0, 0.5, 0, 0.6, 0, 0.5, 0, 1, 1, 0.5, 0]}])";
  auto f = read_transfer_function_file(path);
  ASSERT_TRUE(f.ok()) << f.error().message;
  EXPECT_EQ(f->format, TfFileFormat::paraview);
  EXPECT_EQ(f->name, "Cool to Warm");
  EXPECT_EQ(f->lo, 0.0);
  EXPECT_EQ(f->hi, 1.0);
  // On u′ over [-0.2, 0.2] the file's own values paint everything below 0 one opaque blue.
  EXPECT_EQ(f->tf(-0.2), f->tf(-0.01));
  EXPECT_GT(f->tf(-0.1)[3], 0.99f);
  auto r = rescale(f->tf, f->lo, f->hi, -0.2, 0.2);
  ASSERT_TRUE(r.ok());
  EXPECT_NEAR((*r)(-0.2)[3], 1.0, 1e-6);
  EXPECT_NEAR((*r)(0.0)[3], 0.0, 1e-6) << "the middle of the range is transparent, as the opacity points say";
  EXPECT_NEAR((*r)(0.2)[3], 1.0, 1e-6);
  EXPECT_GT((*r)(-0.2)[2], (*r)(-0.2)[0]) << "blue end";
  EXPECT_GT((*r)(0.2)[0], (*r)(0.2)[2]) << "red end";
  EXPECT_NEAR((*r)(0.0)[0], std::pow((0.865 + 0.055) / 1.055, 2.4), 1e-4) << "sRGB decoded to linear";
  // Without opacity points: ParaView's default ramp over the map, not an opaque box.
  std::ofstream(path) << R"({"Name": "ramp", "RGBPoints": [0, 0, 0, 1, 1, 1, 0, 0]})";
  auto ramp = read_transfer_function_file(path);
  ASSERT_TRUE(ramp.ok()) << ramp.error().message;
  EXPECT_NEAR(ramp->tf(0)[3], 0.0, 1e-6);
  EXPECT_NEAR(ramp->tf(0.25)[3], 0.25, 1e-6);
  EXPECT_NEAR(ramp->tf(1)[3], 1.0, 1e-6);
  // Degenerate and reversed ranges.
  auto point = rescale(f->tf, 0.5, 0.5, 3, 4);
  ASSERT_TRUE(point.ok());
  for (const auto& p : point->points()) EXPECT_EQ(p.value, 3.0);
  auto reversed = rescale(f->tf, 1, 0, 0, 1);
  ASSERT_TRUE(reversed.ok());
  EXPECT_EQ((*reversed)(0.0), f->tf(1.0));
  EXPECT_EQ(rescale(f->tf, 0, 1, 1, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(rescale(f->tf, 0, NAN, 0, 1).code(), ErrorCode::bad_argument);
}

TEST(TransferFunctionFile, JsonRoundTripIsExactAndParaViewExportReadsBack) {
  // Values and colours no decimal writes exactly (state files keep TFs bit for bit).
  auto tf = TransferFunction::make({{-1.0 / 3.0, {0.05f, 0.1f / 3.0f, 1.0f, 0.0f}},
                                    {std::nextafter(0.1, 1.0), {0.7f, 0.3f, 0.2f, 0.9f}},
                                    {7.25, {1.0f / 7.0f, 0.0f, 0.5f, 1.0f}}});
  ASSERT_TRUE(tf.ok());
  const nlohmann::json j = nlohmann::json::parse(transfer_function_json(*tf).dump());
  auto back = parse_transfer_function_json(j, "state.json: key \"fields[0].tf\"");
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->tf.points().size(), tf->points().size());
  for (size_t i = 0; i < tf->points().size(); ++i) {
    EXPECT_EQ(back->tf.points()[i].value, tf->points()[i].value) << i;
    EXPECT_EQ(back->tf.points()[i].rgba, tf->points()[i].rgba) << i;
  }
  EXPECT_EQ(j.dump().find("0.05000000"), std::string::npos) << "colours are written as their shortest float: " << j.dump();
  auto bad = parse_transfer_function_json(nlohmann::json::parse(R"({"points": [{"value": 0, "rgba": [0, 0, 2, 0]}]})"), "s.json: key \"tf\"");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.error().message.rfind("s.json: key \"tf\"", 0), 0u) << bad.error().message;
  // ParaView export: the same map read back (sRGB there and back: within float rounding).
  const auto path = tmp("export_paraview.json");
  ASSERT_TRUE(save_paraview_colormap(path, *tf, "mine").ok());
  auto pv = read_transfer_function_file(path);
  ASSERT_TRUE(pv.ok()) << pv.error().message;
  EXPECT_EQ(pv->format, TfFileFormat::paraview);
  EXPECT_EQ(pv->name, "mine");
  ASSERT_EQ(pv->tf.points().size(), tf->points().size());
  for (size_t i = 0; i < tf->points().size(); ++i) {
    EXPECT_EQ(pv->tf.points()[i].value, tf->points()[i].value);
    for (size_t c = 0; c < 4; ++c) EXPECT_NEAR(pv->tf.points()[i].rgba[c], tf->points()[i].rgba[c], 1e-6) << i << " " << c;
  }
}

TEST(TransferFunction, VisibleFractionCountsVoxelsWithOpacity) {
  auto tf = TransferFunction::make({{0, {0, 0, 0, 0}}, {1, {0, 0, 0, 0}}, {2, {1, 1, 1, 1}}});
  ASSERT_TRUE(tf.ok());
  const std::vector<float> v = {0.5f, 1.0f, 1.5f, 3.0f, NAN};
  EXPECT_DOUBLE_EQ(visible_fraction(*tf, v.data(), v.size()), 0.4);
  EXPECT_EQ(visible_fraction(*tf, v.data(), 0), 0.0);
}
