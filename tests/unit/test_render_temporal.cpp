// Temporal reuse in rendering (archive::temporal_block_nodes and the per-(field, block) node table
// of render::load_multires_volume): on hand-made TSP series (a block constant in time, one linear
// in time, one that switches on) the selection picks the root, an inner node exactly when its
// stored temporal error fits, the leaf at τt = 0, never an absent node; per-step archives give
// the step's node; the loaded volume stays within τt of the step and renders like a volume built
// block by block from the same nodes; τt = 0 renders bit for bit like loading the step's leaf.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "codec/decoder.hpp"
#include "codec/encoder.hpp"
#include "archive/archive.hpp"
#include "preprocess/blocks.hpp"
#include "preprocess/tsp.hpp"
#include "render/lod.hpp"
#include "render/raycast.hpp"
#include "archive/tsp.hpp"
#include "tests/support/code_series.hpp"
#include "render/transfer_function.hpp"

namespace fs = std::filesystem;
using namespace tvz;

namespace {

using Series = test::CodeSeries;

fs::path tmp(const std::string& name) {
  return fs::temp_directory_path() / ("tvz_test_render_temporal_" + std::to_string(::getpid()) + "_" + name);
}

double smooth(int64_t x, int64_t y, int64_t z) {
  return 30000 + 12000 * std::sin(0.21 * static_cast<double>(x)) * std::cos(0.17 * static_cast<double>(y)) +
         6000 * std::sin(0.3 * static_cast<double>(z));
}

// 3 × 1 × 1 blocks of 8 over T steps: block 0 constant in time, block 1 rising by `slope` codes
// per step, block 2 jumping by 15000 from step `on` on.
constexpr int kSlope = 10;
Series three_blocks(size_t T, size_t on) {
  Series s;
  s.dims = {24, 8, 8};
  s.steps.assign(T, std::vector<uint16_t>(s.voxels()));
  for (size_t t = 0; t < T; ++t)
    for (int64_t z = 0; z < 8; ++z)
      for (int64_t y = 0; y < 8; ++y)
        for (int64_t x = 0; x < 24; ++x) {
          double v = smooth(x, y, z);
          if (x >= 8 && x < 16) v += kSlope * static_cast<double>(t);
          if (x >= 16 && t >= on) v += 15000;
          s.at(t, x, y, z) = static_cast<uint16_t>(std::clamp<long>(std::lround(v), 0, 65535));
        }
  return s;
}

// A larger series for the loader checks: x < steady_x steady, the rest drifting slowly.
Series drifting(std::array<int64_t, 3> dims, size_t T, double drift, int64_t steady_x) {
  Series s;
  s.dims = dims;
  s.steps.assign(T, std::vector<uint16_t>(s.voxels()));
  for (size_t t = 0; t < T; ++t)
    for (int64_t z = 0; z < dims[2]; ++z)
      for (int64_t y = 0; y < dims[1]; ++y)
        for (int64_t x = 0; x < dims[0]; ++x) {
          const double tt = x < steady_x ? 0.0 : static_cast<double>(t);
          const double v = 30000 + 14000 * std::sin(0.23 * static_cast<double>(x) + drift * tt) * std::cos(0.19 * static_cast<double>(y)) +
                           7000 * std::sin(0.31 * static_cast<double>(z) + 0.5 * drift * tt);
          s.at(t, x, y, z) = static_cast<uint16_t>(std::clamp<long>(std::lround(v), 0, 65535));
        }
  return s;
}


preprocess::TemporalSummary write(const fs::path& path, const Series& s, int B, uint32_t q, bool allow_tsp = true) {
  return test::write_code_series(path, s, B, q, allow_tsp);
}

std::unique_ptr<archive::ArchiveReader> open(const fs::path& p) {
  auto r = archive::ArchiveReader::open(p.string());
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().message);
  fs::remove(p);  // the reader keeps the file open
  return r.ok() ? std::move(r).value() : nullptr;
}

// The time tree path from the root of step t's tree down to its leaf.
std::vector<size_t> path_to(const archive::ArchiveReader& r, const archive::TspTree& tree, uint32_t t) {
  std::vector<size_t> path{tree.leaf_for_step(t)};
  while (r.nodes()[path.back()].parent != archive::TimeNode::kNoParent) path.push_back(r.nodes()[path.back()].parent);
  std::reverse(path.begin(), path.end());
  return path;
}

