#pragma once
// The .tvz archive container (spec: formats/FORMAT.md). It stores, for every time node, field
// and block, the block codec's progressive byte stream split into its level segments, grouped
// into checksummed chunks (Group-Of-Blocks) where the segments of one level lie together, so
// coarse levels are contiguous. The container never interprets the segment bytes: formats does
// not depend on the codec.
//
// A time node is one stored volume of a field over a span of steps: with per-step coding a node
// per step; with the TSP tree (format version 2) inner nodes hold span averages and every
// (node, field, block) is coded on its own, as a residual against its parent's decoded block,
// as "same as the parent", or is absent (BlockMode in BlockStats.flags). Version 2 adds a table
// of spatial and temporal errors per (node, field, octree node).
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::formats {

inline constexpr uint32_t kArchiveFormatVersion = 3;     // written by this build
inline constexpr uint32_t kArchiveOldestReadVersion = 1;  // readers accept 1, 2 and 3
// Version 3 may store the tables after the metadata as one zstd frame (FORMAT.md "Table
// coding"); a reader refuses a frame that claims to expand to more than this many times its own
// size plus kTableExpansionSlack, so a small hostile file cannot make it allocate without bound.
// Writers store the tables raw when the frame would exceed the bound.
inline constexpr uint64_t kTableMaxExpansion = 64;
inline constexpr uint64_t kTableExpansionSlack = uint64_t{1} << 20;
inline constexpr int kArchiveMaxLevels = 6;    // block sizes up to 32: levels 1..32
inline constexpr int kHistogramSegments = 8;   // simplified histogram segments per block

// Per block and field, readable without touching payloads (LOD selection). Values are in
// quantized sample units; the histogram is over 256 bins of the 16-bit range (bin = v >> 8),
// simplified to at most 8 piecewise-constant segments (seed thesis §3.3).
struct BlockStats {                              // 40 bytes on disk, little endian
  uint16_t min = 0;                              // 2B @0
  uint16_t max = 0;                              // 2B @2
  uint16_t mean = 0;                             // 2B @4  (rounded)
  uint16_t flags = 0;                            // 2B @6  kStatsEdge | kStatsConstant
  uint8_t segments = 0;                          // 1B @8  used segments, 0..8
  uint8_t reserved[3] = {0, 0, 0};               // 3B @9
  uint8_t segment_last_bin[kHistogramSegments]{};  // 8B @12 last bin of segment s (first: previous + 1, or min >> 8)
  uint16_t segment_fraction[kHistogramSegments]{}; // 16B @20 fraction of the block's voxels per bin in segment s, × 65535
  uint32_t reserved2 = 0;                          // 4B @36
};
inline constexpr uint16_t kStatsEdge = 1;      // block reaches past the grid: padded by clamping
inline constexpr uint16_t kStatsConstant = 2;  // min == max
// Version 2: bits 2-3 of BlockStats.flags say how the (node, field, block) is coded.
enum class BlockMode : uint8_t {
  own = 0,       // the block codec's stream of the node's samples
  residual = 1,  // stream of (samples − parent's decoded samples + 32768); decoded = clamp(parent + r − 32768)
  same = 2,      // no bytes: the parent's decoded samples stand for this node (within its tolerance)
  absent = 3,    // no bytes, not reconstructable: an inner node temporal coding did not pay for
};
// The residual rule, the one place it is written (CPU reconstruction, the TSP encoder's check,
// and GLSL through gpu::bitstream_constants_glsl()): a residual stream codes
// child − parent + kResidualOffset, and decodes to clamp(parent + r − kResidualOffset, 0, 65535).
inline constexpr int kResidualOffset = 32768;
inline constexpr uint16_t apply_residual(uint16_t parent, uint16_t r) {
  const int v = int{parent} + int{r} - kResidualOffset;
  return static_cast<uint16_t>(v < 0 ? 0 : v > 65535 ? 65535 : v);
}
inline constexpr int kStatsModeShift = 2;
inline constexpr uint16_t kStatsModeMask = 3u << kStatsModeShift;
inline BlockMode block_mode(const BlockStats& s) { return static_cast<BlockMode>((s.flags & kStatsModeMask) >> kStatsModeShift); }
inline void set_block_mode(BlockStats& s, BlockMode m) {
  s.flags = static_cast<uint16_t>((s.flags & ~kStatsModeMask) | (static_cast<uint16_t>(m) << kStatsModeShift));
}
const char* block_mode_name(BlockMode m);

// Version 2, per (time node, field, octree node) (FORMAT.md "Error table" defines them exactly).
// NaN: not measured (readers must treat it as too large); +inf: not representable (absent blocks).
struct NodeErrors {                // 16 bytes on disk
  float temporal_max_abs = NAN;    // 4B @0  max |node value − step value| over span and voxels, physical units
  float temporal_stat = NAN;       // 4B @4  mean over voxels of the RMS deviation over the span / field range
  float spatial_max_abs = NAN;     // 4B @8  max |trilinear coarse reconstruction − full node data|, physical units
  float spatial_stat = NAN;        // 4B @12 standard deviation of the node data's voxels / field range
};
inline constexpr size_t kNodeErrorsBytes = 16;
inline constexpr size_t kBlockStatsBytes = 40;

struct TimeNode {           // 32 bytes on disk
  uint32_t first_step = 0;  // 4B @0  span of steps [first_step, last_step] the node stands for
  uint32_t last_step = 0;   // 4B @4
  uint32_t parent = kNoParent;  // 4B @8  node this one is coded against, or kNoParent
  uint32_t flags = 0;       // 4B @12 0: coded on its own
  // Summaries only (traversal reads the error table). Both are relative to the field's range
  // (divided by hi − lo), and measured against this node's own data, as FORMAT.md specifies.
  float temporal_error = 0; // 4B @16 max over fields and blocks of the height-0 temporal error / (hi − lo)
  float spatial_error = 0;  // 4B @20 max over fields of the top octree nodes' spatial error / (hi − lo)
  uint64_t reserved = 0;    // 8B @24
  static constexpr uint32_t kNoParent = 0xFFFFFFFFu;
};

// Archive-wide layout, fixed at creation.
struct ArchiveLayout {
  std::array<int64_t, 3> dims{0, 0, 0};  // voxels of the uniform grid
  int block_size = 16;                   // B: 8, 16 or 32
  int group_size = 4;                    // G: a chunk holds up to G³ blocks of one node and field
  int fields = 1;
  // Derived.
  int levels() const;                                   // log2(B) + 1
  std::array<int64_t, 3> block_grid() const;            // blocks per axis (ceil(dims / B))
  int64_t block_count() const;
  std::array<int64_t, 3> group_grid() const;            // groups per axis
  int64_t group_count() const;
  // The octree over the block grid (FORMAT.md "Octree"): height 0 = the blocks, a node of height
  // h covers up to 2^h blocks per axis and stands for its blocks at level B / 2^h; heights up to
  // min(ceil(log2(max blocks per axis)), log2 B), so a large grid is a forest of top nodes.
  int octree_heights() const;                           // number of heights (≥ 1)
  std::array<int64_t, 3> octree_grid(int height) const; // nodes per axis at that height
  int64_t octree_offset(int height) const;              // index of the first node of that height
  int64_t octree_count() const;                         // O: all heights
};
Status validate_layout(const ArchiveLayout& l);

// One block's stream as the codec wrote it: the whole stream and the prefix length of every
// level (level_ends[i] bytes decode level 2^i). Segment i is [level_ends[i-1], level_ends[i]).
struct BlockPayload {
  std::vector<uint8_t> bytes;
  std::array<uint32_t, kArchiveMaxLevels> level_ends{};
  BlockStats stats;
};

// Writes an archive crash-safely: everything goes to "<path>.partial"; finish() writes the
// tables, fsyncs and atomically renames to <path>. A journal "<path>.partial.journal" records
// every completed node so an interrupted run can be resumed (ArchiveWriter::resume).
// Memory: the tables (about (4·levels + 40) bytes per block per node and field), never payloads
// beyond one chunk.
class ArchiveWriter {
 public:
  // `metadata_json` is stored verbatim (FORMAT.md lists the keys tvz writes).
  static Result<std::unique_ptr<ArchiveWriter>> create(const std::string& path, const ArchiveLayout& layout,
                                                       std::string metadata_json);
  // A writer that writes nothing: add_node and finish do all the checks and the table coding
  // create's writer does, so after finish() file_size() is the exact size the archive would
  // have. Used to compare candidate layouts (the TSP driver) without writing either.
  static Result<std::unique_ptr<ArchiveWriter>> measure(const ArchiveLayout& layout, std::string metadata_json);
  // Re-opens an interrupted run of the same layout and metadata: validates the journal and the
  // chunks it lists, truncates anything after the last complete node, and continues from there.
  // Returns bad_argument when the journal belongs to another layout/metadata.
  static Result<std::unique_ptr<ArchiveWriter>> resume(const std::string& path, const ArchiveLayout& layout,
                                                       std::string metadata_json);
  ~ArchiveWriter();

  // Nodes completed so far (after resume: how many to skip).
  size_t node_count() const { return nodes_.size(); }

  // Adds node `nodes.size()`: blocks[field][block] for every field and every block, in block order
  // (x fastest over the block grid), and errors[field][octree node] (empty: all NaN, "not
  // measured"). Writes its chunks, fsyncs, appends to the journal. bad_argument for sizes that do
  // not match the layout, a parent ≥ the node's own index or a span not inside the parent's.
  Status add_node(const TimeNode& node, const std::vector<std::vector<BlockPayload>>& blocks,
                  const std::vector<std::vector<NodeErrors>>& errors = {});

  // Replaces the metadata written at finish (e.g. to add measured errors); before finish only.
  void set_metadata(std::string metadata_json) { metadata_ = std::move(metadata_json); }
  // Writes tables and header, fsyncs, renames "<path>.partial" to path, removes the journal.
  Status finish();
  uint64_t bytes_written() const { return data_end_; }
  // Size of the finished archive (0 before finish).
  uint64_t file_size() const { return file_size_; }

 private:
  ArchiveWriter() = default;
  struct ChunkEntry {
    uint64_t offset = 0, size = 0, hash = 0;
    std::array<uint32_t, kArchiveMaxLevels> level_start{};
  };
  Status open_files(bool truncate);
  Status add_node_unchecked(const TimeNode& node, const std::vector<std::vector<BlockPayload>>& blocks,
                            const std::vector<std::vector<NodeErrors>>& errors);
  std::string path_, metadata_;
  ArchiveLayout layout_;
  int fd_ = -1, journal_fd_ = -1;
  uint64_t data_end_ = 0;
  std::vector<TimeNode> nodes_;
  std::vector<ChunkEntry> chunks_;
  std::vector<uint32_t> index_;  // per (node, field, block): levels offsets
  std::vector<BlockStats> stats_;
  std::vector<NodeErrors> errors_;  // per (node, field, octree node)
  uint64_t metadata_hash_ = 0;
  uint64_t file_size_ = 0;
  bool measuring_ = false;
  bool finished_ = false;
};

// Reads an archive: open() validates header, tables, and their checksums before anything is
// used; chunk checksums are checked when a chunk is first read (or all at once by verify()).
class ArchiveReader {
 public:
  // Errors: io, bad_magic, bad_version, truncated, corrupt (checksums, inconsistent tables),
  // out_of_range (offsets outside the file), syntax (metadata not JSON object).
  static Result<std::unique_ptr<ArchiveReader>> open(const std::string& path);
  // Same, from bytes in memory (fuzzing, tests).
  static Result<std::unique_ptr<ArchiveReader>> open_memory(std::vector<uint8_t> bytes);
  ~ArchiveReader();
  ArchiveReader(const ArchiveReader&) = delete;
  ArchiveReader& operator=(const ArchiveReader&) = delete;

  const ArchiveLayout& layout() const { return layout_; }
  const std::string& metadata_json() const { return metadata_; }
  const std::vector<TimeNode>& nodes() const { return nodes_; }
  uint64_t file_size() const { return file_size_; }
  // Bytes of the tables (metadata, nodes, chunks, index, stats) and of the header.
  uint64_t table_bytes() const { return table_bytes_; }

  const BlockStats& stats(size_t node, int field, int64_t block) const;
  // How (node, field, block) is coded (version 1 archives: always own). Unchecked indices.
  BlockMode mode(size_t node, int field, int64_t block) const { return block_mode(stats(node, field, block)); }
  // Errors of (node, field, octree node); version 1 archives: all NaN. Unchecked indices.
  const NodeErrors& errors(size_t node, int field, int64_t octree_node) const;
  uint32_t format_version() const { return version_; }

  // Byte count of the prefix for `level` (1, 2, ..., B) of one block, from the index alone.
  Result<uint64_t> level_size(size_t node, int field, int64_t block, int level) const;
  // The block's stream prefix that decodes `level`: its segments 0..level concatenated. Checks
  // the chunk's checksum the first time the chunk is touched (corrupt on mismatch).
  Result<std::vector<uint8_t>> read_block(size_t node, int field, int64_t block, int level);
  // Checks every chunk checksum.
  Status verify_all();

 private:
  ArchiveReader() = default;
  Status parse();
  Result<const uint8_t*> chunk_bytes(uint64_t chunk);
  struct Chunk {
    uint64_t offset = 0, size = 0, hash = 0;
    std::array<uint32_t, kArchiveMaxLevels> level_start{};
    bool verified = false;
  };
  // Reads n bytes at off from the open file (or the memory image); truncated past the end.
  Result<std::vector<uint8_t>> read_bytes(uint64_t off, uint64_t n) const;
  std::string path_;
  // The file stays open: chunks are read from the file whose tables were validated, even if
  // another file is later renamed over the same path.
  int fd_ = -1;
  std::vector<uint8_t> memory_;  // whole file for open_memory; tables + lazily read chunks otherwise
  bool in_memory_ = false;
  uint64_t file_size_ = 0, table_bytes_ = 0;
  ArchiveLayout layout_;
  std::string metadata_;
  std::vector<TimeNode> nodes_;
  std::vector<Chunk> chunks_;
  std::vector<uint32_t> index_;
  std::vector<BlockStats> stats_;
  std::vector<NodeErrors> errors_;
  uint32_t version_ = 0;
  std::vector<uint8_t> chunk_cache_;
  uint64_t cached_chunk_ = UINT64_MAX;
  struct SegmentRef {
    uint64_t chunk;
    uint32_t begin, end;
  };
  SegmentRef segment(size_t node, int field, int64_t block, int level_index) const;
  Status check_request(size_t node, int field, int64_t block, int level, int* level_index) const;
};

}  // namespace tvz::formats
