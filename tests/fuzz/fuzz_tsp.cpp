// Fuzz target: hostile bytes as a TSP archive, past the container checks: every checksum is
// recomputed first (reseal_archive.hpp), so mutations of tables and payloads get through. For
// archives that open, builds the time tree, reconstructs blocks through their parent chains (own, residual,
// same, absent modes as the tables claim them) at the coarsest and the full level, and runs the
// traversal at the first and last step with zero and non-zero tolerances. Must never crash,
// hang or allocate without bound; reconstructed blocks must have exactly level³ samples.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "archive/archive.hpp"
#include "archive/tsp.hpp"
#include "reseal_archive.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::vector<uint8_t> bytes(data, data + size);
  tvz::fuzz::reseal_archive(bytes);
  auto r = tvz::archive::ArchiveReader::open_memory(std::move(bytes));
  if (!r.ok()) return 0;
  auto& a = **r;
  const auto& l = a.layout();
  // The series length as a caller would take it (the metadata's times); from the node spans
  // here, capped so the tree's per-step tables stay small.
  uint64_t steps = 0;
  for (const auto& n : a.nodes()) steps = std::max<uint64_t>(steps, uint64_t{n.last_step} + 1);
  if (steps == 0 || steps > 4096) return 0;
  int64_t budget = 512;  // reconstructions per input (each may walk a chain of decodes)
  for (size_t n = 0; n < a.nodes().size() && budget > 0; ++n)
    for (int f = 0; f < l.fields && budget > 0; ++f)
      for (int64_t b = 0; b < l.block_count() && budget > 0; ++b, --budget)
        for (int level : {1, l.block_size}) {
          auto v = tvz::archive::reconstruct_block(a, n, f, b, level);
          if (v.ok() && v->size() != static_cast<size_t>(level) * static_cast<size_t>(level) * static_cast<size_t>(level))
            __builtin_trap();
        }
  auto tree = tvz::archive::TspTree::make(a, static_cast<size_t>(steps));
  if (!tree.ok()) return 0;
  std::vector<int> fields;
  for (int f = 0; f < l.fields; ++f) fields.push_back(f);
  for (uint32_t t : {uint32_t{0}, static_cast<uint32_t>(steps - 1)})
    for (double tau : {0.0, 1e-3, 1e30}) {
      const std::vector<double> taus(fields.size(), tau);
      auto picks = tree->select(t, fields, taus, taus);
      if (!picks.ok()) continue;
      for (const auto& p : *picks)
        if (p.valid_first > t || p.valid_last < t || p.time_node >= a.nodes().size()) __builtin_trap();
    }
  return 0;
}
