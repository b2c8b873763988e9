// The .tvz container: round trip, O(1) level prefixes, crash safety, resume, and rejection of
// every truncated prefix and of corrupted bytes.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>

#include <xxhash.h>
#include <zstd.h>

#include "archive/archive.hpp"

namespace fs = std::filesystem;
using namespace tvz;
using namespace tvz::archive;

namespace {

struct Rng {
  uint64_t s;
  uint32_t next() {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<uint32_t>(s >> 33);
  }
};

// A fake block stream with `levels` segments of random lengths (some empty) and content that
// encodes (node, field, block, level) so misplaced bytes are detected.
BlockPayload fake_payload(Rng& rng, int levels, size_t node, int field, int64_t block) {
  BlockPayload p;
  for (int l = 0; l < levels; ++l) {
    const uint32_t n = rng.next() % 4 == 0 ? 0 : rng.next() % 40;
    for (uint32_t i = 0; i < n; ++i)
      p.bytes.push_back(static_cast<uint8_t>(node * 31 + static_cast<size_t>(field) * 17 + static_cast<size_t>(block) * 7 +
                                             static_cast<size_t>(l) * 3 + i));
    p.level_ends[static_cast<size_t>(l)] = static_cast<uint32_t>(p.bytes.size());
  }
  p.stats.min = static_cast<uint16_t>(block);
  p.stats.max = static_cast<uint16_t>(block + 1000);
  p.stats.mean = static_cast<uint16_t>(block + 500);
  p.stats.segments = 2;
  p.stats.segment_last_bin[0] = static_cast<uint8_t>(p.stats.min >> 8);
  p.stats.segment_last_bin[1] = static_cast<uint8_t>(p.stats.max >> 8);
  p.stats.segment_fraction[1] = static_cast<uint16_t>(node);
  return p;
}

std::vector<std::vector<BlockPayload>> fake_node(Rng& rng, const ArchiveLayout& l, size_t node) {
  std::vector<std::vector<BlockPayload>> blocks(static_cast<size_t>(l.fields));
  for (int f = 0; f < l.fields; ++f)
    for (int64_t b = 0; b < l.block_count(); ++b) blocks[static_cast<size_t>(f)].push_back(fake_payload(rng, l.levels(), node, f, b));
  return blocks;
}

ArchiveLayout small_layout() {
  ArchiveLayout l;
  l.dims = {40, 17, 33};  // 3 x 2 x 3 blocks of 16: edge blocks on every axis
  l.block_size = 16;
  l.group_size = 2;       // groups of up to 2³ blocks: clipped groups on every axis
  l.fields = 2;
  return l;
}

fs::path tmp_path(const std::string& name) {
  return fs::temp_directory_path() / ("tvz_test_archive_" + std::to_string(::getpid()) + "_" + name);
}

std::vector<uint8_t> read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), {});
}

void expect_node_matches(ArchiveReader& r, const std::vector<std::vector<BlockPayload>>& want, size_t node) {
  const auto& l = r.layout();
  for (int f = 0; f < l.fields; ++f)
    for (int64_t b = 0; b < l.block_count(); ++b) {
      const auto& p = want[static_cast<size_t>(f)][static_cast<size_t>(b)];
      for (int li = 0, level = 1; li < l.levels(); ++li, level *= 2) {
        auto got = r.read_block(node, f, b, level);
        ASSERT_TRUE(got.ok()) << got.error().message;
        const std::vector<uint8_t> prefix(p.bytes.begin(), p.bytes.begin() + p.level_ends[static_cast<size_t>(li)]);
        ASSERT_EQ(*got, prefix) << "node " << node << " field " << f << " block " << b << " level " << level;
        auto size = r.level_size(node, f, b, level);
        ASSERT_TRUE(size.ok());
        EXPECT_EQ(*size, prefix.size());
      }
      EXPECT_EQ(r.stats(node, f, b).max, p.stats.max);
      EXPECT_EQ(r.stats(node, f, b).segment_fraction[1], p.stats.segment_fraction[1]);
    }
}

}  // namespace