archive::TemporalBlockNodes pick(const archive::ArchiveReader& r, const archive::TspTree& tree, uint32_t t, double tau) {
  auto p = archive::temporal_block_nodes(r, tree, t, {0}, {tau});
  EXPECT_TRUE(p.ok()) << (p.ok() ? "" : p.error().message);
  return p.ok() ? std::move(p).value() : archive::TemporalBlockNodes{};
}

render::LodSelection full_lod(int64_t nb, int B) {
  render::LodSelection lod;
  lod.level.assign(static_cast<size_t>(nb), B);
  return lod;
}

render::TransferFunction ramp() {
  return render::TransferFunction::make({{0.0, {0.0f, 0.0f, 0.0f, 0.0f}},
                                         {20000.0, {0.2f, 0.4f, 0.9f, 0.05f}},
                                         {35000.0, {0.9f, 0.6f, 0.2f, 0.3f}},
                                         {65535.0, {1.0f, 1.0f, 0.9f, 0.7f}}})
      .value();
}

render::Camera camera_for(const std::array<int64_t, 3>& dims) {
  render::Camera c;
  const std::array<double, 3> centre{(dims[0] - 1) / 2.0, (dims[1] - 1) / 2.0, (dims[2] - 1) / 2.0};
  c.target = centre;
  c.eye = {centre[0] + 0.9 * static_cast<double>(dims[0]), centre[1] + 0.7 * static_cast<double>(dims[1]),
           centre[2] + 1.6 * static_cast<double>(dims[0])};
  c.fov_y_degrees = 40;
  c.width = 48;
  c.height = 40;
  return c;
}

}  // namespace

TEST(TemporalBlockNodes, ConstantBlockShowsTheRootAtEveryPositiveTauAndEveryBlockTheLeafAtTauZero) {
  const size_t T = 8;
  const Series s = three_blocks(T, 5);
  const auto p = tmp("three.tvz");
  ASSERT_TRUE(write(p, s, 8, 0).tsp);
  auto r = open(p);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, T);
  ASSERT_TRUE(tree.ok()) << tree.error().message;
  ASSERT_EQ(r->mode(tree->root_for_step(0), 0, 0), archive::BlockMode::own) << "the constant block is stored at its root";
  for (uint32_t t = 0; t < T; ++t) {
    const auto zero = pick(*r, *tree, t, 0.0);
    ASSERT_EQ(zero.node.size(), 3u);
    EXPECT_EQ(zero.inner, 0);
    for (size_t b = 0; b < 3; ++b) EXPECT_EQ(zero.node[b], tree->leaf_for_step(t)) << "tau 0 is the step itself, t " << t << " block " << b;
    for (double tau : {1e-6, 0.5, 3.0, 1e9}) {
      const auto nodes = pick(*r, *tree, t, tau);
      EXPECT_EQ(nodes.node[0], tree->root_for_step(t)) << "t " << t << " tau " << tau;
      EXPECT_GE(nodes.inner, 1);
    }
  }
}

