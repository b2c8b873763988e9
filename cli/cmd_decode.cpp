// tvz decode OUT.tvz --time T --field F [--level L] -o out.{raw,nrrd,vti}: one decoded volume in
// physical units (float32), for checking with outside tools.
#include <cstdio>
#include <filesystem>

#include "cli/archive_tools.hpp"
#include "cli/common.hpp"
#include "formats/raw_json.hpp"
#include "formats/writers.hpp"

namespace tvz::cli {

void add_decode_command(CLI::App& app, GlobalOptions& /*g*/) {
  auto* cmd = app.add_subcommand("decode", "Decode one field of one time step of a .tvz archive to a float32 volume in physical units");
  struct Args {
    std::string archive, field, out;
    size_t step = 0;
    int level = 0;
    bool force = false;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("ARCHIVE", a->archive, "Archive (.tvz)")->required();
  cmd->add_option("--time", a->step, "Time step index (0-based)")->capture_default_str();
  cmd->add_option("--field", a->field, "Field name (default: the first)");
  cmd->add_option("--level", a->level, "Level 1, 2, 4, ..., B (default: B, full resolution)");
  cmd->add_option("-o,--out", a->out, "Output: .raw (with a .json descriptor beside it), .nrrd or .vti")->required();
  cmd->add_flag("--force", a->force, "Replace existing output files (the volume and, for .raw, its .json descriptor)");
  cmd->callback([a] {
    // The .json beside a .raw output is often an input's descriptor (a dataset decoded next to
    // its source): refuse to replace anything unless asked, naming the file.
    {
      std::vector<std::string> outs{a->out};
      if (std::filesystem::path(a->out).extension() == ".raw") outs.push_back(std::filesystem::path(a->out).replace_extension(".json").string());
      for (const auto& o : outs)
        if (std::filesystem::exists(o) && !a->force) throw InputError(o + ": exists; use --force to replace it");
    }
    auto reader = unwrap(archive::ArchiveReader::open(a->archive));
    const auto info = read_archive_info(*reader, a->archive);
    int field = 0;
    if (!a->field.empty()) {
      field = -1;
      for (size_t f = 0; f < info.fields.size(); ++f)
        if (info.fields[f].name == a->field) field = static_cast<int>(f);
      if (field < 0) {
        std::string names;
        for (const auto& f : info.fields) names += (names.empty() ? "" : ", ") + f.name;
        throw InputError(a->archive + ": no field \"" + a->field + "\" (fields: " + names + ")");
      }
    }
    if (a->step >= info.times.size())
      throw InputError(a->archive + ": --time " + std::to_string(a->step) + " out of range (0.." + std::to_string(info.times.size() - 1) + ")");
    const int level = a->level == 0 ? reader->layout().block_size : a->level;
    auto vol = decode_volume(*reader, info, unwrap(archive::node_for_step(*reader, a->step)), field, level);
    formats::FieldData data{1, std::move(vol.values)};
    const std::string ext = std::filesystem::path(a->out).extension().string();
    const std::string& name = info.fields[static_cast<size_t>(field)].name;
    // A missing output folder is made, as render and features do (not for an output type refused below).
    if (const auto parent = std::filesystem::path(a->out).parent_path(); !parent.empty() && (ext == ".nrrd" || ext == ".vti" || ext == ".raw")) {
      std::error_code ec;
      std::filesystem::create_directories(parent, ec);
      if (ec) throw InputError("-o " + a->out + ": cannot create the folder " + parent.string() + ": " + ec.message());
    }
    if (ext == ".nrrd") {
      check(formats::write_nrrd(a->out, vol.grid, {name, &data}));
    } else if (ext == ".vti") {
      check(formats::write_vtk_xml(a->out, vol.grid, {{name, &data}}));
    } else if (ext == ".raw") {
      formats::DatasetInfo di;
      di.grid = vol.grid;
      di.fields.push_back({name, 1, info.fields[static_cast<size_t>(field)].units, formats::DType::f32});
      di.times = {info.times[a->step]};
      const std::string json = (std::filesystem::path(a->out).replace_extension(".json")).string();
      auto w = unwrap(formats::RawJsonWriter::create(json, di, {std::filesystem::path(a->out).filename().string()}));
      check(w.write_step(0, {data}));
      check(w.finish());
    } else {
      throw InputError(a->out + ": unknown output type \"" + ext + "\", expected .raw, .nrrd or .vti");
    }
    std::printf("wrote %s: %s level %d of step %zu (t = %g), %lld x %lld x %lld float32, %s read from the archive\n", a->out.c_str(),
                name.c_str(), level, a->step, info.times[a->step], static_cast<long long>(vol.grid.dims[0]),
                static_cast<long long>(vol.grid.dims[1]), static_cast<long long>(vol.grid.dims[2]),
                format_bytes(static_cast<double>(vol.compressed_bytes)).c_str());
  });
}

}  // namespace tvz::cli
