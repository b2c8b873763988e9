#pragma once
// What several subcommands do with a .tvz archive: read its metadata (archive/info.hpp), decode a field of a node
// at a level into physical units, and compare against reference values.
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "archive/archive.hpp"
#include "archive/info.hpp"
#include "formats/dataset.hpp"

namespace tvz::cli {

// The archive's metadata schema lives in the archive room; the subcommands name it unqualified.
using archive::ArchiveField;
using archive::ArchiveInfo;

// archive::read_info, throwing InputError (exit 1) naming the archive when a key is missing or
// has the wrong type.
ArchiveInfo read_archive_info(const archive::ArchiveReader& r, const std::string& path);

// A decoded volume: `dims` samples, x fastest, physical units, on a uniform grid.
struct DecodedVolume {
  formats::Grid grid;
  std::vector<float> values;
  uint64_t compressed_bytes = 0;  // bytes read from the archive for it
};

// Decodes field `field` of node `node` at `level` (1, 2, ..., B; B = full resolution). A coarse
// level is the point samples at stride B/level, so its grid has ceil(dims·level/B) samples with
// spacing × B/level. Blocks are reconstructed through their TSP parent chain (archive/tsp.hpp).
// Runs on all cores. Throws InputError on damaged data or a node with absent blocks.
DecodedVolume decode_volume(archive::ArchiveReader& r, const ArchiveInfo& info, size_t node, int field, int level);


}  // namespace tvz::cli