TEST(TemporalBlockNodes, LinearBlockTakesTheFirstStoredNodeOnThePathWhoseTemporalErrorFitsAndKeepsItOverItsSpan) {
  const size_t T = 8;
  const Series s = three_blocks(T, 5);
  const auto p = tmp("linear.tvz");
  ASSERT_TRUE(write(p, s, 8, 0).tsp);
  auto r = open(p);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, T);
  ASSERT_TRUE(tree.ok());
  const auto& nodes = r->nodes();
  int inner_picks = 0, leaf_picks = 0;
  // Node [a, b] of the linear block holds the rounded span average, so its error is about
  // slope · (b − a) / 2: these tolerances fall between the errors of the tree's levels.
  for (double tau : {0.0, 4.0, 5.0, 12.0, 25.0, 40.0, 1e9}) {
    for (uint32_t t = 0; t < T; ++t) {
      const auto got = pick(*r, *tree, t, tau);
      const size_t n = got.node[1];
      EXPECT_NE(r->mode(n, 0, 1), archive::BlockMode::absent) << "never an absent node";
      EXPECT_TRUE(nodes[n].first_step <= t && t <= nodes[n].last_step);
      // The first stored node on the path whose error fits; the leaf when none does.
      size_t expected = tree->leaf_for_step(t);
      if (tau > 0)
        for (size_t c : path_to(*r, *tree, t)) {
          if (r->mode(c, 0, 1) != archive::BlockMode::absent && r->errors(c, 0, 1).temporal_max_abs <= tau) {
            expected = c;
            break;
          }
        }
      EXPECT_EQ(n, expected) << "tau " << tau << " t " << t;
      if (n != tree->leaf_for_step(t)) {
        EXPECT_LE(r->errors(n, 0, 1).temporal_max_abs, tau);
        EXPECT_GT(nodes[n].last_step, nodes[n].first_step);
        // An inner node's error is the closed form of a linear block (test_tsp checks the table).
        EXPECT_GE(r->errors(n, 0, 1).temporal_max_abs, kSlope * (nodes[n].last_step - nodes[n].first_step) / 2.0 - kSlope);
        ++inner_picks;
      } else {
        ++leaf_picks;
      }
      // Valid over the node's whole span: every step of it picks the same node.
      for (uint32_t u = nodes[n].first_step; u <= nodes[n].last_step; ++u) EXPECT_EQ(pick(*r, *tree, u, tau).node[1], n) << tau << " " << u;
    }
  }
  EXPECT_GT(inner_picks, 0);
  EXPECT_GT(leaf_picks, 0);
  // A tolerance below every inner node's error keeps the leaves; one above the root's takes the root.
  for (uint32_t t = 0; t < T; ++t) {
    EXPECT_EQ(pick(*r, *tree, t, 1.0).node[1], tree->leaf_for_step(t));
    if (r->mode(tree->root_for_step(t), 0, 1) != archive::BlockMode::absent) {
      EXPECT_EQ(pick(*r, *tree, t, 1e9).node[1], tree->root_for_step(t));
    }
  }
}

TEST(TemporalBlockNodes, BlockThatSwitchesOnNeverShowsANodeStraddlingTheSwitchBelowTheJump) {
  const size_t T = 8, on = 5;
  const Series s = three_blocks(T, on);
  const auto p = tmp("switch.tvz");
  ASSERT_TRUE(write(p, s, 8, 0).tsp);
  auto r = open(p);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, T);
  ASSERT_TRUE(tree.ok());
  const auto& nodes = r->nodes();
  int reused = 0;
  for (uint32_t t = 0; t < T; ++t) {
    const size_t n = pick(*r, *tree, t, 100.0).node[2];
    EXPECT_NE(r->mode(n, 0, 2), archive::BlockMode::absent);
    EXPECT_FALSE(nodes[n].first_step < on && nodes[n].last_step >= on) << "t " << t << ": node [" << nodes[n].first_step << ", "
                                                                        << nodes[n].last_step << "] straddles the switch";
    reused += nodes[n].last_step > nodes[n].first_step;
    // Above the jump the root holds for every step, if it is stored.
    const size_t root = tree->root_for_step(t);
    if (r->mode(root, 0, 2) != archive::BlockMode::absent) {
      EXPECT_EQ(pick(*r, *tree, t, 20000.0).node[2], root);
    }
  }
  EXPECT_GT(reused, 0) << "the steady stretches on either side are shown from averaged nodes";
}

TEST(TemporalBlockNodes, PerStepArchiveGivesTheStepsOwnNodeAtAnyTau) {
  const size_t T = 5;
  const Series s = three_blocks(T, 3);
  const auto p = tmp("perstep.tvz");
  write(p, s, 8, 0, false);
  auto r = open(p);
  ASSERT_TRUE(r);
  ASSERT_EQ(r->nodes().size(), T);
  auto tree = archive::TspTree::make(*r, T);
  ASSERT_TRUE(tree.ok());
  for (uint32_t t = 0; t < T; ++t)
    for (double tau : {0.0, 10.0, 1e30}) {
      const auto got = pick(*r, *tree, t, tau);
      EXPECT_EQ(got.inner, 0);
      for (size_t n : got.node) EXPECT_EQ(n, t);
    }
}

