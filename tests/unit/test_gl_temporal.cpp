// Temporal reuse on the GPU (issue #5): gpu::VolumeRenderer::update with a per-(field, block)
// time node table (archive::temporal_block_nodes). Playing every step of a TSP series with a
// steady part uploads strictly fewer bytes at τt > 0 than at τt = 0 (the steady blocks keep
// their time-averaged brick, a cache hit), and each frame's image agrees with the CPU reference
// of the same node table within test_gl_raycast's tolerance (mean ΔE ≤ 0.5, 99th percentile ≤ 2,
// over a fixed background). Skips without a headless OpenGL 4.5 context unless TVZ_REQUIRE_GL=1.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "eval/metrics.hpp"
#include "codec/decoder.hpp"
#include "codec/encoder.hpp"
#include "archive/archive.hpp"
#include "gpu/context.hpp"
#include "gpu/shader.hpp"
#include "gpu/volume_renderer.hpp"
#include "preprocess/blocks.hpp"
#include "preprocess/tsp.hpp"
#include "render/color.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"
#include "archive/tsp.hpp"
#include "tests/support/support.hpp"

namespace tvz::gpu {
namespace {

namespace fs = std::filesystem;

constexpr float kBackground[3] = {0.15f, 0.15f, 0.2f};
constexpr std::array<int64_t, 3> kDims{32, 16, 16};  // B = 8: 4 × 2 × 2 blocks
constexpr size_t kSteps = 6;

// x < 16 nearly steady (drifting by a few codes per step: its leaves are residual blocks whose
// bytes temporal reuse at τt > 0 saves), the rest drifting: a laminar inflow beside moving
// structures.
std::vector<std::vector<uint16_t>> series() {
  const size_t voxels = static_cast<size_t>(kDims[0] * kDims[1] * kDims[2]);
  std::vector<std::vector<uint16_t>> s(kSteps, std::vector<uint16_t>(voxels));
  for (size_t t = 0; t < kSteps; ++t)
    for (int64_t z = 0; z < kDims[2]; ++z)
      for (int64_t y = 0; y < kDims[1]; ++y)
        for (int64_t x = 0; x < kDims[0]; ++x) {
          const double tt = x < 16 ? 0.05 * static_cast<double>(t) : static_cast<double>(t);
          const double v = 30000 + 14000 * std::sin(0.23 * static_cast<double>(x) + 0.04 * tt) * std::cos(0.19 * static_cast<double>(y)) +
                           7000 * std::sin(0.31 * static_cast<double>(z) + 0.02 * tt);
          s[t][static_cast<size_t>((z * kDims[1] + y) * kDims[0] + x)] = static_cast<uint16_t>(std::clamp<long>(std::lround(v), 0, 65535));
        }
  return s;
}

// A second field: steady except for the slab y >= 8, which drifts faster than field 0 (so its
// blocks are coded on their own, residual or same at other nodes than field 0's).
std::vector<std::vector<uint16_t>> series2() {
  const size_t voxels = static_cast<size_t>(kDims[0] * kDims[1] * kDims[2]);
  std::vector<std::vector<uint16_t>> s(kSteps, std::vector<uint16_t>(voxels));
  for (size_t t = 0; t < kSteps; ++t)
    for (int64_t z = 0; z < kDims[2]; ++z)
      for (int64_t y = 0; y < kDims[1]; ++y)
        for (int64_t x = 0; x < kDims[0]; ++x) {
          const double tt = y < 8 ? 0.0 : static_cast<double>(t);
          const double v = 33000 + 20000 * std::cos(0.17 * static_cast<double>(x + y) + 0.09 * tt) * std::sin(0.27 * static_cast<double>(z) + 0.05 * tt);
          s[t][static_cast<size_t>((z * kDims[1] + y) * kDims[0] + x)] = static_cast<uint16_t>(std::clamp<long>(std::lround(v), 0, 65535));
        }
  return s;
}

// The series through the TSP driver (Δ = 1, range 65535, codec tolerance q); with two fields,
// series() and series2().
std::unique_ptr<archive::ArchiveReader> tsp_archive(uint32_t q, int fields = 1) {
  const std::vector<std::vector<uint16_t>> per_field[2] = {series(), fields > 1 ? series2() : std::vector<std::vector<uint16_t>>{}};
  archive::ArchiveLayout layout;
  layout.dims = kDims;
  layout.block_size = 8;
  layout.group_size = 2;
  layout.fields = fields;
  preprocess::TemporalArchiveOptions o;
  o.steps = kSteps;
  preprocess::BlockCodec c;
  c.encode = [](const uint16_t* samples, uint32_t tol, std::vector<uint8_t>& out, std::array<uint32_t, archive::kArchiveMaxLevels>& ends) -> Status {
    codec::LevelOffsets lo;
    TVZ_TRY(codec::encode_block(samples, 8, tol, out, &lo));
    for (int l = 0; l < lo.count; ++l) ends[static_cast<size_t>(l)] = lo.end[static_cast<size_t>(l)];
    return Status{};
  };
  c.decode = [](const uint8_t* d, size_t n, uint16_t* out) { return codec::decode_block(d, n, 8, 8, out); };
  for (int f = 0; f < fields; ++f) o.fields.push_back({q, 1.0, 65535.0, c});
  const auto bg = layout.block_grid();
  o.read = [&](int f, int64_t b, uint16_t* out, std::array<int, 3>* extent) -> Status {
    const auto& s = per_field[f];
    for (size_t t = 0; t < kSteps; ++t)
      *extent = preprocess::extract_block(s[t].data(), kDims, 8, b % bg[0], b / bg[0] % bg[1], b / (bg[0] * bg[1]), out + t * 512);
    return {};
  };
  o.metadata = [](const preprocess::TemporalSummary&) { return std::string("{}"); };
  const std::string path = (fs::temp_directory_path() / ("tvz_test_gl_temporal_" + std::to_string(::getpid()) + ".tvz")).string();
  auto sum = preprocess::write_temporal_archive(path, layout, o);
  EXPECT_TRUE(sum.ok()) << (sum.ok() ? "" : sum.error().message);
  if (!sum.ok()) return nullptr;
  EXPECT_TRUE(sum->tsp) << "a half-steady series pays for the TSP layout";
  auto r = archive::ArchiveReader::open(path);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  fs::remove(path);  // the reader keeps the file open
  return r.ok() ? std::move(r).value() : nullptr;
}

// test_gl_raycast's comparison: CIE76 ΔE over the background (eval::ImageDeltaE), mean ≤ 0.5 and p99 ≤ 2.
void expect_images_agree(const formats::ImageRGBA& actual, const formats::ImageRGBA& expected, const std::string& name) {
  ASSERT_EQ(actual.width, expected.width);
  ASSERT_EQ(actual.height, expected.height);
  eval::ImageDeltaE de({kBackground[0], kBackground[1], kBackground[2]});
  ASSERT_TRUE(de.add(actual, expected));
  const size_t n = de.pixels();
  size_t covered = 0;
  for (size_t i = 0; i < n; ++i) covered += expected.pixels[4 * i + 3] > 0.02f;
  EXPECT_GE(static_cast<double>(covered) / static_cast<double>(n), 0.1) << name << ": the scene must show something";
  EXPECT_LE(de.mean(), 0.5) << name;
  EXPECT_LE(de.quantile(0.99), 2.0) << name;
  std::printf("[ image    ] %-22s mean ΔE %.4f  p99 %.4f  max %.3f\n", name.c_str(), de.mean(), de.quantile(0.99), de.max());
}

render::TransferFunction ramp() {
  return render::TransferFunction::make({{0.0, {0.0f, 0.0f, 0.0f, 0.0f}},
                                         {20000.0, {0.2f, 0.4f, 0.9f, 0.05f}},
                                         {35000.0, {0.9f, 0.6f, 0.2f, 0.3f}},
                                         {65535.0, {1.0f, 1.0f, 0.9f, 0.7f}}})
      .value();
}

render::Camera camera() {
  render::Camera c;
  c.target = {15.5, 7.5, 7.5};
  c.eye = {15.5 + 28, 7.5 + 14, 7.5 + 50};
  c.fov_y_degrees = 40;
  c.width = 64;
  c.height = 48;
  return c;
}

class GlTemporal : public ::testing::Test {
 protected:
  void SetUp() override {
    auto ctx = Context::create_headless();
    TVZ_SKIP_OR_FAIL_WITHOUT_GL(ctx);
    ctx_ = std::move(ctx).value();
    shaders_ = std::make_unique<ShaderCache>();
  }
  void TearDown() override {
    shaders_.reset();
    ctx_.reset();
  }
  std::unique_ptr<VolumeRenderer> make_renderer() {
    VolumeRendererOptions o;
    o.cache_bytes = uint64_t{16} << 20;
    auto r = VolumeRenderer::create(*shaders_, o);
    EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
    return r.ok() ? std::move(r).value() : nullptr;
  }
  std::unique_ptr<Context> ctx_;
  std::unique_ptr<ShaderCache> shaders_;
};

TEST_F(GlTemporal, PlayingASeriesWithASteadyPartUploadsFewerBytesAtPositiveTauAndImagesMatchTheCpuReference) {
  auto reader = tsp_archive(7);
  ASSERT_TRUE(reader);
  auto tree = archive::TspTree::make(*reader, kSteps);
  ASSERT_TRUE(tree.ok()) << tree.error().message;
  const int64_t nb = reader->layout().block_count();
  render::LodSelection lod;
  for (int64_t b = 0; b < nb; ++b) lod.level.push_back(b % 5 == 3 ? 2 : 8);  // some coarse bricks too
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}};
  const auto tf = ramp();
  render::RenderScene scene;
  scene.tf[0] = &tf;
  scene.lighting.enabled = true;
  uint64_t uploaded[2] = {0, 0};
  int64_t hits[2] = {0, 0}, inner = 0;
  const double taus[2] = {0.0, 2e-3 * 65535.0};
  for (int k = 0; k < 2; ++k) {
    auto gpu = make_renderer();
    ASSERT_TRUE(gpu);
    for (uint32_t t = 0; t < kSteps; ++t) {
      auto table = archive::temporal_block_nodes(*reader, *tree, t, {0}, {taus[k]});
      ASSERT_TRUE(table.ok()) << table.error().message;
      if (k == 1) inner += table->inner;
      UpdateStats up;
      auto st = gpu->update(*reader, tree->leaf_for_step(t), {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &up, &table->node);
      ASSERT_TRUE(st.ok()) << st.message();
      uploaded[k] += up.bytes_uploaded;
      hits[k] += up.cache_hits;
      if (k == 0 && t > 0) continue;  // one τ = 0 frame is compared; test_gl_raycast covers that path
      auto cpu = render::load_multires_volume(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &table->node);
      ASSERT_TRUE(cpu.ok()) << cpu.error().message;
      auto expected = render::raycast(*cpu, camera(), scene, {});
      auto actual = gpu->render(camera(), scene, {});
      ASSERT_TRUE(expected.ok() && actual.ok()) << (expected.ok() ? actual.error().message : expected.error().message);
      expect_images_agree(*actual, *expected, "tau" + std::to_string(k) + "_step" + std::to_string(t));
    }
  }
  std::printf("[ upload   ] tau 0: %llu bytes, %lld hits; tau 2e-3: %llu bytes, %lld hits, %lld bricks from inner nodes\n",
              static_cast<unsigned long long>(uploaded[0]), static_cast<long long>(hits[0]), static_cast<unsigned long long>(uploaded[1]),
              static_cast<long long>(hits[1]), static_cast<long long>(inner));
  EXPECT_GT(inner, 0);
  EXPECT_LT(uploaded[1], uploaded[0]) << "reused bricks are not uploaded again";
  EXPECT_GT(hits[1], hits[0]);
}

// The compressed bytes one frame needs, counted from the archive's tables alone (not by the
// renderer): for every needed brick (level >= 2; level 1 is the block mean from the statistics)
// every link of its TSP chain that holds bytes (own, residual; "same" holds none) at the
// brick's level, unless an earlier frame already brought that link in (`resident`, updated).
// Returns the sum of ArchiveReader::level_size over those links.
uint64_t compressed_bytes_needed(const archive::ArchiveReader& reader, const std::vector<int>& fields, const render::LodSelection& lod,
                                 const std::vector<size_t>& node_table, std::set<std::array<int64_t, 4>>& resident) {
  const int64_t nb = reader.layout().block_count();
  uint64_t bytes = 0;
  for (size_t i = 0; i < fields.size(); ++i)
    for (int64_t b = 0; b < nb; ++b) {
      const int level = lod.level[static_cast<size_t>(b)];
      if (level < 2) continue;
      for (size_t n = node_table[i * static_cast<size_t>(nb) + static_cast<size_t>(b)];;) {
        const auto m = reader.mode(n, fields[i], b);
        EXPECT_NE(m, archive::BlockMode::absent);
        if (m == archive::BlockMode::absent) break;
        if (m != archive::BlockMode::same && resident.insert({static_cast<int64_t>(n), fields[i], b, level}).second)
          bytes += reader.level_size(n, fields[i], b, level).value();
        if (m == archive::BlockMode::own) break;
        n = reader.nodes()[n].parent;
      }
    }
  return bytes;
}

TEST_F(GlTemporal, PlayingATspSeriesUploadsAtMostATenthMoreThanTheCompressedBytesItNeeds) {
  auto reader = tsp_archive(7, 2);
  ASSERT_TRUE(reader);
  auto tree = archive::TspTree::make(*reader, kSteps);
  ASSERT_TRUE(tree.ok()) << tree.error().message;
  const int64_t nb = reader->layout().block_count();
  render::LodSelection lod;
  for (int64_t b = 0; b < nb; ++b) lod.level.push_back(b % 7 == 3 ? 1 : b % 5 == 2 ? 2 : b % 3 == 1 ? 4 : 8);
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}, {0.0, 65535.0, 16}};
  const std::vector<int> fields{0, 1};
  for (double tau : {0.0, 2e-3 * 65535.0}) {
    auto gpu = make_renderer();
    ASSERT_TRUE(gpu);
    std::set<std::array<int64_t, 4>> resident;
    uint64_t uploaded = 0, needed = 0;
    int64_t kinds[4] = {0, 0, 0, 0};
    for (uint32_t t = 0; t < kSteps; ++t) {
      auto table = archive::temporal_block_nodes(*reader, *tree, t, fields, {tau, tau});
      ASSERT_TRUE(table.ok()) << table.error().message;
      UpdateStats up;
      auto st = gpu->update(*reader, tree->leaf_for_step(t), fields, maps, {0, 0, 0}, {1, 1, 1}, lod, &up, &table->node);
      ASSERT_TRUE(st.ok()) << st.message();
      ASSERT_EQ(up.evictions, 0) << "the cache holds the whole series";
      const uint64_t need = compressed_bytes_needed(*reader, fields, lod, table->node, resident);
      const uint64_t payload = up.bytes_payload;
      EXPECT_EQ(up.bytes_uploaded, payload + static_cast<uint64_t>(up.blocks_from_stats) * sizeof(uint16_t))
          << "bricks get compressed prefixes and level-1 texels, no decoded samples";
      EXPECT_EQ(up.bricks.own + up.bricks.residual + up.bricks.same + up.bricks.mean, up.bricks_needed);
      kinds[0] += up.bricks.own;
      kinds[1] += up.bricks.residual;
      kinds[2] += up.bricks.same;
      kinds[3] += up.bricks.mean;
      std::printf("[ upload   ] tau %.3g step %u: %llu bytes uploaded (+%lld mean texels), %llu compressed bytes needed: %.3fx\n", tau, t,
                  static_cast<unsigned long long>(payload), static_cast<long long>(up.blocks_from_stats),
                  static_cast<unsigned long long>(need), need ? static_cast<double>(payload) / static_cast<double>(need) : 0.0);
      uploaded += payload;
      needed += need;
      EXPECT_LE(static_cast<double>(payload), 1.1 * static_cast<double>(need)) << "tau " << tau << " step " << t;
    }
    std::printf("[ upload   ] tau %.3g, all steps: %llu bytes uploaded, %llu compressed bytes needed: %.3fx\n", tau,
                static_cast<unsigned long long>(uploaded), static_cast<unsigned long long>(needed),
                static_cast<double>(uploaded) / static_cast<double>(needed));
    std::printf("[ bricks   ] tau %.3g: own %lld, residual %lld, same %lld, mean %lld\n", tau, static_cast<long long>(kinds[0]),
                static_cast<long long>(kinds[1]), static_cast<long long>(kinds[2]), static_cast<long long>(kinds[3]));
    EXPECT_GT(needed, 0u);
    if (tau == 0) {
      for (int64_t k : kinds) EXPECT_GT(k, 0) << "the series shows bricks of every kind at τt = 0";
    }
  }
}

