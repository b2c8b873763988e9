// Preprocessing throughput (issue 3): λ2 from a rectilinear vector field, trilinear resampling
// to a uniform grid, quantization, in voxels per second on all cores, with the ratio to the seed
// thesis's baseline (OpenDX: 20.75 s for one 512×121×128 step ≈ 0.38 M voxels/s), and the
// middle-eigenvalue solver alone (scalar against batched) on the benchmark flow's matrices.
//
//   bench_preprocess [google-benchmark flags]       the micro benchmarks
//   bench_preprocess --series STEPS [X,Y,Z]         a whole synthetic series (default
//                                                   256,128,128), generated one step at a time:
//                                                   range pass over every 5th step, then λ2 + Q
//                                                   resampled and quantized per step. Run under
//                                                   /usr/bin/time -v for the peak memory.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "core/parallel.hpp"
#include "preprocess/preprocess.hpp"

namespace {

using namespace tvz;
using namespace tvz::preprocess;

constexpr double kSeedVoxelsPerSecond = 512.0 * 121 * 128 / 20.75;

// Channel-like rectilinear grid: x, z uniform, y clustered towards both walls (tanh).
Grid channel_grid(int64_t nx, int64_t ny, int64_t nz) {
  Grid g;
  g.rectilinear = true;
  g.dims = {nx, ny, nz};
  for (int64_t i = 0; i < nx; ++i) g.coords[0].push_back(4 * M_PI * i / (nx - 1));
  for (int64_t j = 0; j < ny; ++j) g.coords[1].push_back(std::tanh(2.0 * (2.0 * j / (ny - 1) - 1)) / std::tanh(2.0));
  for (int64_t k = 0; k < nz; ++k) g.coords[2].push_back(2 * M_PI * k / (nz - 1));
  for (int a = 0; a < 3; ++a) g.origin[a] = g.coords[a][0];
  return g;
}

// Taylor–Green-like cells drifting with the step, plus a mean shear profile: products of per-axis
// tables, so generating a step costs far less than processing it.
FieldData synthetic_velocity(const Grid& g, size_t step) {
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  const double phase = 0.15 * static_cast<double>(step);
  std::vector<double> sx(nx), cx(nx), sy(ny), cy(ny), uy(ny), sz(nz), cz(nz);
  for (int64_t i = 0; i < nx; ++i) sx[i] = std::sin(2 * g.coords[0][i] + phase), cx[i] = std::cos(2 * g.coords[0][i] + phase);
  for (int64_t j = 0; j < ny; ++j) {
    const double y = g.coords[1][j];
    sy[j] = std::sin(3 * M_PI * y), cy[j] = std::cos(3 * M_PI * y), uy[j] = 1 - y * y;
  }
  for (int64_t k = 0; k < nz; ++k) sz[k] = std::sin(3 * g.coords[2][k]), cz[k] = std::cos(3 * g.coords[2][k]);
  FieldData v;
  v.components = 3;
  v.values.resize(static_cast<size_t>(g.voxel_count()) * 3);
  parallel_for(ny * nz, 8, [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) {
      const int64_t j = r % ny, k = r / ny;
      float* o = v.values.data() + r * nx * 3;
      for (int64_t i = 0; i < nx; ++i) {
        o[3 * i + 0] = static_cast<float>(uy[j] + 0.3 * sx[i] * cy[j] * cz[k]);
        o[3 * i + 1] = static_cast<float>(-0.3 * cx[i] * sy[j] * cz[k]);
        o[3 * i + 2] = static_cast<float>(0.2 * cx[i] * cy[j] * sz[k]);
      }
    }
  });
  return v;
}

