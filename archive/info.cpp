#include "archive/info.hpp"

#include <cfloat>
#include <cmath>

namespace tvz::archive {

namespace {
// The rules of preprocess::Quantizer::make (the archive room sits below preprocess).
bool valid_mapping(const ArchiveField& f) {
  return std::isfinite(f.lo) && std::isfinite(f.hi) && std::fabs(f.lo) <= FLT_MAX && std::fabs(f.hi) <= FLT_MAX && f.lo <= f.hi &&
         f.bits >= 1 && f.bits <= 16 && std::isfinite(f.error_bound);
}
}  // namespace

Result<ArchiveInfo> read_info(const ArchiveReader& r, const std::string& path) {
  ArchiveInfo info;
  try {
    info.meta = nlohmann::json::parse(r.metadata_json());
    const auto& g = info.meta.at("grid");
    for (int a = 0; a < 3; ++a) {
      info.grid.dims[a] = g.at("dims").at(a).get<int64_t>();
      info.grid.origin[a] = g.at("origin").at(a).get<double>();
      info.grid.spacing[a] = g.at("spacing").at(a).get<double>();
    }
    for (const auto& f : info.meta.at("fields")) {
      ArchiveField af;
      af.name = f.at("name").get<std::string>();
      af.units = f.value("units", "");
      af.source = f.value("source", "");
      af.lo = f.at("lo").get<double>();
      af.hi = f.at("hi").get<double>();
      af.bits = f.at("bits").get<int>();
      af.sample_bits = f.value("sample_bits", 16);
      af.tolerance = f.at("tolerance").get<uint32_t>();
      af.error_bound = f.at("error_bound").get<double>();
      af.mode = f.at("mode").get<std::string>();
      // Optional keys (FORMAT.md): absent in archives of earlier tvz versions.
      af.range_kind = f.value("range_kind", "");
      af.range_spec = f.value("range_spec", "");
      if (f.contains("clipped_voxels")) af.clipped_voxels = f.at("clipped_voxels").get<int64_t>();
      if (f.contains("max_error_in_range")) af.max_error_in_range = f.at("max_error_in_range").get<double>();
      if (f.contains("max_error_all_voxels")) af.max_error_all_voxels = f.at("max_error_all_voxels").get<double>();
      info.fields.push_back(af);
    }
    info.times = info.meta.at("times").get<std::vector<double>>();
  } catch (const nlohmann::json::exception& e) {
    return Error{ErrorCode::syntax, path + ": archive metadata is not what tvz writes: " + e.what()};
  }
  if (info.grid.dims != r.layout().dims || static_cast<int>(info.fields.size()) != r.layout().fields)
    return Error{ErrorCode::corrupt, path + ": archive metadata disagrees with the header (dims or field count)"};
  if (auto s = formats::validate_grid(info.grid, path + ": metadata grid", 1); !s.ok()) return s.error();
  if (info.times.empty()) return Error{ErrorCode::corrupt, path + ": archive metadata lists no time values"};
  for (const auto& n : r.nodes())
    if (n.last_step >= info.times.size())
      return Error{ErrorCode::corrupt, path + ": a time node covers step " + std::to_string(n.last_step) + " but the metadata lists " +
                                           std::to_string(info.times.size()) + " time values"};
  for (int i = 0; i < static_cast<int>(info.fields.size()); ++i)
    if (info.fields[static_cast<size_t>(i)].sample_bits != r.sample_bits(i))
      return Error{ErrorCode::corrupt, path + ": field " + info.fields[static_cast<size_t>(i)].name + " has sample_bits " +
                                           std::to_string(info.fields[static_cast<size_t>(i)].sample_bits) +
                                           " in an archive of format version " + std::to_string(r.format_version())};
  for (const auto& f : info.fields)
    if (!valid_mapping(f))
      return Error{ErrorCode::corrupt, path + ": field " + f.name + " has an invalid quantization mapping in the metadata"};
  return info;
}

Result<size_t> node_for_step(const ArchiveReader& r, size_t step) {
  // The leaf whose span is [step, step]: per-step archives have node == step, TSP archives a
  // leaf of the time tree (coded against its parents, reconstructed by reconstruct_block).
  const auto& nodes = r.nodes();
  if (step < nodes.size() && nodes[step].first_step == step && nodes[step].last_step == step) return step;
  for (size_t n = 0; n < nodes.size(); ++n)
    if (nodes[n].first_step == step && nodes[n].last_step == step) return n;
  return Error{ErrorCode::out_of_range,
               "no stored node for step " + std::to_string(step) + " (the archive has " + std::to_string(nodes.size()) + " nodes)"};
}

}  // namespace tvz::archive
