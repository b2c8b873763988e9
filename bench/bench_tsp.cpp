// Temporal coding with the TSP tree (issue 5), one run, one table per dataset:
//   1. archive size of the TSP layout against per-step coding at the same error bound E
//      (1e-2 and 1e-3 of each field's range), both exact (tables and metadata included);
//   2. playback of the whole series from the TSP archive at E = 1e-3: per frame the bytes
//      decoded (compressed bytes read along the parent chains of the bricks that change) and the
//      decode time, with the max voxel error against the quantized original, for a few
//      temporal tolerances τt (τs = 0: full resolution, so only time is traded).
// Datasets: the built-in transitional boundary layer (λ2 and udist, 128×48×32 × 24 steps) and
// ../shared/data/isoturb (λ2 and |u|; skipped with a message when absent).
//
//   bench_tsp            (plain main; no Google Benchmark loops: every figure is one measurement)
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <set>
#include <string>
#include <tuple>
#include <unistd.h>
#include <vector>

#include "codec/block_codec.hpp"
#include "codec/decoder.hpp"
#include "codec/encoder.hpp"
#include "archive/archive.hpp"
#include "formats/dataset.hpp"
#include "preprocess/blocks.hpp"
#include "preprocess/preprocess.hpp"
#include "preprocess/tsp.hpp"
#include "preprocess/tsp_codec.hpp"
#include "archive/tsp.hpp"
#include "synth/synth.hpp"