struct Fixture {
  Grid grid = channel_grid(256, 128, 128);
  FieldData velocity = synthetic_velocity(grid, 0);
  FieldData lambda2 = compute_feature(grid, velocity, parse_feature("lambda2").value()).value();
  Grid uniform = uniform_target(grid).value();
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

// `seconds`: wall time of the timing loop, measured by the caller, so x_seed is a plain ratio
// (a kIsRate counter would print it as "per second").
void report(benchmark::State& state, int64_t voxels, double seconds) {
  const double n = static_cast<double>(voxels) * static_cast<double>(state.iterations());
  state.counters["voxels/s"] = benchmark::Counter(n, benchmark::Counter::kIsRate);
  state.counters["x_seed"] = seconds > 0 ? n / seconds / kSeedVoxelsPerSecond : 0.0;
  state.counters["threads"] = static_cast<double>(thread_count());
}

void BM_Lambda2Rectilinear(benchmark::State& state) {
  auto& f = fixture();
  const FeatureSpec s = parse_feature("lambda2").value();
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto r = compute_feature(f.grid, f.velocity, s);
    benchmark::DoNotOptimize(r.value().values.data());
  }
  report(state, f.grid.voxel_count(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_Lambda2Rectilinear)->Unit(benchmark::kMillisecond)->UseRealTime();

// The eigen solver alone on the matrices S² + Ω² of the fixture's flow (every 16th voxel, so
// clustered and ordinary ones in the flow's proportion): scalar against batched, matrices/s.
struct FlowMatrices {
  std::vector<double> c[6];
  FlowMatrices() {
    auto& f = fixture();
    const auto J = gradient(f.grid, f.velocity).value();
    for (size_t n = 0; n < J.size() / 9; n += 16) {
      const float* j = &J[9 * n];
      double m[3][3];
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) {
          double s = 0;
          for (int k = 0; k < 3; ++k) s += j[3 * a + k] * j[3 * k + b] + j[3 * k + a] * j[3 * b + k];
          m[a][b] = 0.5 * s;
        }
      const double e[6] = {m[0][0], m[1][1], m[2][2], m[0][1], m[0][2], m[1][2]};
      for (int k = 0; k < 6; ++k) c[k].push_back(e[k]);
    }
  }
  size_t size() const { return c[0].size(); }
};

FlowMatrices& flow_matrices() {
  static FlowMatrices m;
  return m;
}

void report_matrices(benchmark::State& state, size_t n) {
  state.counters["matrices/s"] =
      benchmark::Counter(static_cast<double>(n) * static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_Sym3MiddleScalar(benchmark::State& state) {
  auto& m = flow_matrices();
  std::vector<double> out(m.size());
  for (auto _ : state) {
    for (size_t i = 0; i < m.size(); ++i)
      out[i] = sym3_middle_eigenvalue(Sym3{m.c[0][i], m.c[1][i], m.c[2][i], m.c[3][i], m.c[4][i], m.c[5][i]});
    benchmark::DoNotOptimize(out.data());
  }
  report_matrices(state, m.size());
}
BENCHMARK(BM_Sym3MiddleScalar)->Unit(benchmark::kMillisecond);

void BM_Sym3MiddleBatched(benchmark::State& state) {
  auto& m = flow_matrices();
  std::vector<double> out(m.size());
  const Sym3Arrays a{m.c[0].data(), m.c[1].data(), m.c[2].data(), m.c[3].data(), m.c[4].data(), m.c[5].data()};
  for (auto _ : state) {
    sym3_middle_eigenvalues(a, m.size(), out.data());
    benchmark::DoNotOptimize(out.data());
  }
  report_matrices(state, m.size());
}
BENCHMARK(BM_Sym3MiddleBatched)->Unit(benchmark::kMillisecond);

void BM_QRectilinear(benchmark::State& state) {
  auto& f = fixture();
  const FeatureSpec s = parse_feature("q").value();
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto r = compute_feature(f.grid, f.velocity, s);
    benchmark::DoNotOptimize(r.value().values.data());
  }
  report(state, f.grid.voxel_count(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_QRectilinear)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ResampleToUniform(benchmark::State& state) {
  auto& f = fixture();
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto r = resample_trilinear(f.grid, f.lambda2, f.uniform);
    benchmark::DoNotOptimize(r.value().values.data());
  }
  report(state, f.uniform.voxel_count(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_ResampleToUniform)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Lambda2PlusResample(benchmark::State& state) {
  auto& f = fixture();
  const FeatureSpec s = parse_feature("lambda2").value();
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto l2 = compute_feature(f.grid, f.velocity, s);
    auto r = resample_trilinear(f.grid, l2.value(), f.uniform);
    benchmark::DoNotOptimize(r.value().values.data());
  }
  report(state, f.grid.voxel_count(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_Lambda2PlusResample)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Quantize16(benchmark::State& state) {
  auto& f = fixture();
  const Quantizer q = Quantizer::make(-1, 0, 16).value();
  const auto t0 = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto c = quantize_volume(f.grid, f.lambda2, q, "lambda2", 0);
    benchmark::DoNotOptimize(c.value().data());
  }
  report(state, f.grid.voxel_count(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}
BENCHMARK(BM_Quantize16)->Unit(benchmark::kMillisecond)->UseRealTime();

int run_series_mode(size_t steps, std::array<int64_t, 3> dims) {
  SeriesInput in;
  in.grid = channel_grid(dims[0], dims[1], dims[2]);
  in.fields = {{"velocity", 3}};
  in.steps = steps;
  in.where = "synthetic";
  in.read = [&](size_t step, size_t) -> Result<FieldData> { return synthetic_velocity(in.grid, step); };
  PipelineOptions opt;
  opt.features = parse_feature_list("lambda2,q").value();
  opt.range_step_stride = 5;
  const auto t0 = std::chrono::steady_clock::now();
  auto q = estimate_ranges(in, opt);
  if (!q) {
    std::fprintf(stderr, "%s\n", q.error().message.c_str());
    return 1;
  }
  const auto t1 = std::chrono::steady_clock::now();
  uint64_t checksum = 0;
  Status st = run_series(in, opt, *q, [&](const StepFeature& f) -> Status {
    for (size_t i = 0; i < f.codes->size(); i += 4099) checksum = checksum * 31 + (*f.codes)[i];
    return {};
  });
  if (!st) {
    std::fprintf(stderr, "%s\n", st.message().c_str());
    return 1;
  }
  const auto t2 = std::chrono::steady_clock::now();
  const double range_s = std::chrono::duration<double>(t1 - t0).count();
  const double run_s = std::chrono::duration<double>(t2 - t1).count();
  const double vox = static_cast<double>(in.grid.voxel_count()) * static_cast<double>(steps);
  std::printf("series %lldx%lldx%lld x %zu steps, %u threads\n", static_cast<long long>(dims[0]),
              static_cast<long long>(dims[1]), static_cast<long long>(dims[2]), steps, thread_count());
  for (size_t f = 0; f < opt.features.size(); ++f)
    std::printf("  %s range [%.6g, %.6g] (%d bits)\n", opt.features[f].name.c_str(), (*q)[f].lo, (*q)[f].hi,
                (*q)[f].bits);
  std::printf("  range pass (every 5th step): %.2f s\n", range_s);
  std::printf("  main pass: %.2f s = %.2f s/step, %.2f M input voxels/s (lambda2 + q, generate + resample + "
              "quantize), checksum %llx\n",
              run_s, run_s / steps, vox / run_s / 1e6, static_cast<unsigned long long>(checksum));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 3 && std::strcmp(argv[1], "--series") == 0) {
    const long steps = std::atol(argv[2]);
    std::array<int64_t, 3> dims{256, 128, 128};
    if (argc >= 4) {
      auto d = parse_grid_dims(argv[3]);
      if (!d) {
        std::fprintf(stderr, "%s\n", d.error().message.c_str());
        return 2;
      }
      dims = *d;
    }
    if (steps <= 0) return 2;
    return run_series_mode(static_cast<size_t>(steps), dims);
  }
  std::printf("seed baseline (OpenDX, thesis): %.3g voxels/s; x_seed = throughput / baseline\n", kSeedVoxelsPerSecond);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
