// tvz features INPUT -o OUT.{raw,nrrd,vti} --fields ...: the feature volumes as float32 files
// users can open in ParaView or teem, without compression. One step in memory at a time; a
// series writes one file per step (OUT_0000.ext, ...) unless --time picks one.
#include <cstdio>
#include <filesystem>

#include "cli/common.hpp"
#include "cli/convert.hpp"
#include "cli/progress.hpp"
#include "formats/raw_json.hpp"
#include "formats/writers.hpp"

namespace tvz::cli {

void add_features_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand("features", "Compute flow features (lambda2, q, vorticity, speed, udist, ...) and write them "
                                             "as float32 volumes (.raw + .json, .nrrd, .vti/.vtr) for outside tools");
  struct Args {
    std::string input, out, fields = "lambda2", velocity, grid, nan = "reject";
    long long step = -1;
    bool no_resample = false;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("INPUT", a->input, "Input series (any format tvz info reads)")->required();
  cmd->add_option("-o,--out", a->out, "Output file: .raw (with a .json descriptor), .nrrd, or .vti (.vtr with --no-resample on a rectilinear input)")->required();
  cmd->add_option("--fields", a->fields, "Comma-separated: " + preprocess::feature_help())->capture_default_str();
  cmd->add_option("--velocity", a->velocity, "Input vector field for vector features (default: the first 3-vector)");
  cmd->add_option("--grid", a->grid, "Uniform target grid X,Y,Z (default: the input's counts)");
  cmd->add_flag("--no-resample", a->no_resample, "Keep the input grid (rectilinear stays rectilinear)");
  cmd->add_option("--time", a->step, "Only this step (0-based; default: every step)");
  cmd->add_option("--nan", a->nan, "NaN/Inf in the input: reject (default) or a replacement value")->capture_default_str();
  cmd->callback([a, &g] {
    auto ds = unwrap(formats::open_dataset(a->input));
    auto in = series_input(*ds);
    preprocess::PipelineOptions popt;
    popt.features = unwrap(preprocess::parse_feature_list(a->fields));
    popt.velocity = a->velocity;
    popt.resample = !a->no_resample;
    if (!a->grid.empty()) popt.grid_dims = unwrap(preprocess::parse_grid_dims(a->grid));
    popt.nan = unwrap(preprocess::parse_nan_policy(a->nan));
    if (a->step >= 0) {
      if (static_cast<size_t>(a->step) >= in.steps)
        throw InputError(a->input + ": --time " + std::to_string(a->step) + " out of range (0.." + std::to_string(in.steps - 1) + ")");
      // Present the chosen step as a one-step series.
      const size_t only = static_cast<size_t>(a->step);
      auto read = in.read;
      in.read = [read, only](size_t, size_t f) { return read(only, f); };
      in.steps = 1;
    }
    const auto grid = unwrap(preprocess::plan(in, popt));
    namespace fs = std::filesystem;
    const fs::path out(a->out);
    const std::string ext = out.extension().string();
    if (ext != ".raw" && ext != ".nrrd" && ext != ".vti" && ext != ".vtr")
      throw InputError(a->out + ": unknown output type \"" + ext + "\", expected .raw, .nrrd, .vti or .vtr");
    auto step_path = [&](size_t s) {
      if (in.steps == 1) return out;
      char suffix[32];
      std::snprintf(suffix, sizeof suffix, "_%04zu", s);
      return out.parent_path() / (out.stem().string() + suffix + ext);
    };
    // Features of one step are gathered (one volume each), then written together.
    std::vector<formats::FieldData> volumes(popt.features.size());
    Progress p("features", static_cast<double>(in.steps), "steps", g.quiet);
    std::vector<std::string> written;
    size_t features_in_step = 0;
    check(preprocess::run_series(in, popt, {}, [&](const preprocess::StepFeature& sf) -> Status {
      volumes[sf.feature] = *sf.values;
      // Features arrive grouped by input field, not in feature order: write when all are in.
      if (++features_in_step < popt.features.size()) return {};
      features_in_step = 0;
      const fs::path path = step_path(sf.step);
      if (ext == ".nrrd") {
        // NRRD holds one field per file: name the files after the features.
        for (size_t f = 0; f < volumes.size(); ++f) {
          const fs::path fp = popt.features.size() == 1 ? path : path.parent_path() / (path.stem().string() + "_" + popt.features[f].name + ext);
          TVZ_TRY(formats::write_nrrd(fp.string(), grid, {popt.features[f].name, &volumes[f]}));
          written.push_back(fp.string());
        }
      } else if (ext == ".vti" || ext == ".vtr") {
        std::vector<formats::NamedField> nf;
        for (size_t f = 0; f < volumes.size(); ++f) nf.push_back({popt.features[f].name, &volumes[f]});
        TVZ_TRY(formats::write_vtk_xml(path.string(), grid, nf));
        written.push_back(path.string());
      } else {
        formats::DatasetInfo di;
        di.grid = grid;
        for (const auto& f : popt.features) di.fields.push_back({f.name, 1, "", formats::DType::f32});
        di.times = {ds->info().times[a->step >= 0 ? static_cast<size_t>(a->step) : sf.step]};
        const std::string json = fs::path(path).replace_extension(".json").string();
        auto w = formats::RawJsonWriter::create(json, di, {path.filename().string()});
        if (!w) return w.error();
        TVZ_TRY(w->write_step(0, volumes));
        TVZ_TRY(w->finish());
        written.push_back(json);
      }
      p.update(static_cast<double>(sf.step + 1));
      return {};
    }));
    p.finish();
    std::printf("wrote %zu file(s) with %s on a %s %lld x %lld x %lld grid, e.g. %s\n", written.size(), a->fields.c_str(),
                grid.rectilinear ? "rectilinear" : "uniform", static_cast<long long>(grid.dims[0]),
                static_cast<long long>(grid.dims[1]), static_cast<long long>(grid.dims[2]), written.front().c_str());
  });
}

}  // namespace tvz::cli