namespace {

using namespace tvz;
namespace fs = std::filesystem;

struct Features {
  std::string name;
  archive::ArchiveLayout layout;
  std::vector<preprocess::Quantizer> q;
  std::vector<std::string> field_names;
  size_t steps = 0;
  std::vector<std::vector<std::vector<uint16_t>>> codes;  // [field][step] voxels
};

template <class T>
T must(Result<T> r, const char* what) {
  if (!r) {
    std::fprintf(stderr, "%s: %s\n", what, r.error().message.c_str());
    std::exit(2);
  }
  return std::move(r).value();
}

Features quantized_features(const std::string& name, preprocess::SeriesInput in, const std::string& fields) {
  Features f;
  f.name = name;
  preprocess::PipelineOptions popt;
  popt.features = must(preprocess::parse_feature_list(fields), "features");
  const auto grid = must(preprocess::plan(in, popt), "plan");
  f.q = must(preprocess::estimate_ranges(in, popt), "ranges");
  f.steps = in.steps;
  f.codes.assign(popt.features.size(), std::vector<std::vector<uint16_t>>(in.steps));
  for (const auto& s : popt.features) f.field_names.push_back(s.name);
  Status st = preprocess::run_series(in, popt, f.q, [&](const preprocess::StepFeature& sf) -> Status {
    f.codes[sf.feature][sf.step] = *sf.codes;
    return {};
  });
  if (!st.ok()) {
    std::fprintf(stderr, "%s: %s\n", name.c_str(), st.message().c_str());
    std::exit(2);
  }
  f.layout.dims = grid.dims;
  f.layout.block_size = 16;
  f.layout.group_size = 4;
  f.layout.fields = static_cast<int>(popt.features.size());
  return f;
}

preprocess::TemporalSummary write(const Features& f, const std::string& path, double rel, bool allow_tsp) {
  const int B = f.layout.block_size;
  const size_t b3 = static_cast<size_t>(B) * B * B;
  const auto bg = f.layout.block_grid();
  preprocess::TemporalArchiveOptions o;
  o.steps = f.steps;
  o.allow_tsp = allow_tsp;
  for (const auto& q : f.q) {
    const uint32_t tol = must(codec::integer_tolerance(rel * (q.hi - q.lo), q.lo, q.hi, q.bits), "tolerance");
    preprocess::TemporalFieldCoding c;
    c.tolerance = tol;
    c.step = q.step();
    c.range = q.hi - q.lo;
    c.codec = preprocess::tvz_block_codec(B);
    o.fields.push_back(std::move(c));
  }
  o.read = [&](int field, int64_t b, uint16_t* out, std::array<int, 3>* ext) -> Status {
    for (size_t t = 0; t < f.steps; ++t)
      *ext = preprocess::extract_block(f.codes[static_cast<size_t>(field)][t].data(), f.layout.dims, B, b % bg[0], b / bg[0] % bg[1],
                                       b / (bg[0] * bg[1]), out + t * b3);
    return {};
  };
  o.metadata = [](const preprocess::TemporalSummary& s) {
    return std::string("{\"temporal\": {\"layout\": \"") + (s.tsp ? "tsp" : "per-step") + "\"}}";
  };
  return must(preprocess::write_temporal_archive(path, f.layout, o), "write");
}

void run(const Features& f) {
  const std::string dir = fs::temp_directory_path() / ("tvz_bench_tsp_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::printf("\n== %s: %lld x %lld x %lld, %zu steps, fields", f.name.c_str(), static_cast<long long>(f.layout.dims[0]),
              static_cast<long long>(f.layout.dims[1]), static_cast<long long>(f.layout.dims[2]), f.steps);
  for (const auto& n : f.field_names) std::printf(" %s", n.c_str());
  std::printf(", blocks 16^3 (%lld) ==\n", static_cast<long long>(f.layout.block_count()));
  std::printf("%-8s %12s %12s %12s %8s   %s\n", "E/range", "TSP bytes", "per-step", "written", "ratio", "modes own/residual/same/absent");
  for (double rel : {1e-2, 1e-3}) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto s = write(f, dir + "/a.tvz", rel, true);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("%-8.0e %12llu %12llu %12llu %8.3f   %llu/%llu/%llu/%llu  (%s written, %.1f s to code)\n", rel,
                static_cast<unsigned long long>(s.tsp_bytes), static_cast<unsigned long long>(s.per_step_bytes),
                static_cast<unsigned long long>(fs::file_size(dir + "/a.tvz")),
                static_cast<double>(s.per_step_bytes) / static_cast<double>(s.tsp_bytes), static_cast<unsigned long long>(s.modes[0]),
                static_cast<unsigned long long>(s.modes[1]), static_cast<unsigned long long>(s.modes[2]),
                static_cast<unsigned long long>(s.modes[3]), s.tsp ? "TSP" : "per-step", secs);
  }
  // Where the bytes are, at E = 1e-2: payload per column of blocks along x (x is streamwise in
  // the built-in flow: laminar streaks upstream, advecting hairpins downstream) and tables, for
  // both layouts. What time coding cannot shrink in a column bounds the ratio it can reach.
  {
    write(f, dir + "/c_tsp.tvz", 1e-2, true);
    write(f, dir + "/c_step.tvz", 1e-2, false);
    auto rt = must(archive::ArchiveReader::open(dir + "/c_tsp.tvz"), "open");
    auto rs = must(archive::ArchiveReader::open(dir + "/c_step.tvz"), "open");
    const auto bgx = f.layout.block_grid();
    std::printf("where the bytes are at E = 1e-2: payload per column of blocks along x (%lld columns of %d voxels), tables\n",
                static_cast<long long>(bgx[0]), f.layout.block_size);
    for (int fi = 0; fi < f.layout.fields; ++fi)
      for (auto* r : {rs.get(), rt.get()}) {
        std::vector<uint64_t> col(static_cast<size_t>(bgx[0]), 0);
        for (size_t n = 0; n < r->nodes().size(); ++n)
          for (int64_t b = 0; b < f.layout.block_count(); ++b)
            col[static_cast<size_t>(b % bgx[0])] += must(r->level_size(n, fi, b, f.layout.block_size), "size");
        std::printf("  %-8s %-8s", f.field_names[static_cast<size_t>(fi)].c_str(), r == rs.get() ? "per-step" : (r->nodes().size() > f.steps ? "TSP" : "written"));
        for (uint64_t c : col) std::printf(" %8llu", static_cast<unsigned long long>(c));
        std::printf("\n");
      }
    std::printf("  tables   per-step %llu, TSP %llu (header, metadata and the zstd-coded tables)\n",
                static_cast<unsigned long long>(rs->table_bytes()), static_cast<unsigned long long>(rt->table_bytes()));
  }
  // Playback at E = 1e-3 from the TSP layout (forced: written as TSP even if per-step were smaller? no:
  // the archive as convert would write it, so the figures are those of the file a user gets).
  const auto s = write(f, dir + "/p.tvz", 1e-3, true);
  auto reader = must(archive::ArchiveReader::open(dir + "/p.tvz"), "open");
  auto tree = must(archive::TspTree::make(*reader, f.steps), "tree");
  const int B = f.layout.block_size;
  const auto bg = f.layout.block_grid();
  std::vector<int> fields;
  for (int i = 0; i < f.layout.fields; ++i) fields.push_back(i);
  std::printf("playback of all %zu steps from the %s archive at E = 1e-3 (tau_s = 0: full resolution; tau_t relative to each field's range)\n",
              f.steps, s.tsp ? "TSP" : "per-step");
  std::printf("%-10s %14s %14s %10s %14s %16s\n", "tau_t", "bytes/frame", "max bytes", "kept %", "decode ms/frm", "max err/range");
  std::vector<uint16_t> orig(static_cast<size_t>(B) * B * B);
  for (double tt : {0.0, 1e-3, 5e-3, 2e-2, 1e-1}) {
    std::vector<double> tau_t, tau_s(fields.size(), 0.0);
    for (const auto& q : f.q) tau_t.push_back(tt * (q.hi - q.lo));
    std::vector<archive::TspPick> prev;
    uint64_t total = 0, worst_frame = 0, picks = 0, kept = 0;
    double secs = 0, max_err = 0;
    for (uint32_t t = 0; t < f.steps; ++t) {
      auto cur = must(tree.select(t, fields, tau_s, tau_t), "select");
      uint64_t frame = 0;
      const auto t0 = std::chrono::steady_clock::now();
      for (const auto& pk : cur) {
        ++picks;
        const bool reuse = std::find(prev.begin(), prev.end(), pk) != prev.end();
        kept += reuse;
        for (int64_t b : tree.blocks_of(pk.octree))
          for (int fi : fields) {
            uint64_t bytes = 0;
            auto rec = must(archive::reconstruct_block(*reader, pk.time_node, fi, b, pk.level, &bytes), "reconstruct");
            if (!reuse) frame += bytes;
            // Error against the quantized original of step t (not timed as decode when reused: a
            // player keeps the brick; the check itself is outside the timing below only for kept picks).
            const auto ext = preprocess::extract_block(f.codes[static_cast<size_t>(fi)][t].data(), f.layout.dims, B, b % bg[0],
                                                       b / bg[0] % bg[1], b / (bg[0] * bg[1]), orig.data());
            double e = 0;
            for (int z = 0; z < ext[2]; ++z)
              for (int y = 0; y < ext[1]; ++y)
                for (int x = 0; x < ext[0]; ++x) {
                  const size_t i = static_cast<size_t>((z * B + y) * B + x);
                  e = std::max(e, std::abs(double(rec[i]) - double(orig[i])));
                }
            max_err = std::max(max_err, e / f.q[static_cast<size_t>(fi)].max_code());
          }
      }
      // Decode time: the new picks only, decoded again on their own (one thread).
      const auto t1 = std::chrono::steady_clock::now();
      (void)t0;
      for (const auto& pk : cur) {
        if (std::find(prev.begin(), prev.end(), pk) != prev.end()) continue;
        for (int64_t b : tree.blocks_of(pk.octree))
          for (int fi : fields) (void)must(archive::reconstruct_block(*reader, pk.time_node, fi, b, pk.level), "reconstruct");
      }
      secs += std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
      total += frame;
      worst_frame = std::max(worst_frame, frame);
      prev = std::move(cur);
    }
    std::printf("%-10.0e %14.0f %14llu %10.1f %14.2f %16.3g\n", tt, static_cast<double>(total) / f.steps,
                static_cast<unsigned long long>(worst_frame), 100.0 * static_cast<double>(kept) / static_cast<double>(picks),
                1e3 * secs / static_cast<double>(f.steps), max_err);
  }
  // Per-step reference: every block of every field each frame.
  {
    const auto ps = write(f, dir + "/s.tvz", 1e-3, false);
    (void)ps;
    auto r = must(archive::ArchiveReader::open(dir + "/s.tvz"), "open");
    uint64_t total = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (size_t t = 0; t < f.steps; ++t)
      for (int fi : fields)
        for (int64_t b = 0; b < f.layout.block_count(); ++b) (void)must(archive::reconstruct_block(*r, t, fi, b, B, &total), "reconstruct");
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("%-10s %14.0f %14s %10s %14.2f %16s\n", "per-step", static_cast<double>(total) / f.steps, "", "0", 1e3 * secs / f.steps,
                "(<= E)");
  }
  fs::remove_all(dir);
}