TEST(TemporalBlockNodes, UnmeasuredErrorsNeverPass) {
  // A hand-written tree without an error table (all NaN, as version-1 archives read): root [0, 1]
  // stored, both leaves "same". Even an enormous tolerance keeps the leaves.
  archive::ArchiveLayout layout;
  layout.dims = {8, 8, 8};
  layout.block_size = 8;
  layout.group_size = 1;
  layout.fields = 1;
  const auto p = tmp("nan.tvz");
  auto w = archive::ArchiveWriter::create(p.string(), layout, "{}");
  ASSERT_TRUE(w.ok()) << w.error().message;
  std::vector<uint16_t> block(512, 1234);
  archive::BlockPayload own;
  codec::LevelOffsets ends;
  ASSERT_TRUE(codec::encode_block(block.data(), 8, 0, own.bytes, &ends).ok());
  for (int i = 0; i < ends.count; ++i) own.level_ends[static_cast<size_t>(i)] = ends.end[static_cast<size_t>(i)];
  own.stats = preprocess::block_stats(block.data(), 8, {8, 8, 8});
  archive::BlockPayload same;
  same.stats = own.stats;
  archive::set_block_mode(same.stats, archive::BlockMode::same);
  archive::TimeNode root{0, 1, archive::TimeNode::kNoParent}, left{0, 0, 0}, right{1, 1, 0};
  ASSERT_TRUE((*w)->add_node(root, {{own}}).ok());
  auto added = (*w)->add_node(left, {{same}});
  ASSERT_TRUE(added.ok()) << added.message();
  ASSERT_TRUE((*w)->add_node(right, {{same}}).ok());
  ASSERT_TRUE((*w)->finish().ok());
  auto r = open(p);
  ASSERT_TRUE(r);
  ASSERT_TRUE(std::isnan(r->errors(0, 0, 0).temporal_max_abs));
  auto tree = archive::TspTree::make(*r, 2);
  ASSERT_TRUE(tree.ok()) << tree.error().message;
  for (uint32_t t = 0; t < 2; ++t) EXPECT_EQ(pick(*r, *tree, t, 1e30).node[0], tree->leaf_for_step(t));
}

