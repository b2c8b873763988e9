// eval/: the metrics tvz eval reports (voxel errors, image ΔE, Pareto front), its SVG plots,
// records (JSON nulls, CSV quoting) and the peer compressors' wrappers (bound held, errors).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>

#include "eval/metrics.hpp"
#include "eval/peers.hpp"
#include "eval/plot.hpp"
#include "eval/record.hpp"
#include "render/color.hpp"

namespace tvz::eval {
namespace {

size_t count(const std::string& s, const std::string& what) {
  size_t n = 0;
  for (size_t p = s.find(what); p != std::string::npos; p = s.find(what, p + what.size())) ++n;
  return n;
}

TEST(EvalVoxelError, MaxRmsePsnrOverSeveralCalls) {
  VoxelError e;
  const float dec1[] = {1, 2, 3}, ref1[] = {1, 2, 5};  // errors 0 0 2
  const float dec2[] = {0}, ref2[] = {-1};             // error 1
  e.add(dec1, ref1, 3);
  e.add(dec2, ref2, 1);
  EXPECT_EQ(e.count(), 4u);
  EXPECT_DOUBLE_EQ(e.max_error(), 2.0);
  EXPECT_DOUBLE_EQ(e.rmse(), std::sqrt(5.0 / 4.0));
  EXPECT_DOUBLE_EQ(e.psnr(10.0), 20 * std::log10(10.0 / std::sqrt(5.0 / 4.0)));
}

TEST(EvalVoxelError, ExactIsInfinitePsnrAndNanReferenceIsInfiniteError) {
  VoxelError exact;
  const float v[] = {1, 2};
  exact.add(v, v, 2);
  EXPECT_EQ(exact.rmse(), 0.0);
  EXPECT_TRUE(std::isinf(exact.psnr(1.0)));
  VoxelError empty;
  EXPECT_EQ(empty.psnr(1.0), 0.0);
  VoxelError nan;
  const float ref[] = {std::numeric_limits<float>::quiet_NaN()};
  nan.add(v, ref, 1);
  EXPECT_TRUE(std::isinf(nan.max_error()));
}

formats::ImageRGBA flat(int w, int h, float r, float g, float b, float a) {
  formats::ImageRGBA img;
  img.width = w;
  img.height = h;
  for (int i = 0; i < w * h; ++i) img.pixels.insert(img.pixels.end(), {r, g, b, a});
  return img;
}

TEST(EvalImageDeltaE, BlackAgainstWhiteIsLightness100) {
  ImageDeltaE d;
  ASSERT_TRUE(d.add(flat(4, 3, 0, 0, 0, 1), flat(4, 3, 1, 1, 1, 1)));
  EXPECT_EQ(d.pixels(), 12u);
  EXPECT_NEAR(d.mean(), 100.0, 1e-3);
  EXPECT_NEAR(d.quantile(0.99), 100.0, 1e-3);
  EXPECT_FALSE(d.add(flat(4, 3, 0, 0, 0, 1), flat(3, 4, 0, 0, 0, 1)));  // sizes differ: nothing added
  EXPECT_EQ(d.pixels(), 12u);
}

TEST(EvalImageDeltaE, CompositesOverTheBackgroundAndPoolsFrames) {
  // Fully transparent over white is white: no difference to an opaque white image.
  ImageDeltaE white({1, 1, 1});
  ASSERT_TRUE(white.add(flat(2, 2, 0, 0, 0, 0), flat(2, 2, 1, 1, 1, 1)));
  EXPECT_NEAR(white.mean(), 0.0, 1e-9);
  // Two frames pooled: 4 equal pixels, 4 pixels black vs grey 0.5.
  ImageDeltaE pooled;
  ASSERT_TRUE(pooled.add(flat(2, 2, 0, 0, 0, 1), flat(2, 2, 0, 0, 0, 1)));
  ASSERT_TRUE(pooled.add(flat(2, 2, 0, 0, 0, 1), flat(2, 2, 0.5f, 0.5f, 0.5f, 1)));
  const double grey = render::delta_e76(render::linear_srgb_to_luv(0, 0, 0), render::linear_srgb_to_luv(0.5, 0.5, 0.5));
  EXPECT_NEAR(pooled.mean(), grey / 2, 1e-4);
  EXPECT_NEAR(pooled.quantile(0.99), grey, 1e-4);
  EXPECT_NEAR(pooled.quantile(0.0), 0.0, 1e-9);
}

TEST(EvalPareto, DominatedAndNonFinitePointsAreOff) {
  const std::vector<std::array<double, 2>> pts = {{1, 5}, {2, 3}, {3, 4}, {4, 1}, {2, 6}, {NAN, 0}, {0.5, INFINITY}, {1, 5}};
  const auto front = pareto_front(pts);
  // (3,4) is dominated by (2,3); (2,6) by (1,5); the duplicate (1,5) is not strictly better.
  ASSERT_EQ(front.size(), 3u);
  EXPECT_EQ(front[0], 0u);
  EXPECT_EQ(front[1], 1u);
  EXPECT_EQ(front[2], 3u);
  EXPECT_TRUE(pareto_front({}).empty());
}

TEST(EvalPlot, TicksAreNiceAndCoverTheRange) {
  const auto lin = plot_ticks(0, 1, false);
  ASSERT_FALSE(lin.empty());
  EXPECT_DOUBLE_EQ(lin.front(), 0.0);
  EXPECT_NEAR(lin.back(), 1.0, 1e-12);
  EXPECT_NEAR(lin[1] - lin[0], 0.2, 1e-12);
  const auto lg = plot_ticks(1e-4, 1, true);  // four decades: decades only
  EXPECT_EQ(lg, (std::vector<double>{1e-4, 1e-3, 1e-2, 1e-1, 1}));
  const auto fine = plot_ticks(1, 100, true);  // two decades: 1-2-5
  EXPECT_EQ(fine.size(), 7u);
  EXPECT_TRUE(plot_ticks(1, 1, false).empty());
  EXPECT_TRUE(plot_ticks(-1, 1, true).empty());
}

TEST(EvalPlot, TickLabelsAreShortAndExact) {
  EXPECT_EQ(tick_label(0), "0");
  EXPECT_EQ(tick_label(50000), "50000");  // printf's %g wrote "5e+04"
  EXPECT_EQ(tick_label(200000), "200000");
  EXPECT_EQ(tick_label(2e6), "2e6");
  EXPECT_EQ(tick_label(1e-5), "1e-5");
  EXPECT_EQ(tick_label(-2.5e-7), "-2.5e-7");
  EXPECT_EQ(tick_label(0.25), "0.25");
  EXPECT_EQ(tick_label(12.5), "12.5");
  EXPECT_EQ(tick_label(0.002), "0.002");
}

TEST(EvalPlot, DrawsUsablePointsLegendAndFrontAsWellFormedSvg) {
  Plot p;
  p.title = "rate <vs> error & more";
  p.x_label = "bits";
  p.y_label = "error";
  p.log_y = true;
  p.series.push_back({"tvz", {{1, 0.1}, {2, 0.01}, {3, 0.0}, {NAN, 1}}, {"1e-2r", "1e-3r", "", ""}, true});
  p.series.push_back({"zfp", {{1.5, 0.2}}, {}, false});
  p.pareto = {{1, 0.1}, {2, 0.01}};
  const std::string svg = plot_svg(p);
  EXPECT_EQ(svg.rfind("<svg ", 0), 0u);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
  // 2 usable tvz points (0 is not on a log axis, NaN never) + 1 zfp, + 2 front rings + 1 legend ring.
  EXPECT_EQ(count(svg, "r=\"3.5\""), 3u);
  EXPECT_EQ(count(svg, "r=\"7\""), 2u);
  EXPECT_NE(svg.find("rate &lt;vs&gt; error &amp; more"), std::string::npos);
  EXPECT_EQ(svg.find("<vs>"), std::string::npos);
  EXPECT_NE(svg.find(">1e-3r<"), std::string::npos);
  EXPECT_NE(svg.find("Pareto front"), std::string::npos);
  // Every coordinate attribute is a finite number.
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
  Plot empty;
  EXPECT_NE(plot_svg(empty).find("no data"), std::string::npos);
}

TEST(EvalRecord, JsonHasEveryKeyWithNullsAndCsvQuotes) {
  Record r;
  r.knob = "error";
  r.setting = "1e-3r";
  r.field = "lambda2";
  r.bytes = 1234;
  r.psnr = std::numeric_limits<double>::infinity();
  r.note = "a \"quoted\", note";
  const auto j = record_json(r);
  for (const char* k : {"knob", "setting", "bytes", "max_error", "rmse", "psnr", "delta_e_mean", "delta_e_p99", "encode_ms", "decode_ms", "frame_ms"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_EQ(j["bytes"], 1234);
  EXPECT_TRUE(j["max_error"].is_null());
  EXPECT_TRUE(j["psnr"].is_null());  // JSON has no infinity; the note says so
  EXPECT_NE(j["note"].get<std::string>().find("psnr infinite"), std::string::npos);
  const std::string csv = records_csv({r});
  const std::string header = csv.substr(0, csv.find('\n'));
  EXPECT_EQ(count(header, ","), 5 + figure_names().size());  // knob, setting, method, field, figures, note, command
  EXPECT_NE(csv.find("\"a \"\"quoted\"\", note\""), std::string::npos);
  EXPECT_NE(csv.find(",1234,"), std::string::npos);
  const std::string table = records_table({r});
  EXPECT_NE(table.find("1234"), std::string::npos);
  EXPECT_NE(table.find("inf"), std::string::npos);
  EXPECT_EQ(format_figure(std::nullopt), "-");
  EXPECT_EQ(format_figure(84524.0), "84524");
}

// A smooth field with a few sharp features: both peers must hold the absolute bound on every voxel.
std::vector<float> field(const std::array<int64_t, 3>& d) {
  std::vector<float> v;
  for (int64_t z = 0; z < d[2]; ++z)
    for (int64_t y = 0; y < d[1]; ++y)
      for (int64_t x = 0; x < d[0]; ++x)
        v.push_back(static_cast<float>(std::sin(0.3 * x) * std::cos(0.2 * y) + 0.01 * z * z + (x == 7 && y == 3 ? 5.0 : 0.0)));
  return v;
}

TEST(EvalPeers, HoldTheBoundAndRefuseBadInput) {
  const std::array<int64_t, 3> dims{20, 12, 10};
  const auto v = field(dims);
  for (Peer p : {Peer::zfp, Peer::sz3}) {
    std::string why;
    if (!peer_available(p, &why)) {
      std::printf("skipping %s: %s\n", peer_name(p), why.c_str());
      continue;
    }
    EXPECT_NE(peer_version(p).find(p == Peer::zfp ? "zfp" : "SZ3"), std::string::npos);
    for (double bound : {1e-1, 1e-3}) {
      auto run = run_peer(p, v, dims, bound, 2);
      ASSERT_TRUE(run.ok()) << peer_name(p) << ": " << run.error().message;
      EXPECT_GT(run->bytes, 0u);
      EXPECT_LT(run->bytes, v.size() * 4);
      EXPECT_GE(run->encode_ms, 0);
      VoxelError e;
      e.add(run->decoded.data(), v.data(), v.size());
      EXPECT_LE(e.max_error(), bound) << peer_name(p) << " at " << bound;
      EXPECT_GT(e.max_error(), 0.0) << peer_name(p) << " at " << bound << ": a lossy mode decoded exactly";
    }
    auto bad = run_peer(p, v, {20, 12, 9}, 1e-2, 1);
    ASSERT_FALSE(bad.ok());
    EXPECT_EQ(bad.error().code, ErrorCode::bad_argument);
    EXPECT_EQ(run_peer(p, v, dims, 0.0, 1).error().code, ErrorCode::bad_argument);
  }
  if (peer_available(Peer::zfp)) {
    auto lossless = run_peer(Peer::zfp, v, dims, -1, 1);
    ASSERT_TRUE(lossless.ok());
    EXPECT_EQ(lossless->decoded, v);
  }
  if (peer_available(Peer::sz3)) {
    EXPECT_EQ(run_peer(Peer::sz3, v, dims, -1, 1).error().code, ErrorCode::unsupported);
  }
}

}  // namespace
}  // namespace tvz::eval