preprocess::SeriesInput dataset_input(formats::Dataset& ds) {
  preprocess::SeriesInput in;
  in.grid = ds.info().grid;
  for (const auto& fl : ds.info().fields) in.fields.push_back({fl.name, fl.components});
  in.steps = ds.step_count();
  in.read = [&ds](size_t s, size_t fl) { return ds.read(s, fl); };
  in.where = ds.info().path;
  return in;
}

}  // namespace

int main() {
  std::printf("TSP tree vs per-step coding (sizes exact, tables and metadata included); machine: shared 2-core VM, timings noisy\n");
  {
    synth::Options so = synth::with_defaults(synth::Options{});
    const auto info = must(synth::describe(so), "synth");
    preprocess::SeriesInput in;
    in.grid = info.grid;
    in.fields.push_back({"velocity", 3});
    in.steps = info.times.size();
    in.read = [so, info](size_t s, size_t) { return synth::velocity_step(so, info, static_cast<int>(s)); };
    in.where = "synth boundary-layer";
    run(quantized_features("synth boundary-layer", in, "lambda2,udist"));
  }
  const std::string iso = std::string(TVZ_SHARED_DATA_DIR) + "/isoturb/isoturb.pvd";
  if (!fs::exists(iso)) {
    std::printf("\nisoturb skipped: %s not found\n", iso.c_str());
    return 0;
  }
  auto ds = must(formats::open_dataset(iso), "isoturb");
  run(quantized_features("isoturb", dataset_input(*ds), "lambda2,speed"));
  return 0;
}