// Every brick of every node, field, block and level 2..B that the archive can reconstruct, as
// VolumeRenderer::update leaves it in the atlas, equals archive::reconstruct_block bit for bit:
// own blocks, residual chains (residual of residual of own) and "same" blocks, with one renderer
// playing through every node (chain links cached and reused across frames), and again with a
// cache too small for the series (evictions between frames). Nodes whose block is absent fail
// the update with corrupt, as the CPU reconstruction does.
TEST_F(GlTemporal, EveryBrickOfEveryNodeFieldBlockAndLevelIsTheCpuReconstructionBitForBit) {
  for (uint32_t q : {0u, 7u}) {
    auto reader = tsp_archive(q, 2);
    ASSERT_TRUE(reader);
    const auto& layout = reader->layout();
    const int64_t nb = layout.block_count();
    const size_t nodes = reader->nodes().size();
    const std::vector<int> fields{0, 1};
    const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}, {0.0, 65535.0, 16}};
    int64_t chains_of_three = 0, same = 0, absent = 0, compared = 0;
    for (uint64_t cache_bytes : {uint64_t{16} << 20, uint64_t{160} * 1024}) {
      VolumeRendererOptions o;
      o.cache_bytes = cache_bytes;
      auto made = VolumeRenderer::create(*shaders_, o);
      ASSERT_TRUE(made.ok()) << made.error().message;
      auto gpu = std::move(made).value();
      int64_t evictions = 0;
      for (int level = 2; level <= layout.block_size; level *= 2)
        for (size_t n = 0; n < nodes; ++n) {
          // Blocks node n cannot show (absent in their chain) show node n's first leaf instead.
          std::vector<size_t> table(fields.size() * static_cast<size_t>(nb), n);
          bool any_absent = false;
          for (size_t i = 0; i < fields.size(); ++i)
            for (int64_t b = 0; b < nb; ++b) {
              auto chain = archive::coded_chain(*reader, n, fields[i], b);
              if (chain.ok()) {
                if (cache_bytes > (uint64_t{1} << 20) && level == 2) {
                  chains_of_three += chain->size() >= 3;
                  same += reader->mode(n, fields[i], b) == archive::BlockMode::same;
                }
                continue;
              }
              EXPECT_EQ(chain.error().code, ErrorCode::corrupt);
              any_absent = true;
              absent += cache_bytes > (uint64_t{1} << 20) && level == 2;
              size_t leaf = 0;
              for (size_t k = 0; k < nodes; ++k)
                if (reader->nodes()[k].first_step == reader->nodes()[n].first_step && reader->nodes()[k].last_step == reader->nodes()[k].first_step)
                  leaf = k;
              table[i * static_cast<size_t>(nb) + static_cast<size_t>(b)] = leaf;
            }
          render::LodSelection lod;
          lod.level.assign(static_cast<size_t>(nb), level);
          if (any_absent) {
            const Status bad = gpu->update(*reader, n, fields, maps, {0, 0, 0}, {1, 1, 1}, lod);
            EXPECT_EQ(bad.code(), ErrorCode::corrupt) << "node " << n << ": " << bad.message();
          }
          UpdateStats up;
          const Status st = gpu->update(*reader, n, fields, maps, {0, 0, 0}, {1, 1, 1}, lod, &up, &table);
          ASSERT_TRUE(st.ok()) << "node " << n << " level " << level << ": " << st.message();
          evictions += up.evictions;
          for (size_t i = 0; i < fields.size(); ++i)
            for (int64_t b = 0; b < nb; ++b) {
              const size_t shown = table[i * static_cast<size_t>(nb) + static_cast<size_t>(b)];
              auto want = archive::reconstruct_block(*reader, shown, fields[i], b, level);
              ASSERT_TRUE(want.ok()) << want.error().message;
              auto got = gpu->brick_samples(i, b);
              ASSERT_TRUE(got.ok()) << got.error().message;
              ASSERT_EQ(*got, *want) << "q " << q << " node " << shown << " field " << fields[i] << " block " << b << " level " << level
                                     << " (" << archive::block_mode_name(reader->mode(shown, fields[i], b)) << ")";
              ++compared;
            }
        }
      if (cache_bytes < (uint64_t{1} << 20)) {
        EXPECT_GT(evictions, 0) << "the small cache must evict between frames";
      }
    }
    std::printf("[ bricks   ] q %u: %lld bricks compared; at level 2: %lld chains of 3+ links, %lld same, %lld absent\n", q,
                static_cast<long long>(compared), static_cast<long long>(chains_of_three), static_cast<long long>(same),
                static_cast<long long>(absent));
    EXPECT_GT(chains_of_three, 0) << "residual of residual of own must occur";
    EXPECT_GT(same, 0);
  }
}