TEST(Archive, RoundTripGivesEveryLevelPrefixOfEveryBlock) {
  const auto path = tmp_path("roundtrip.tvz");
  const auto layout = small_layout();
  Rng rng{42};
  std::vector<std::vector<std::vector<BlockPayload>>> nodes;
  {
    auto w = ArchiveWriter::create(path.string(), layout, R"({"test": true})");
    ASSERT_TRUE(w.ok()) << w.error().message;
    for (size_t n = 0; n < 3; ++n) {
      nodes.push_back(fake_node(rng, layout, n));
      TimeNode tn;
      tn.first_step = tn.last_step = static_cast<uint32_t>(n);
      ASSERT_TRUE((*w)->add_node(tn, nodes.back()).ok());
      EXPECT_FALSE(fs::exists(path)) << "the final name appears only at finish";
    }
    ASSERT_TRUE((*w)->finish().ok());
  }
  EXPECT_FALSE(fs::exists(path.string() + ".partial"));
  EXPECT_FALSE(fs::exists(path.string() + ".partial.journal"));
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ((*r)->metadata_json(), R"({"test": true})");
  ASSERT_EQ((*r)->nodes().size(), 3u);
  EXPECT_EQ((*r)->nodes()[2].first_step, 2u);
  EXPECT_EQ((*r)->layout().block_count(), 18);
  for (size_t n = 0; n < 3; ++n) expect_node_matches(**r, nodes[n], n);
  EXPECT_TRUE((*r)->verify_all().ok());
  EXPECT_EQ((*r)->read_block(3, 0, 0, 1).code(), ErrorCode::bad_argument);
  EXPECT_EQ((*r)->read_block(0, 0, 0, 3).code(), ErrorCode::bad_argument);
  EXPECT_EQ((*r)->read_block(0, 2, 0, 1).code(), ErrorCode::bad_argument);
}

TEST(Archive, CoarseLevelsOfAChunkAreContiguous) {
  const auto path = tmp_path("contiguous.tvz");
  ArchiveLayout layout = small_layout();
  layout.fields = 1;
  Rng rng{7};
  auto node = fake_node(rng, layout, 0);
  auto w = ArchiveWriter::create(path.string(), layout, "{}");
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->add_node({}, node).ok());
  ASSERT_TRUE((*w)->finish().ok());
  const auto bytes = read_bytes(path);
  // The first chunk (group 0 of the 3x2x3 block grid: blocks 0, 1, 3, 4, 6, 7, 9, 10) starts at 128 with all level-1
  // segments of its blocks back to back, in chunk order.
  std::vector<uint8_t> expect;
  for (int64_t b : {0, 1, 3, 4, 6, 7, 9, 10}) {
    const auto& p = node[0][static_cast<size_t>(b)];
    expect.insert(expect.end(), p.bytes.begin(), p.bytes.begin() + p.level_ends[0]);
  }
  ASSERT_GE(bytes.size(), 128 + expect.size());
  EXPECT_TRUE(std::equal(expect.begin(), expect.end(), bytes.begin() + 128));
}

TEST(Archive, EveryTruncatedPrefixIsRejectedWithoutCrashing) {
  const auto path = tmp_path("truncate.tvz");
  ArchiveLayout layout;
  layout.dims = {20, 9, 9};
  layout.block_size = 8;
  layout.group_size = 2;
  Rng rng{3};
  auto w = ArchiveWriter::create(path.string(), layout, R"({"k": 1})");
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->add_node({}, fake_node(rng, layout, 0)).ok());
  ASSERT_TRUE((*w)->finish().ok());
  const auto bytes = read_bytes(path);
  ASSERT_TRUE(ArchiveReader::open_memory(bytes).ok());
  for (size_t n = 0; n < bytes.size(); ++n) {
    auto r = ArchiveReader::open_memory(std::vector<uint8_t>(bytes.begin(), bytes.begin() + static_cast<ptrdiff_t>(n)));
    ASSERT_FALSE(r.ok()) << "prefix of " << n << " bytes accepted";
    EXPECT_TRUE(r.code() == ErrorCode::truncated || r.code() == ErrorCode::bad_magic) << n << ": " << r.error().message;
  }
  auto longer = bytes;
  longer.push_back(0);
  EXPECT_EQ(ArchiveReader::open_memory(longer).code(), ErrorCode::trailing);
}