TEST(TemporalBlockNodes, BadArgumentsAreRejected) {
  const Series s = three_blocks(4, 2);
  const auto p = tmp("bad.tvz");
  write(p, s, 8, 0);
  auto r = open(p);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, 4);
  ASSERT_TRUE(tree.ok());
  EXPECT_EQ(archive::temporal_block_nodes(*r, *tree, 4, {0}, {1.0}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(archive::temporal_block_nodes(*r, *tree, 0, {1}, {1.0}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(archive::temporal_block_nodes(*r, *tree, 0, {0}, {}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(archive::temporal_block_nodes(*r, *tree, 0, {0}, {-1.0}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(archive::temporal_block_nodes(*r, *tree, 0, {0}, {NAN}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(archive::temporal_block_nodes(*r, *tree, 0, {0}, {INFINITY}).code(), ErrorCode::bad_argument);
  const render::LodSelection lod = full_lod(3, 8);
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}};
  std::vector<size_t> short_table(2, 0), bad_node(3, r->nodes().size());
  EXPECT_EQ(render::load_multires_volume(*r, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &short_table).code(), ErrorCode::bad_argument);
  EXPECT_EQ(render::load_multires_volume(*r, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &bad_node).code(), ErrorCode::bad_argument);
}

TEST(TemporalLoad, TauZeroRendersBitForBitLikeLoadingTheStepsLeaf) {
  const size_t T = 5;
  const Series s = drifting({32, 16, 16}, T, 0.05, 16);
  const auto p = tmp("zero.tvz");
  ASSERT_TRUE(write(p, s, 8, 7).tsp);
  auto r = open(p);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, T);
  ASSERT_TRUE(tree.ok());
  const int64_t nb = r->layout().block_count();
  render::LodSelection lod = full_lod(nb, 8);
  lod.level[1] = 2;
  lod.level[3] = 1;
  lod.level[5] = 0;
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}};
  const auto tf = ramp();
  render::RenderScene scene;
  scene.tf[0] = &tf;
  scene.lighting.enabled = true;
  for (uint32_t t = 0; t < T; ++t) {
    const auto table = pick(*r, *tree, t, 0.0);
    const size_t leaf = tree->leaf_for_step(t);
    auto a = render::load_multires_volume(*r, leaf, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod);
    auto b = render::load_multires_volume(*r, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &table.node);
    ASSERT_TRUE(a.ok() && b.ok()) << (a.ok() ? b.error().message : a.error().message);
    auto ia = render::raycast(*a, camera_for(s.dims), scene, {});
    auto ib = render::raycast(*b, camera_for(s.dims), scene, {});
    ASSERT_TRUE(ia.ok() && ib.ok());
    EXPECT_EQ(ia->pixels, ib->pixels) << "t " << t;
    float alpha = 0;
    for (size_t i = 3; i < ia->pixels.size(); i += 4) alpha = std::max(alpha, ia->pixels[i]);
    EXPECT_GT(alpha, 0.1f) << "the scene shows something";
  }
}

TEST(TemporalLoad, LoadedVolumeIsWithinTauOfTheStepAndRendersLikeAVolumeBuiltFromTheSameNodes) {
  const size_t T = 6;
  const uint32_t q = 7;  // the archive's error bound E, in codes
  const Series s = drifting({32, 16, 16}, T, 0.03, 16);
  const auto p = tmp("bound.tvz");
  ASSERT_TRUE(write(p, s, 8, q).tsp);
  auto r = open(p);
  ASSERT_TRUE(r);
  auto tree = archive::TspTree::make(*r, T);
  ASSERT_TRUE(tree.ok());
  const auto& l = r->layout();
  const int64_t nb = l.block_count();
  const render::LodSelection lod = full_lod(nb, 8);
  const std::vector<render::FieldMapping> maps{{0.0, 65535.0, 16}};
  const auto tf = ramp();
  render::RenderScene scene;
  scene.tf[0] = &tf;
  int64_t inner = 0;
  double worst_excess = -1e300;
  for (double rel : {2e-4, 2e-3, 2e-2}) {
    const double tau = rel * 65535.0;
    for (uint32_t t = 0; t < T; ++t) {
      const auto table = pick(*r, *tree, t, tau);
      inner += table.inner;
      auto vol = render::load_multires_volume(*r, 0, {0}, maps, {0, 0, 0}, {1, 1, 1}, lod, &table.node);
      ASSERT_TRUE(vol.ok()) << vol.error().message;
      // Every voxel against the step's own codes: within τ·range + E (the table's temporal error
      // is measured on the decoded node, so τ·range alone holds too).
      for (int64_t z = 0; z < s.dims[2]; ++z)
        for (int64_t y = 0; y < s.dims[1]; ++y)
          for (int64_t x = 0; x < s.dims[0]; ++x) {
            const auto v = vol->sample({static_cast<double>(x), static_cast<double>(y), static_cast<double>(z)}, render::SampleMode::nearest_block, 1);
            ASSERT_TRUE(v.valid);
            const double err = std::abs(v.value[0] - s.steps[t][static_cast<size_t>((z * s.dims[1] + y) * s.dims[0] + x)]);
            ASSERT_LE(err, tau + q + 1e-6) << "rel " << rel << " t " << t << " voxel " << x << " " << y << " " << z;
            EXPECT_LE(err, tau + 1e-6) << "rel " << rel << " t " << t << " voxel " << x << " " << y << " " << z;
            worst_excess = std::max(worst_excess, err - tau);
          }
      // The same nodes, block by block through reconstruct_block and set_block: the same image.
      auto manual = render::MultiresVolume::make(l.dims, {0, 0, 0}, {1, 1, 1}, 8, maps);
      ASSERT_TRUE(manual.ok());
      for (int64_t b = 0; b < nb; ++b) {
        auto rec = archive::reconstruct_block(*r, table.node[static_cast<size_t>(b)], 0, b, 8);
        ASSERT_TRUE(rec.ok()) << rec.error().message;
        const std::span<const uint16_t> one(*rec);
        ASSERT_TRUE(manual->set_block(b, 8, std::span<const std::span<const uint16_t>>(&one, 1)).ok());
      }
      auto ia = render::raycast(*vol, camera_for(s.dims), scene, {});
      auto ib = render::raycast(*manual, camera_for(s.dims), scene, {});
      ASSERT_TRUE(ia.ok() && ib.ok());
      EXPECT_EQ(ia->pixels, ib->pixels) << "rel " << rel << " t " << t;
    }
  }
  EXPECT_GT(inner, 0) << "the steady half is shown from averaged nodes";
  std::printf("[ bound    ] worst voxel error minus tau: %.3f codes (E = %u)\n", worst_excess, q);
}