// A two-node archive (node 1 coded against node 0) whose streams pass the container's checks
// but are damaged as codec streams: block b of node 1 is residual with damage b (0 intact, 1
// truncated, 2 last byte flipped, 3 version 3 (unknown), 4 random segments, 5 intact over a damaged
// parent, 6 "same", 7 intact).
std::unique_ptr<archive::ArchiveReader> damaged_residual_archive() {
  archive::ArchiveLayout layout;
  layout.dims = {32, 16, 8};
  layout.block_size = 8;
  layout.group_size = 2;
  layout.fields = 1;
  const std::string path = (fs::temp_directory_path() / ("tvz_test_gl_temporal_damaged_" + std::to_string(::getpid()) + ".tvz")).string();
  auto w = archive::ArchiveWriter::create(path, layout, "{}");
  EXPECT_TRUE(w.ok()) << w.error().message;
  if (!w.ok()) return nullptr;
  const auto s0 = series(), s1 = series2();
  std::mt19937 rng(31);
  const auto bg = layout.block_grid();
  std::vector<std::vector<archive::BlockPayload>> n0(1), n1(1);
  const auto encode = [](const std::vector<uint16_t>& v, archive::BlockPayload& p) {
    codec::LevelOffsets lo;
    EXPECT_TRUE(codec::encode_block(v.data(), 8, 3, p.bytes, &lo).ok());
    for (int l = 0; l < lo.count; ++l) p.level_ends[static_cast<size_t>(l)] = lo.end[static_cast<size_t>(l)];
  };
  for (int64_t b = 0; b < layout.block_count(); ++b) {
    std::vector<uint16_t> a(512), c(512), r(512);
    const auto ext = preprocess::extract_block(s0[0].data(), kDims, 8, b % bg[0], b / bg[0] % bg[1], b / (bg[0] * bg[1]), a.data());
    preprocess::extract_block(s1[3].data(), kDims, 8, b % bg[0], b / bg[0] % bg[1], b / (bg[0] * bg[1]), c.data());
    for (size_t i = 0; i < 512; ++i) r[i] = static_cast<uint16_t>(std::clamp(int{c[i]} - int{a[i]} + archive::kResidualOffset, 0, 65535));
    archive::BlockPayload p0, p1;
    encode(a, p0);
    p0.stats = preprocess::block_stats(a.data(), 8, ext);
    if (b == 5) p0.bytes[p0.bytes.size() - 1] ^= 0x80;  // the parent's last segment damaged
    p1.stats = preprocess::block_stats(c.data(), 8, ext);
    if (b == 6) {
      archive::set_block_mode(p1.stats, archive::BlockMode::same);
    } else {
      encode(r, p1);
      archive::set_block_mode(p1.stats, archive::BlockMode::residual);
      auto& v = p1.bytes;
      if (b == 1) {
        v.resize(v.size() / 2);
        for (auto& e : p1.level_ends) e = std::min<uint32_t>(e, static_cast<uint32_t>(v.size()));
      }
      if (b == 2) v.back() ^= 0x81;
      if (b == 3) v[0] = static_cast<uint8_t>((v[0] & 7) | (3 << 3));
      if (b == 4)
        for (size_t i = 8; i < v.size(); ++i) v[i] = static_cast<uint8_t>(rng());
    }
    n0[0].push_back(std::move(p0));
    n1[0].push_back(std::move(p1));
  }
  archive::TimeNode t0, t1;
  t0.first_step = 0;
  t0.last_step = 1;
  t1.first_step = t1.last_step = 1;
  t1.parent = 0;
  EXPECT_TRUE((*w)->add_node(t0, n0).ok());
  EXPECT_TRUE((*w)->add_node(t1, n1).ok());
  EXPECT_TRUE((*w)->finish().ok());
  auto r = archive::ArchiveReader::open(path);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  fs::remove(path);
  return r.ok() ? std::move(r).value() : nullptr;
}