TEST(Archive, FlippedBytesAreDetectedByChecksums) {
  const auto path = tmp_path("flip.tvz");
  ArchiveLayout layout;
  layout.dims = {16, 16, 16};
  layout.block_size = 8;
  layout.group_size = 2;
  Rng rng{5};
  auto w = ArchiveWriter::create(path.string(), layout, R"({"k": 1})");
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->add_node({}, fake_node(rng, layout, 0)).ok());
  ASSERT_TRUE((*w)->finish().ok());
  const auto bytes = read_bytes(path);
  for (size_t i = 0; i < bytes.size(); ++i) {
    auto b = bytes;
    b[i] ^= 0x10;
    auto r = ArchiveReader::open_memory(b);
    if (!r.ok()) continue;  // header/table damage: rejected at open
    // Payload damage: caught by the chunk checksum on first use.
    EXPECT_EQ((*r)->verify_all().code(), ErrorCode::corrupt) << "flip at " << i << " went unnoticed";
  }
  std::vector<uint8_t> v = bytes;
  v[8] = static_cast<uint8_t>(kArchiveNewestReadVersion + 1);  // a later version: refused by its number, before the checksum
  auto later = ArchiveReader::open_memory(v);
  ASSERT_FALSE(later.ok());
  EXPECT_EQ(later.error().code, ErrorCode::bad_version) << later.error().message;
}

