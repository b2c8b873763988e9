// Fuzz target: hostile bytes as a .tvz archive with its metadata, through what opening an
// archive for viewing does before any pixel: the metadata schema (archive::read_info), the
// statistics that place presets (playback::archive_field_statistics, render::place_preset) and
// frame planning (playback::plan_frame: leaf lookup, TSP time nodes with τt, the traversal with
// τs and τt (archive::select_blocks) and its level caps, TF-based LOD under
// a budget, per-level bytes along the parent chains; playback::frame_reads). Checksums are
// recomputed first (reseal_archive.hpp) so mutations of the tables and the metadata get through.
// Must never crash, hang or allocate without bound; a plan must name only levels 0 or powers of
// two up to B and only fields of the archive.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "archive/archive.hpp"
#include "archive/info.hpp"
#include "playback/frame.hpp"
#include "render/transfer_function.hpp"
#include "reseal_archive.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace tvz;
  std::vector<uint8_t> bytes(data, data + size);
  fuzz::reseal_archive(bytes);
  auto r = archive::ArchiveReader::open_memory(std::move(bytes));
  if (!r.ok()) return 0;
  auto& reader = **r;
  auto info = archive::read_info(reader, "fuzz.tvz");
  if (!info.ok()) return 0;
  const auto& l = reader.layout();
  if (l.block_count() > 4096 || info->times.size() > 4096) return 0;  // keep one input fast
  for (int f = 0; f < l.fields; ++f) {
    const auto stats = playback::archive_field_statistics(reader, *info, f);
    (void)render::place_preset("vortex", render::FieldKind::lambda2, stats, "f");
  }
  playback::FrameSettings s;
  for (int f = 0; f < std::min(l.fields, 2); ++f) {
    const auto& af = info->fields[static_cast<size_t>(f)];
    auto tf = render::TransferFunction::make({{af.lo, {0, 0, 0, 0}}, {af.hi, {1, 1, 1, 1}}});
    if (!tf.ok()) return 0;
    s.fields.push_back({f, af.name, "fuzz", *tf});
  }
  const size_t steps = info->times.size();
  for (size_t step : {size_t{0}, steps - 1})
    for (double tau_t : {0.0, 0.05})
      for (double tau_s : {0.0, 0.05})
        for (uint64_t budget : {UINT64_MAX, uint64_t{4096}}) {
          s.tau_t = tau_t;
          s.tau_s = tau_s;
          s.budget_bytes = budget;
          playback::FrameReport rep;
          auto plan = playback::plan_frame(reader, *info, step, s, rep);
          if (!plan.ok()) continue;
          if (plan->load_sel.level.size() != static_cast<size_t>(l.block_count())) __builtin_trap();
          for (int level : plan->load_sel.level)
            if (level != 0 && (level > l.block_size || (level & (level - 1)) != 0)) __builtin_trap();
          for (int f : plan->load_fields)
            if (f < 0 || f >= l.fields) __builtin_trap();
          for (size_t n : plan->block_nodes)
            if (n >= reader.nodes().size()) __builtin_trap();
          auto reads = playback::frame_reads(reader, *plan, rep.node);
          if (reads.ok())
            for (const auto& ref : *reads)
              if (ref.node >= reader.nodes().size() || ref.field < 0 || ref.field >= l.fields) __builtin_trap();
        }
  return 0;
}
