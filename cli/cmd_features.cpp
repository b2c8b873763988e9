// tvz features INPUT -o OUT.{raw,nrrd,vti} --fields ...: the feature volumes as float32 files
// users can open in ParaView or teem, without compression. One step in memory at a time; a
// series writes one file per step (OUT_0000.ext, ...) unless --time picks one, and keeps the
// input's time values where the format can: .raw gets one descriptor OUT.json for the whole
// series (so tvz reads it back as a series), .vti/.vtr a ParaView collection OUT.pvd.
#include <cstdio>
#include <filesystem>
#include <optional>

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
    auto ds = open_input(a->input);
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
    auto nrrd_path = [&](size_t s, size_t f) {
      const fs::path path = step_path(s);
      return popt.features.size() == 1 ? path : path.parent_path() / (path.stem().string() + "_" + popt.features[f].name + ext);
    };
    const std::string raw_json = fs::path(out).replace_extension(".json").string();
    const std::string pvd = fs::path(out).replace_extension(".pvd").string();
    // Outputs next to the input (e.g. -o dataset.raw beside tvz synth's dataset.json and its
    // dataset_0000.raw ...) must not overwrite the input's files while it is being read.
    {
      std::vector<fs::path> outputs;
      for (size_t s = 0; s < in.steps; ++s) {
        if (ext == ".nrrd")
          for (size_t f = 0; f < popt.features.size(); ++f) outputs.push_back(nrrd_path(s, f));
        else
          outputs.push_back(step_path(s));
      }
      if (ext == ".raw") outputs.push_back(raw_json);
      if (ext != ".raw" && ext != ".nrrd" && in.steps > 1) outputs.push_back(pvd);
      std::vector<std::string> inputs = ds->info().step_files;
      inputs.push_back(ds->info().path);
      for (const auto& o : outputs) {
        std::error_code ec;
        if (!fs::exists(o, ec)) continue;
        for (const auto& i : inputs)
          if (fs::equivalent(o, i, ec))
            throw InputError(o.string() + ": would overwrite a file of the input " + a->input +
                             "; choose another output name or folder");
      }
    }
    if (!out.parent_path().empty()) {
      std::error_code ec;
      fs::create_directories(out.parent_path(), ec);
      if (ec) throw InputError(out.parent_path().string() + ": cannot create the output folder: " + ec.message());
    }
    const auto& times = ds->info().times;
    auto time_of = [&](size_t s) { return times[a->step >= 0 ? static_cast<size_t>(a->step) : s]; };
    // .raw: one descriptor for every step, written at the end (a series that stops halfway
    // leaves no descriptor claiming steps that are missing).
    std::optional<formats::RawJsonWriter> raw;
    if (ext == ".raw") {
      formats::DatasetInfo di;
      di.grid = grid;
      for (const auto& f : popt.features) di.fields.push_back({f.name, 1, "", formats::DType::f32});
      std::vector<std::string> names;
      for (size_t s = 0; s < in.steps; ++s) {
        di.times.push_back(time_of(s));
        names.push_back(step_path(s).filename().string());
      }
      raw.emplace(unwrap(formats::RawJsonWriter::create(raw_json, di, std::move(names))));
    }
    // Features of one step are gathered (one volume each), then written together.
    std::vector<formats::FieldData> volumes(popt.features.size());
    Progress p("features", static_cast<double>(in.steps), "steps", g.quiet);
    std::vector<std::string> written, vtk_steps;
    std::vector<double> vtk_times;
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
          const fs::path fp = nrrd_path(sf.step, f);
          TVZ_TRY(formats::write_nrrd(fp.string(), grid, {popt.features[f].name, &volumes[f]}));
          written.push_back(fp.string());
        }
      } else if (ext == ".vti" || ext == ".vtr") {
        std::vector<formats::NamedField> nf;
        for (size_t f = 0; f < volumes.size(); ++f) nf.push_back({popt.features[f].name, &volumes[f]});
        TVZ_TRY(formats::write_vtk_xml(path.string(), grid, nf));
        written.push_back(path.string());
        vtk_steps.push_back(path.filename().string());
        vtk_times.push_back(time_of(sf.step));
      } else {
        TVZ_TRY(raw->write_step(sf.step, volumes));
        written.push_back(path.string());
      }
      p.update(static_cast<double>(sf.step + 1));
      return {};
    }));
    if (raw) {
      check(raw->finish());
      written.insert(written.begin(), raw_json);
    }
    if (in.steps > 1 && !vtk_steps.empty()) {
      check(formats::write_pvd(pvd, vtk_steps, vtk_times));
      written.insert(written.begin(), pvd);
    }
    p.finish();
    std::printf("wrote %zu file(s) with %s on a %s %lld x %lld x %lld grid, e.g. %s\n", written.size(), a->fields.c_str(),
                grid.rectilinear ? "rectilinear" : "uniform", static_cast<long long>(grid.dims[0]),
                static_cast<long long>(grid.dims[1]), static_cast<long long>(grid.dims[2]), written.front().c_str());
  });
}

}  // namespace tvz::cli