TEST(Archive, InterruptedWriteResumesFromTheLastCompleteNode) {
  const auto path = tmp_path("resume.tvz");
  const auto layout = small_layout();
  Rng rng{11};
  std::vector<std::vector<std::vector<BlockPayload>>> nodes;
  for (size_t n = 0; n < 5; ++n) nodes.push_back(fake_node(rng, layout, n));
  {
    auto w = ArchiveWriter::create(path.string(), layout, R"({"run": 1})");
    ASSERT_TRUE(w.ok());
    for (size_t n = 0; n < 3; ++n) ASSERT_TRUE((*w)->add_node({}, nodes[n]).ok());
    // "Crash": the writer goes away without finish().
  }
  EXPECT_FALSE(fs::exists(path)) << "an interrupted run leaves nothing under the final name";
  // Simulate a torn journal record of a 4th node: garbage appended to the journal.
  {
    std::ofstream j(path.string() + ".partial.journal", std::ios::binary | std::ios::app);
    j << "TVZJ partial record";
  }
  EXPECT_EQ(ArchiveWriter::resume(path.string(), layout, R"({"run": 2})").code(), ErrorCode::bad_argument)
      << "resume with other settings is refused";
  auto w = ArchiveWriter::resume(path.string(), layout, R"({"run": 1})");
  ASSERT_TRUE(w.ok()) << w.error().message;
  EXPECT_EQ((*w)->node_count(), 3u);
  for (size_t n = 3; n < 5; ++n) ASSERT_TRUE((*w)->add_node({}, nodes[n]).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ((*r)->nodes().size(), 5u);
  for (size_t n = 0; n < 5; ++n) expect_node_matches(**r, nodes[n], n);
  EXPECT_TRUE((*r)->verify_all().ok());
}

TEST(Archive, ResumeRedoesANodeWhoseChunksAreDamaged) {
  const auto path = tmp_path("resume_damaged.tvz");
  const auto layout = small_layout();
  Rng rng{13};
  std::vector<std::vector<std::vector<BlockPayload>>> nodes;
  for (size_t n = 0; n < 3; ++n) nodes.push_back(fake_node(rng, layout, n));
  {
    auto w = ArchiveWriter::create(path.string(), layout, "{}");
    ASSERT_TRUE(w.ok());
    for (size_t n = 0; n < 2; ++n) ASSERT_TRUE((*w)->add_node({}, nodes[n]).ok());
  }
  // Damage the last byte of node 1's data (the end of the partial file).
  {
    std::fstream f(path.string() + ".partial", std::ios::binary | std::ios::in | std::ios::out);
    f.seekg(-1, std::ios::end);
    const char c = static_cast<char>(f.get() ^ 0xFF);
    f.seekp(-1, std::ios::end);
    f.put(c);
  }
  auto w = ArchiveWriter::resume(path.string(), layout, "{}");
  ASSERT_TRUE(w.ok()) << w.error().message;
  EXPECT_EQ((*w)->node_count(), 1u) << "node 1 failed its checksum and is written again";
  for (size_t n = 1; n < 3; ++n) ASSERT_TRUE((*w)->add_node({}, nodes[n]).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok());
  for (size_t n = 0; n < 3; ++n) expect_node_matches(**r, nodes[n], n);
}

TEST(Archive, RejectsBadLayoutsAndInconsistentPayloads) {
  ArchiveLayout l = small_layout();
  l.block_size = 12;
  EXPECT_EQ(ArchiveWriter::create(tmp_path("bad.tvz").string(), l, "{}").code(), ErrorCode::bad_argument);
  l = small_layout();
  auto w = ArchiveWriter::create(tmp_path("bad2.tvz").string(), l, "{}");
  ASSERT_TRUE(w.ok());
  Rng rng{1};
  auto node = fake_node(rng, l, 0);
  node[0][3].level_ends[1] = 100000;  // beyond the stream
  EXPECT_EQ((*w)->add_node({}, node).code(), ErrorCode::bad_argument);
  node.pop_back();
  EXPECT_EQ((*w)->add_node({}, node).code(), ErrorCode::bad_argument);
  EXPECT_EQ((*w)->finish().code(), ErrorCode::bad_argument) << "an archive needs at least one node";
  EXPECT_EQ(ArchiveReader::open(tmp_path("missing.tvz").string()).code(), ErrorCode::io);
  EXPECT_EQ(ArchiveReader::open_memory(std::vector<uint8_t>(200, 'x')).code(), ErrorCode::bad_magic);
}

TEST(Archive, InconsistentBlockStatisticsAndAbsurdLevelsAreRejected) {
  ArchiveLayout layout;
  layout.dims = {16, 16, 16};
  layout.block_size = 8;
  Rng rng{9};
  for (int variant = 0; variant < 4; ++variant) {
    auto node = fake_node(rng, layout, 0);
    auto& s = node[0][3].stats;
    if (variant == 0) s.segments = 200;                 // would index past the 8 histogram segments
    if (variant == 1) std::swap(s.min, s.max);          // min > max
    if (variant == 2) s.segment_last_bin[1] = 0;        // segments not increasing / not ending at max
    if (variant == 3) s.flags = 0x80;                   // unknown flag
    const auto path = tmp_path("badstats" + std::to_string(variant) + ".tvz");
    auto w = ArchiveWriter::create(path.string(), layout, "{}");
    ASSERT_TRUE(w.ok());
    ASSERT_TRUE((*w)->add_node({}, node).ok());
    ASSERT_TRUE((*w)->finish().ok());
    EXPECT_EQ(ArchiveReader::open(path.string()).code(), ErrorCode::corrupt) << "variant " << variant;
  }
  const auto path = tmp_path("levels.tvz");
  auto w = ArchiveWriter::create(path.string(), layout, "{}");
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->add_node({}, fake_node(rng, layout, 0)).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok()) << r.error().message;
  for (int level : {0, -1, 3, 16, (1 << 30) | 1, INT32_MAX, INT32_MIN}) {
    EXPECT_EQ((*r)->read_block(0, 0, 0, level).code(), ErrorCode::bad_argument) << level;
    EXPECT_EQ((*r)->level_size(0, 0, 0, level).code(), ErrorCode::bad_argument) << level;
  }
}