// Damaged residual streams (and a residual over a damaged parent) fail the update with the
// code archive::reconstruct_block reports for the same brick, leave nothing of the failed chain
// in the cache, and intact blocks still give the CPU's samples; one renderer throughout.
TEST_F(GlTemporal, DamagedResidualStreamsFailTheUpdateWithTheCpuReconstructionsCode) {
  auto reader = damaged_residual_archive();
  ASSERT_TRUE(reader);
  auto gpu = make_renderer();
  ASSERT_TRUE(gpu);
  const int64_t nb = reader->layout().block_count();
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}};
  std::map<ErrorCode, int> codes;
  for (int level : {2, 4, 8})
    for (int64_t b = 0; b < nb; ++b) {
      render::LodSelection lod;
      lod.level.assign(static_cast<size_t>(nb), 0);
      lod.level[static_cast<size_t>(b)] = level;
      auto want = archive::reconstruct_block(*reader, 1, 0, b, level);
      const Status got = gpu->update(*reader, 1, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod);
      const ErrorCode code = want.ok() ? ErrorCode::ok : want.error().code;
      ++codes[code];
      ASSERT_EQ(got.code(), code) << "block " << b << " level " << level << ": GPU " << got.message() << "; CPU "
                                  << (want.ok() ? "ok" : want.error().message);
      const render::BrickKey key{1, 0, b, static_cast<uint32_t>(level)};
      if (!want.ok()) {
        EXPECT_FALSE(gpu->cache().find(key).has_value()) << "block " << b << ": a failed brick stays cached";
        continue;
      }
      auto samples = gpu->brick_samples(0, b);
      ASSERT_TRUE(samples.ok()) << samples.error().message;
      EXPECT_EQ(*samples, *want) << "block " << b << " level " << level;
    }
  for (ErrorCode c : {ErrorCode::ok, ErrorCode::truncated, ErrorCode::corrupt, ErrorCode::bad_version})
    EXPECT_GT(codes[c], 0) << error_code_name(c) << " must occur";
}

TEST_F(GlTemporal, NodeTableOfTheWrongSizeOrNamingAMissingNodeIsRejected) {
  auto reader = tsp_archive(0);
  ASSERT_TRUE(reader);
  auto gpu = make_renderer();
  ASSERT_TRUE(gpu);
  const int64_t nb = reader->layout().block_count();
  render::LodSelection lod;
  lod.level.assign(static_cast<size_t>(nb), 8);
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}};
  std::vector<size_t> short_table(static_cast<size_t>(nb) - 1, 0), missing(static_cast<size_t>(nb), reader->nodes().size());
  EXPECT_EQ(gpu->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, nullptr, &short_table).code(), ErrorCode::bad_argument);
  EXPECT_EQ(gpu->update(*reader, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, nullptr, &missing).code(), ErrorCode::bad_argument);
}

}  // namespace
}  // namespace tvz::gpu
