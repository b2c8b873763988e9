// tvz demo: the README's main job, end to end on built-in data. Today: synthesize the
// transitional boundary layer, read it back through the raw + JSON reader, report per-step flow
// statistics and write slice images of the streamwise velocity disturbance (u − <u>_z) as PNG.
// Later stages (convert, render, eval) extend this command.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "cli/common.hpp"
#include "cli/progress.hpp"
#include "formats/dataset.hpp"
#include "formats/image.hpp"
#include "synth/synth.hpp"

namespace tvz::cli {

namespace {

// Blue (negative) – white – red (positive), linear RGB, for ± velocity disturbance.
void diverging(double v, float* rgb) {
  const double t = std::clamp(v, -1.0, 1.0);
  if (t >= 0) {
    rgb[0] = 1.0f;
    rgb[1] = rgb[2] = static_cast<float>(1.0 - t);
  } else {
    rgb[2] = 1.0f;
    rgb[0] = rgb[1] = static_cast<float>(1.0 + t);
  }
  for (int c = 0; c < 3; ++c) rgb[c] = formats::srgb_decode(rgb[c]);
}

struct StepSummary {
  double time, max_speed, rms_udist, max_udist;
};

void run_demo(const std::string& out_dir, const GlobalOptions& g) {
  namespace fs = std::filesystem;
  const auto t0 = std::chrono::steady_clock::now();
  synth::Options o = synth::with_defaults({});
  const std::string json = (fs::path(out_dir) / "boundary-layer" / "dataset.json").string();
  {
    Progress p("1/2 synthesize boundary layer", o.steps, "steps", g.quiet);
    check(synth::write_dataset(o, json, [&](int d, int) { p.update(d); }));
    p.finish();
  }
  auto ds = unwrap(formats::open_dataset(json));
  const auto& info = ds->info();
  const auto& grid = info.grid;
  const int64_t nx = grid.dims[0], ny = grid.dims[1], nz = grid.dims[2];
  // Wall-parallel plane at the height where the streaks peak (y ≈ 0.15).
  int64_t jplane = 0;
  while (jplane + 1 < ny && grid.position(1, jplane) < 0.15) ++jplane;
  constexpr int kScale = 4;
  std::vector<StepSummary> rows;
  std::vector<std::string> images;
  Progress p("2/2 read back and analyse", static_cast<double>(ds->step_count()), "steps", g.quiet);
  for (size_t s = 0; s < ds->step_count(); ++s) {
    const auto vel = unwrap(ds->read(s, 0));
    StepSummary r{info.times[s], 0, 0, 0};
    std::vector<double> udist(static_cast<size_t>(nx * ny * nz));
    double sum2 = 0;
    for (int64_t k = 0; k < nz; ++k)
      for (int64_t j = 0; j < ny; ++j)
        for (int64_t i = 0; i < nx; ++i) {
          const float* v = &vel.values[static_cast<size_t>(3 * ((k * ny + j) * nx + i))];
          r.max_speed = std::max(r.max_speed, std::sqrt(double(v[0]) * v[0] + double(v[1]) * v[1] + double(v[2]) * v[2]));
        }
    for (int64_t j = 0; j < ny; ++j)
      for (int64_t i = 0; i < nx; ++i) {
        double mean = 0;
        for (int64_t k = 0; k < nz; ++k) mean += vel.values[static_cast<size_t>(3 * ((k * ny + j) * nx + i))];
        mean /= static_cast<double>(nz);
        for (int64_t k = 0; k < nz; ++k) {
          const double d = vel.values[static_cast<size_t>(3 * ((k * ny + j) * nx + i))] - mean;
          udist[static_cast<size_t>((k * ny + j) * nx + i)] = d;
          sum2 += d * d;
          r.max_udist = std::max(r.max_udist, std::abs(d));
        }
      }
    r.rms_udist = std::sqrt(sum2 / static_cast<double>(udist.size()));
    rows.push_back(r);
    if (s % 8 == 0 || s + 1 == ds->step_count()) {
      formats::ImageRGBA img;
      img.width = static_cast<int>(nx * kScale);
      img.height = static_cast<int>(nz * kScale);
      img.pixels.resize(static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4);
      for (int y = 0; y < img.height; ++y)
        for (int x = 0; x < img.width; ++x) {
          const int64_t i = x / kScale, k = (img.height - 1 - y) / kScale;
          float* px = &img.pixels[(static_cast<size_t>(y) * static_cast<size_t>(img.width) + static_cast<size_t>(x)) * 4];
          diverging(udist[static_cast<size_t>((k * ny + jplane) * nx + i)] / 0.15, px);
          px[3] = 1.0f;
        }
      char name[64];
      std::snprintf(name, sizeof name, "udist_plane_step%02zu.png", s);
      const std::string path = (fs::path(out_dir) / name).string();
      check(formats::write_png(path, img));
      images.push_back(path);
    }
    p.update(static_cast<double>(s + 1));
  }
  p.finish();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  std::printf("\ntvz demo: transitional boundary layer (built-in), %lld x %lld x %lld rectilinear grid, %zu steps\n",
              static_cast<long long>(nx), static_cast<long long>(ny), static_cast<long long>(nz), ds->step_count());
  std::printf("  dataset: %s (%s of velocity data)\n", json.c_str(),
              format_bytes(static_cast<double>(grid.voxel_count()) * 12.0 * static_cast<double>(ds->step_count())).c_str());
  std::printf("\n  step     t   max|u|   rms u'   max|u'|     (u' = u - <u>_z, velocity disturbance)\n");
  for (size_t s = 0; s < rows.size(); s += std::max<size_t>(1, rows.size() / 8)) {
    const auto& r = rows[s];
    std::printf("  %4zu %5.2f %8.4f %8.4f %9.4f\n", s, r.time, r.max_speed, r.rms_udist, r.max_udist);
  }
  std::printf("\n  slice images (streaks: red u' > 0, blue u' < 0, plane y = %.3f):\n", grid.position(1, jplane));
  for (const auto& im : images) std::printf("    %s\n", im.c_str());
  std::printf("\n  total %.2f s\n", secs);
}

}  // namespace

void add_demo_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand("demo", "End-to-end example on built-in data (the README's main job)");
  auto out = std::make_shared<std::string>("tvz-demo");
  cmd->add_option("-o,--out", *out, "Folder for everything the demo writes")->capture_default_str();
  cmd->callback([out, &g] { run_demo(*out, g); });
}

}  // namespace tvz::cli