TEST(Archive, AnOpenReaderKeepsReadingItsFileWhenAnotherIsRenamedOverIt) {
  ArchiveLayout layout;
  layout.dims = {16, 16, 16};
  layout.block_size = 8;
  Rng rng{21};
  const auto path = tmp_path("replaced.tvz");
  auto first = fake_node(rng, layout, 0);
  {
    auto w = ArchiveWriter::create(path.string(), layout, R"({"v": 1})");
    ASSERT_TRUE(w.ok());
    ASSERT_TRUE((*w)->add_node({}, first).ok());
    ASSERT_TRUE((*w)->finish().ok());
  }
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok());
  {
    // A second conversion finishing under the same name (rename over the path).
    auto w = ArchiveWriter::create(path.string(), layout, R"({"v": 2})");
    ASSERT_TRUE(w.ok());
    ASSERT_TRUE((*w)->add_node({}, fake_node(rng, layout, 7)).ok());
    ASSERT_TRUE((*w)->finish().ok());
  }
  expect_node_matches(**r, first, 0);
  EXPECT_TRUE((*r)->verify_all().ok());
}

TEST(Archive, Version1ArchivesStillOpenWithOwnModesAndUnknownErrors) {
  // The committed fuzz corpus holds archives written by format version 1.
  const auto bytes = read_bytes(fs::path(TVZ_SOURCE_DIR) / "tests/fuzz/corpus/archive/small_b8.tvz");
  ASSERT_FALSE(bytes.empty());
  ASSERT_EQ(bytes[8], 1) << "fixture is a version-1 archive";
  auto r = ArchiveReader::open_memory(bytes);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ((*r)->format_version(), 1u);
  const auto& l = (*r)->layout();
  for (size_t n = 0; n < (*r)->nodes().size(); ++n)
    for (int64_t b = 0; b < l.block_count(); ++b) {
      EXPECT_EQ((*r)->mode(n, 0, b), BlockMode::own);
      EXPECT_TRUE(std::isnan((*r)->errors(n, 0, b).spatial_max_abs));
    }
  EXPECT_TRUE((*r)->verify_all().ok());
}

