// tvz verify OUT.tvz [--against INPUT]: every checksum, a full decode of every block, and with
// --against the error of the decoded fields against the features recomputed from the input.
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli/archive_tools.hpp"
#include "cli/common.hpp"
#include "cli/convert.hpp"
#include "cli/progress.hpp"
#include "archive/tsp.hpp"

namespace tvz::cli {

namespace {

void run_verify(const std::string& path, const std::string& against, bool as_json, const GlobalOptions& g) {
  auto reader = unwrap(archive::ArchiveReader::open(path));
  const auto info = read_archive_info(*reader, path);
  check(reader->verify_all());
  const auto& layout = reader->layout();
  const size_t nodes = reader->nodes().size();
  uint64_t absent = 0;
  {
    Progress p("decode all blocks", static_cast<double>(nodes), "nodes", g.quiet || as_json);
    // Every stored block at full resolution, through its parent chain (TSP archives); absent
    // blocks (inner time nodes temporal coding did not pay for) hold nothing to decode.
    for (size_t n = 0; n < nodes; ++n) {
      for (int f = 0; f < layout.fields; ++f)
        for (int64_t b = 0; b < layout.block_count(); ++b) {
          if (reader->mode(n, f, b) == archive::BlockMode::absent) {
            ++absent;
            continue;
          }
          auto rec = archive::reconstruct_block(*reader, n, f, b, layout.block_size);
          if (!rec) throw_error(rec.error());
        }
      p.update(static_cast<double>(n + 1));
    }
    p.finish();
    // Every step must have its leaf.
    for (size_t s = 0; s < info.times.size(); ++s) (void)unwrap(archive::node_for_step(*reader, s));
  }
  nlohmann::json report;
  report["archive"] = path;
  report["checksums"] = "ok";
  report["decoded_nodes"] = nodes;
  report["absent_blocks"] = absent;
  if (!as_json)
    std::printf("%s: all chunk checksums match; %zu %s x %d %s decode%s\n", path.c_str(), nodes, nodes == 1 ? "node" : "nodes",
                layout.fields, layout.fields == 1 ? "field" : "fields",
                absent ? (" (" + std::to_string(absent) + " absent blocks of inner time nodes skipped)").c_str() : "");
  if (against.empty()) {
    if (as_json) std::printf("%s\n", report.dump(2).c_str());
    return;
  }

  // Recompute the features with the archive's own mapping and compare voxel by voxel.
  auto ds = open_input(against);
  auto in = series_input(*ds);
  preprocess::PipelineOptions popt;
  const auto& pre = info.meta.value("preprocess", nlohmann::json::object());
  // An archive of some of the input's steps (tvz convert --steps) is compared with those steps.
  const auto kept = parse_step_list(pre.value("steps", std::string("all")), in.steps, against, path + ": metadata preprocess.steps");
  in = slice_steps(std::move(in), kept.front(), kept.size());
  popt.features = unwrap(preprocess::parse_feature_list(pre.value("fields", std::string())));
  popt.velocity = pre.value("velocity", std::string());
  popt.nan = unwrap(preprocess::parse_nan_policy(pre.value("nan", std::string("reject"))));
  popt.grid_dims = info.grid.dims;
  std::vector<preprocess::Quantizer> quantizers;
  for (const auto& f : info.fields) quantizers.push_back(unwrap(preprocess::Quantizer::make(f.lo, f.hi, f.bits)));
  if (popt.features.size() != info.fields.size()) throw InputError(path + ": metadata field list does not match the archive");
  const auto grid = unwrap(preprocess::plan(in, popt));
  if (grid.dims != info.grid.dims) throw InputError(against + ": gives a different grid than the archive was made from");
  if (in.steps != info.times.size())
    throw InputError(against + ": has " + std::to_string(in.steps) + " steps, the archive " + std::to_string(info.times.size()));

  struct Acc {
    double max_err = 0, max_err_all = 0, sum2 = 0;
    uint64_t n = 0, outside = 0;
  };
  std::vector<std::vector<Acc>> acc(info.fields.size(), std::vector<Acc>(in.steps));
  Progress p("compare with " + against, static_cast<double>(in.steps), "steps", g.quiet || as_json);
  size_t features_in_step = 0;
  check(preprocess::run_series(in, popt, {}, [&](const preprocess::StepFeature& sf) -> Status {
    const auto dec = decode_volume(*reader, info, unwrap(archive::node_for_step(*reader, sf.step)), static_cast<int>(sf.feature), layout.block_size);
    const auto& f = info.fields[sf.feature];
    Acc& a = acc[sf.feature][sf.step];
    for (size_t i = 0; i < dec.values.size(); ++i) {
      const double v = sf.values->values[i];
      if (v < f.lo || v > f.hi) ++a.outside;
      const double e = std::abs(static_cast<double>(dec.values[i]) - std::clamp(v, f.lo, f.hi));
      a.max_err = std::max(a.max_err, e);
      a.max_err_all = std::max(a.max_err_all, std::abs(static_cast<double>(dec.values[i]) - v));
      a.sum2 += e * e;
      ++a.n;
    }
    // The features of a step come one by one: the step is done with its last.
    if (++features_in_step == info.fields.size()) {
      features_in_step = 0;
      p.update(static_cast<double>(sf.step + 1));
    }
    return {};
  }));
  p.finish();
  bool all_within = true;
  report["fields"] = nlohmann::json::array();
  if (!as_json) {
    std::printf("\n  %-12s %5s %8s %12s %12s %12s %12s %9s %10s\n", "field", "step", "t", "bound", "max |error|", "max |error|", "RMSE",
                "PSNR dB", "clipped");
    std::printf("  %-12s %5s %8s %12s %12s %12s %12s %9s %10s\n", "", "", "", "in [lo, hi]", "in [lo, hi]", "all voxels", "", "", "voxels");
  }
  for (size_t f = 0; f < info.fields.size(); ++f) {
    const auto& fi = info.fields[f];
    nlohmann::json fj{{"name", fi.name}, {"error_bound", fi.error_bound}, {"steps", nlohmann::json::array()}};
    for (size_t s = 0; s < in.steps; ++s) {
      const Acc& a = acc[f][s];
      const double rmse = std::sqrt(a.sum2 / static_cast<double>(std::max<uint64_t>(1, a.n)));
      const double psnr = rmse > 0 ? 20.0 * std::log10((fi.hi - fi.lo) / rmse) : INFINITY;
      // The bound holds up to float32 rounding of the decoded value.
      const bool within = a.max_err <= fi.error_bound * (1 + 1e-6) + 1e-6 * std::max(std::abs(fi.lo), std::abs(fi.hi));
      all_within = all_within && within;
      fj["steps"].push_back({{"step", s}, {"max_abs_error", a.max_err}, {"max_abs_error_all_voxels", a.max_err_all}, {"rmse", rmse},
                             {"psnr_db", std::isfinite(psnr) ? psnr : 999.0},
                             {"clamped_voxels", a.outside}, {"within_bound", within}});
      if (!as_json)
        std::printf("  %-12s %5zu %8.4g %12.4g %12.4g %12.4g %12.4g %9.2f %10llu%s\n", fi.name.c_str(), s, info.times[s], fi.error_bound,
                    a.max_err, a.max_err_all, rmse, std::isfinite(psnr) ? psnr : 999.0, static_cast<unsigned long long>(a.outside),
                    within ? "" : "  EXCEEDS BOUND");
    }
    report["fields"].push_back(fj);
  }
  report["within_bounds"] = all_within;
  if (as_json) std::printf("%s\n", report.dump(2).c_str());
  else
    std::printf("\n  'in [lo, hi]': errors against the input's features clamped to the archive's range, what the bound covers;\n"
                "  'all voxels': against the features themselves, the clipped voxels (outside [lo, hi]) included\n");
  if (!all_within) throw InputError(path + ": decoded values exceed the archive's error bound");
}

}  // namespace

void add_verify_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand("verify", "Check every checksum and decode every block of a .tvz archive; with --against, "
                                           "measure max abs error, RMSE and PSNR per field and step against the input");
  auto path = std::make_shared<std::string>();
  auto against = std::make_shared<std::string>();
  auto as_json = std::make_shared<bool>(false);
  cmd->add_option("ARCHIVE", *path, "Archive (.tvz)")->required();
  cmd->add_option("--against", *against, "The input the archive was converted from");
  cmd->add_flag("--json", *as_json, "Machine-readable report on stdout");
  cmd->callback([=, &g] { run_verify(*path, *against, *as_json, g); });
}

}  // namespace tvz::cli