TEST(Archive, WriterRejectsIllegalTreesAndModesAndStoresErrors) {
  const auto path = tmp_path("tree.tvz");
  ArchiveLayout layout = small_layout();
  layout.fields = 1;
  Rng rng{5};
  auto w = ArchiveWriter::create(path.string(), layout, "{}");
  ASSERT_TRUE(w.ok());
  TimeNode root;
  root.first_step = 0;
  root.last_step = 1;
  std::vector<std::vector<NodeErrors>> errors(1, std::vector<NodeErrors>(static_cast<size_t>(layout.octree_count())));
  for (size_t o = 0; o < errors[0].size(); ++o) errors[0][o] = {float(o), 0.5f, 2.0f * float(o), 0.25f};
  auto node = fake_node(rng, layout, 0);
  set_block_mode(node[0][0].stats, BlockMode::residual);
  EXPECT_EQ((*w)->add_node(root, node, errors).code(), ErrorCode::bad_argument) << "residual needs a parent";
  set_block_mode(node[0][0].stats, BlockMode::own);
  ASSERT_TRUE((*w)->add_node(root, node, errors).ok());
  TimeNode child;
  child.first_step = child.last_step = 0;
  child.parent = 0;
  auto c = fake_node(rng, layout, 1);
  set_block_mode(c[0][1].stats, BlockMode::absent);
  EXPECT_EQ((*w)->add_node(child, c, errors).code(), ErrorCode::bad_argument) << "absent single-step node (and it has bytes)";
  c[0][1].bytes.clear();
  c[0][1].level_ends = {};
  EXPECT_EQ((*w)->add_node(child, c, errors).code(), ErrorCode::bad_argument) << "absent single-step node";
  set_block_mode(c[0][1].stats, BlockMode::same);
  TimeNode bad = child;
  bad.parent = 5;
  EXPECT_EQ((*w)->add_node(bad, c, errors).code(), ErrorCode::bad_argument) << "parent not yet written";
  bad = child;
  bad.last_step = 1;
  EXPECT_EQ((*w)->add_node(bad, c, errors).code(), ErrorCode::bad_argument) << "span not strictly inside the parent's";
  ASSERT_TRUE((*w)->add_node(child, c, errors).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ((*r)->format_version(), kArchiveFormatVersion);
  EXPECT_EQ((*r)->nodes()[1].parent, 0u);
  EXPECT_EQ((*r)->mode(1, 0, 1), BlockMode::same);
  EXPECT_EQ((*r)->level_size(1, 0, 1, 16).value(), 0u);
  EXPECT_EQ((*r)->errors(1, 0, 3).spatial_max_abs, 6.0f);
  EXPECT_EQ((*r)->errors(0, 0, 2).temporal_max_abs, 2.0f);
  fs::remove(path);
}

// ---- version 3: table coding (FORMAT.md "Table coding") ----

namespace {

std::vector<uint8_t> write_compressible(const fs::path& path, size_t nodes) {
  const auto layout = small_layout();
  Rng rng{21};
  auto w = ArchiveWriter::create(path.string(), layout, R"({"k": 3})");
  EXPECT_TRUE(w.ok());
  for (size_t n = 0; n < nodes; ++n) EXPECT_TRUE((*w)->add_node({}, fake_node(rng, layout, n)).ok());
  EXPECT_TRUE((*w)->finish().ok());
  return read_bytes(path);
}

uint64_t le64(const std::vector<uint8_t>& v, size_t o) {
  uint64_t x = 0;
  for (int i = 7; i >= 0; --i) x = x << 8 | v[o + static_cast<size_t>(i)];
  return x;
}
void put_le64(std::vector<uint8_t>& v, size_t o, uint64_t x) {
  for (int i = 0; i < 8; ++i) v[o + static_cast<size_t>(i)] = static_cast<uint8_t>(x >> (8 * i));
}

}  // namespace

TEST(ArchiveTables, TablesAreStoredAsOneZstdFrameAndReadBackUnchanged) {
  const auto path = tmp_path("tables.tvz");
  const auto layout = small_layout();
  const auto bytes = write_compressible(path, 6);
  ASSERT_GE(bytes.size(), 128u);
  EXPECT_EQ(bytes[39], 1) << "the writer chose the zstd table coding";
  const uint64_t nodes_off = le64(bytes, 64), tables_end = le64(bytes, 96);
  EXPECT_LT(bytes.size(), tables_end) << "the stored tables are smaller than the decoded ones";
  auto r = ArchiveReader::open(path.string());
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ((*r)->table_bytes(), bytes.size() - le64(bytes, 48) + 128) << "table_bytes counts what is stored";
  Rng rng{21};
  for (size_t n = 0; n < 6; ++n) expect_node_matches(**r, fake_node(rng, layout, n), n);
  EXPECT_TRUE((*r)->verify_all().ok());
  EXPECT_GT(tables_end, nodes_off);
  fs::remove(path);
}

TEST(ArchiveTables, MeasuringWriterGivesTheExactSizeAndWritesNothing) {
  const auto path = tmp_path("measured.tvz");
  const auto layout = small_layout();
  const auto bytes = write_compressible(path, 4);
  fs::remove(path);
  auto m = ArchiveWriter::measure(layout, R"({"k": 3})");
  ASSERT_TRUE(m.ok());
  Rng rng{21};
  for (size_t n = 0; n < 4; ++n) ASSERT_TRUE((*m)->add_node({}, fake_node(rng, layout, n)).ok());
  EXPECT_EQ((*m)->file_size(), 0u) << "no size before finish";
  ASSERT_TRUE((*m)->finish().ok());
  EXPECT_EQ((*m)->file_size(), bytes.size());
  EXPECT_FALSE(fs::exists(path)) << "a measuring writer creates no file";
  // It checks what create's writer checks.
  auto bad = ArchiveWriter::measure(layout, "{}");
  ASSERT_TRUE(bad.ok());
  EXPECT_EQ((*bad)->add_node({}, {}).code(), ErrorCode::bad_argument);
}

TEST(ArchiveTables, FramesThatLieAboutTheirSizeAreRejectedBeforeAllocating) {
  const auto path = tmp_path("lying.tvz");
  const auto layout = small_layout();
  const auto good = write_compressible(path, 3);
  fs::remove(path);
  auto reseal = [](std::vector<uint8_t>& v) {
    const uint64_t meta = le64(v, 48);
    put_le64(v, 104, XXH64(v.data() + meta, v.size() - meta, 0));
    put_le64(v, 120, XXH64(v.data(), 120, 0));
  };
  auto expect_corrupt = [&](std::vector<uint8_t> v, const std::string& what, const std::string& needle) {
    reseal(v);
    auto r = ArchiveReader::open_memory(std::move(v));
    ASSERT_FALSE(r.ok()) << what;
    EXPECT_EQ(r.error().code, ErrorCode::corrupt) << what << ": " << r.error().message;
    EXPECT_NE(r.error().message.find(needle), std::string::npos) << what << ": " << r.error().message;
  };
  const uint64_t nodes_off = le64(good, 64);
  {
    // A header that claims 2^24 time nodes with consistent offsets: the decoded tables would be
    // gigabytes, the frame is a few hundred bytes.
    auto v = good;
    const uint64_t N = uint64_t{1} << 24, F = 2, K = static_cast<uint64_t>(layout.block_count()),
                   L = static_cast<uint64_t>(layout.levels()), Q = static_cast<uint64_t>(layout.group_count()),
                   O = static_cast<uint64_t>(layout.octree_count());
    for (int i = 0; i < 4; ++i) v[44 + static_cast<size_t>(i)] = static_cast<uint8_t>(N >> (8 * i));
    const uint64_t chunks = nodes_off + 32 * N, index = chunks + 48 * N * F * Q, stats = index + 4 * N * F * K * L,
                   errors = stats + 40 * N * F * K, end = errors + 16 * N * F * O;
    put_le64(v, 72, chunks);
    put_le64(v, 80, index);
    put_le64(v, 88, stats);
    put_le64(v, 96, end);
    put_le64(v, 112, errors);
    expect_corrupt(v, "huge claimed tables", "more than a writer produces");
  }
  {
    // A frame whose content size is not the one the header implies.
    std::vector<uint8_t> raw(le64(good, 96) - nodes_off + 1, 0);
    ASSERT_EQ(ZSTD_decompress(raw.data(), raw.size() - 1, good.data() + nodes_off, good.size() - nodes_off), raw.size() - 1);
    std::vector<uint8_t> frame(ZSTD_compressBound(raw.size()));
    frame.resize(ZSTD_compress(frame.data(), frame.size(), raw.data(), raw.size(), 3));
    auto v = std::vector<uint8_t>(good.begin(), good.begin() + static_cast<ptrdiff_t>(nodes_off));
    v.insert(v.end(), frame.begin(), frame.end());
    put_le64(v, 16, v.size());
    expect_corrupt(v, "frame one byte too long", "do not state the size");
  }
  {
    auto v = good;
    v[39] = 2;
    expect_corrupt(v, "unknown table coding", "unknown table coding");
  }
}
