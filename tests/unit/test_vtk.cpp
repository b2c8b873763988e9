// VTK readers (.vti, .vtr, .pvd, legacy .vtk) and the VTK XML writer.
// Fixtures in tests/data/vtk/ were written by real VTK (make_fixtures.py there); they hold on a
// 5x4x3 grid s = i + 10j + 100k (Float32), v = (i, 2j, 3k) (Float64), t = i - jk (Int16) and
// a CellData array that must not show up as a field.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <set>
#include <sstream>

#include "core/status.hpp"
#include "formats/dataset.hpp"
#include "formats/writers.hpp"

namespace fs = std::filesystem;
using namespace tvz;
using namespace tvz::formats;

namespace {

const std::string kData = std::string(TVZ_SOURCE_DIR) + "/tests/data/vtk/";
const std::string kReject = std::string(TVZ_SOURCE_DIR) + "/tests/data/reject/vtk/";
constexpr int kNx = 5, kNy = 4, kNz = 3;

float s_at(int i, int j, int k) { return static_cast<float>(i + 10 * j + 100 * k); }

fs::path scratch_dir() {
  // Memory-backed when there is one: the prefix tests write thousands of small files.
  std::error_code ec;
  const fs::path base = fs::is_directory("/dev/shm", ec) ? fs::path("/dev/shm") : fs::temp_directory_path();
  fs::path d = base / ("tvz_test_vtk_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

// Removes the scratch folder when the test program ends.
struct ScratchCleanup {
  ~ScratchCleanup() {
    std::error_code ec;
    fs::remove_all(scratch_dir(), ec);
  }
} scratch_cleanup;

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void spit(const std::string& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Checks fields s, v, t of one step hold the analytic values (s shifted by `offset`).
void expect_analytic_fields(Dataset& ds, size_t step, float offset = 0) {
  const auto& info = ds.info();
  ASSERT_EQ(info.fields.size(), 3u) << "expected s, v, t and no cell array";
  EXPECT_EQ(info.fields[0].name, "s");
  EXPECT_EQ(info.fields[0].components, 1);
  EXPECT_EQ(info.fields[0].stored, DType::f32);
  EXPECT_EQ(info.fields[1].name, "v");
  EXPECT_EQ(info.fields[1].components, 3);
  EXPECT_EQ(info.fields[1].stored, DType::f64);
  EXPECT_EQ(info.fields[2].name, "t");
  EXPECT_EQ(info.fields[2].components, 1);
  EXPECT_EQ(info.fields[2].stored, DType::i16);
  auto s = ds.read(step, 0);
  auto v = ds.read(step, 1);
  auto t = ds.read(step, 2);
  ASSERT_TRUE(s.ok()) << s.error().message;
  ASSERT_TRUE(v.ok()) << v.error().message;
  ASSERT_TRUE(t.ok()) << t.error().message;
  ASSERT_EQ(s->values.size(), 60u);
  ASSERT_EQ(v->values.size(), 180u);
  ASSERT_EQ(t->values.size(), 60u);
  EXPECT_EQ(v->components, 3);
  int wrong = 0;
  for (int k = 0; k < kNz; ++k)
    for (int j = 0; j < kNy; ++j)
      for (int i = 0; i < kNx; ++i) {
        const size_t p = static_cast<size_t>(i + kNx * (j + kNy * k));
        wrong += s->values[p] != s_at(i, j, k) + offset;
        wrong += v->values[3 * p] != static_cast<float>(i);
        wrong += v->values[3 * p + 1] != static_cast<float>(2 * j);
        wrong += v->values[3 * p + 2] != static_cast<float>(3 * k);
        wrong += t->values[p] != static_cast<float>(i - j * k);
      }
  EXPECT_EQ(wrong, 0) << "values differing from the analytic fields";
}

void expect_uniform_grid(const Grid& g) {
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{kNx, kNy, kNz}));
  EXPECT_FALSE(g.rectilinear);
  EXPECT_EQ(g.origin, (std::array<double, 3>{0.5, -1.0, 2.0}));
  EXPECT_EQ(g.spacing, (std::array<double, 3>{0.25, 0.5, 2.0}));
}

void expect_stretched_grid(const Grid& g) {
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{kNx, kNy, kNz}));
  ASSERT_TRUE(g.rectilinear);
  EXPECT_EQ(g.coords[0], (std::vector<double>{0.0, 0.1, 0.3, 0.7, 1.5}));
  EXPECT_EQ(g.coords[1], (std::vector<double>{-1.0, 0.0, 2.0, 5.0}));
  EXPECT_EQ(g.coords[2], (std::vector<double>{10.0, 11.0, 13.0}));
  EXPECT_EQ(g.origin, (std::array<double, 3>{0.0, -1.0, 10.0}));
}

// Opens and reads every step and field; the first error, or ok.
Status open_and_read_all(const std::string& path) {
  auto ds = open_dataset(path);
  if (!ds) return ds.status();
  for (size_t s = 0; s < (*ds)->step_count(); ++s)
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) {
      auto r = (*ds)->read(s, f);
      if (!r) return r.status();
    }
  return {};
}

const std::vector<std::string> kImageFiles = {
    "image_ascii.vti",          "image_binary.vti",
    "image_binary_zlib_u64.vti", "image_binary_be.vti",
    "image_appended_raw.vti",   "image_appended_raw_zlib_u64.vti",
    "image_appended_raw_zlib_be.vti", "image_appended_base64.vti",
    "image_appended_base64_zlib.vti",
};
const std::vector<std::string> kRectFiles = {
    "rect_ascii.vtr", "rect_binary_be.vtr", "rect_appended_raw_u64.vtr", "rect_appended_raw_zlib.vtr"};
const std::vector<std::string> kLegacyPoints = {"points_ascii.vtk", "points_binary.vtk", "points_aspect_ratio.vtk"};
const std::vector<std::string> kLegacyRect = {"rect_ascii.vtk", "rect_binary.vtk"};

}  // namespace

TEST(VtkXml, ImageDataInEveryEncodingGivesTheGridAndExactValues) {
  for (const auto& name : kImageFiles) {
    SCOPED_TRACE(name);
    auto ds = open_dataset(kData + name);
    ASSERT_TRUE(ds.ok()) << ds.error().message;
    EXPECT_EQ((*ds)->info().format, "vti");
    EXPECT_EQ((*ds)->step_count(), 1u);
    expect_uniform_grid((*ds)->info().grid);
    expect_analytic_fields(**ds, 0);
  }
}

TEST(VtkXml, RectilinearGridInEveryEncodingGivesStretchedCoordinatesAndExactValues) {
  for (const auto& name : kRectFiles) {
    SCOPED_TRACE(name);
    auto ds = open_vtk_xml(kData + name);
    ASSERT_TRUE(ds.ok()) << ds.error().message;
    EXPECT_EQ((*ds)->info().format, "vtr");
    expect_stretched_grid((*ds)->info().grid);
    expect_analytic_fields(**ds, 0);
  }
}

TEST(VtkXml, ReadOutsideStepsOrFieldsIsBadArgument) {
  auto ds = open_vtk_xml(kData + "image_ascii.vti");
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  EXPECT_EQ((*ds)->read(1, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ((*ds)->read(0, 3).code(), ErrorCode::bad_argument);
}

TEST(VtkXml, ScannerHandlesCommentsEntitiesBomAndSingleQuotes) {
  // Hand-written: what other writers than VTK produce (comments, a BOM, ' quotes, entities).
  const std::string text =
      "\xEF\xBB\xBF<?xml version='1.0'?>\n<!-- a <comment> with tags -->\n"
      "<VTKFile type='ImageData' version='0.1'>\n"
      " <ImageData WholeExtent='0 1 0 0 0 0' Origin='1 2 3' Spacing='0.5 1 1'>\n"
      "  <Piece Extent='0 1 0 0 0 0'><!-- inside -->\n"
      "   <PointData><DataArray type='Float32' Name='a&lt;b&amp;&#67;&#x44;' format='ascii'> 1.5 -2e3 </DataArray>"
      "</PointData>\n  </Piece>\n </ImageData>\n</VTKFile>\n<!-- trailing comment -->\n";
  const fs::path p = scratch_dir() / "scanner.vti";
  spit(p.string(), text);
  auto ds = open_vtk_xml(p.string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  ASSERT_EQ((*ds)->info().fields.size(), 1u);
  EXPECT_EQ((*ds)->info().fields[0].name, "a<b&CD");
  EXPECT_EQ((*ds)->info().grid.dims, (std::array<int64_t, 3>{2, 1, 1}));
  EXPECT_EQ((*ds)->info().grid.origin, (std::array<double, 3>{1, 2, 3}));
  auto v = (*ds)->read(0, 0);
  ASSERT_TRUE(v.ok()) << v.error().message;
  EXPECT_EQ(v->values, (std::vector<float>{1.5f, -2000.0f}));
}

TEST(VtkXml, PieceExtentNotStartingAtZeroShiftsTheOrigin) {
  std::string text = slurp(kData + "image_ascii.vti");
  for (size_t at = text.find("\"0 4 0 3 0 2\""); at != std::string::npos; at = text.find("\"0 4 0 3 0 2\""))
    text.replace(at, 13, "\"2 6 0 3 -1 1\"");
  const fs::path p = scratch_dir() / "shifted.vti";
  spit(p.string(), text);
  auto ds = open_vtk_xml(p.string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  EXPECT_EQ((*ds)->info().grid.dims, (std::array<int64_t, 3>{5, 4, 3}));
  EXPECT_EQ((*ds)->info().grid.origin, (std::array<double, 3>{0.5 + 2 * 0.25, -1.0, 2.0 - 2.0}));
}

TEST(VtkXml, EveryTruncatedPrefixIsRejectedOrReadsTheRightValues) {
  // Decoding each prefix must neither crash nor return wrong numbers (run under ASan in CI).
  const fs::path p = scratch_dir() / "prefix.vti";
  // Inline data need the whole XML (only the final newline may go). Appended data still read when
  // what is cut lies after the last point array: the cell array "c" and the closing tags.
  const std::pair<const char*, size_t> files[] = {{"image_appended_raw_zlib_u64.vti", 200},
                                                  {"image_binary_zlib_u64.vti", 1},
                                                  {"image_appended_base64_zlib.vti", 250},
                                                  {"rect_appended_raw_u64.vtr", 40}};
  for (const auto& [name, may_cut] : files) {
    SCOPED_TRACE(name);
    const std::string full = slurp(kData + name);
    const std::string target = (p.parent_path() / (std::string("prefix") + fs::path(name).extension().string())).string();
    for (size_t n = 0; n < full.size(); ++n) {
      spit(target, std::string_view(full).substr(0, n));
      if (!open_and_read_all(target).ok()) continue;
      SCOPED_TRACE("accepted a prefix of " + std::to_string(n) + " of " + std::to_string(full.size()) + " bytes");
      auto ds = open_vtk_xml(target);
      ASSERT_TRUE(ds.ok());
      expect_analytic_fields(**ds, 0);
      if (std::string_view(name).ends_with(".vtr")) expect_stretched_grid((*ds)->info().grid);
      else expect_uniform_grid((*ds)->info().grid);
      EXPECT_GE(n + may_cut, full.size());
    }
  }
}

TEST(Pvd, SortsStepsByTimestepAndReadsEachStepsFile) {
  auto ds = open_dataset(kData + "series.pvd");
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  const auto& info = (*ds)->info();
  EXPECT_EQ(info.format, "pvd");
  ASSERT_EQ((*ds)->step_count(), 3u);
  EXPECT_EQ(info.times, (std::vector<double>{0.5, 1.25, 2.0}));
  ASSERT_EQ(info.step_files.size(), 3u);
  EXPECT_EQ(fs::path(info.step_files[0]).filename(), "series_0.vti");
  EXPECT_EQ(fs::path(info.step_files[2]).filename(), "series_2.vti");
  expect_uniform_grid(info.grid);
  for (size_t s = 0; s < 3; ++s) {
    SCOPED_TRACE(s);
    expect_analytic_fields(**ds, s, 1000.0f * static_cast<float>(s));
  }
}

TEST(VtkLegacy, StructuredPointsAsciiBinaryAndAspectRatioGiveTheGridAndExactValues) {
  for (const auto& name : kLegacyPoints) {
    SCOPED_TRACE(name);
    auto ds = open_dataset(kData + name);
    ASSERT_TRUE(ds.ok()) << ds.error().message;
    EXPECT_EQ((*ds)->info().format, "vtk-legacy");
    expect_uniform_grid((*ds)->info().grid);
    expect_analytic_fields(**ds, 0);
  }
}

TEST(VtkLegacy, RectilinearGridAsciiAndBinaryGiveStretchedCoordinatesAndExactValues) {
  for (const auto& name : kLegacyRect) {
    SCOPED_TRACE(name);
    auto ds = open_vtk_legacy(kData + name);
    ASSERT_TRUE(ds.ok()) << ds.error().message;
    expect_stretched_grid((*ds)->info().grid);
    expect_analytic_fields(**ds, 0);
  }
}

namespace {

// Writes every proper prefix of fixture `name` and opens it: each must be rejected or hold the
// first arrays with the right values. Returns how many were accepted.
int accepted_prefixes(const char* name) {
  const fs::path p = scratch_dir() / "prefix.vtk";
  const std::string full = slurp(kData + name);
  int accepted = 0;
  for (size_t n = 0; n < full.size(); ++n) {
    spit(p.string(), std::string_view(full).substr(0, n));
    if (!open_and_read_all(p.string()).ok()) continue;
    // A legacy file has no end marker: cut exactly between two arrays it is a valid file
    // holding the first ones. Their values must be right.
    ++accepted;
    auto ds = open_vtk_legacy(p.string());
    EXPECT_TRUE(ds.ok());
    if (!ds.ok()) return accepted;
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) {
      auto r = (*ds)->read(0, f);
      EXPECT_TRUE(r.ok());
      if (!r.ok()) return accepted;
      const std::string& fname = (*ds)->info().fields[f].name;
      int wrong = 0;
      for (size_t i = 0; i < 60; ++i) {
        const int x = static_cast<int>(i % kNx), y = static_cast<int>(i / kNx % kNy), z = static_cast<int>(i / (kNx * kNy));
        if (fname == "s") wrong += r->values[i] != s_at(x, y, z);
        if (fname == "v") wrong += r->values[3 * i + 1] != static_cast<float>(2 * y);
        if (fname == "t") wrong += r->values[i] != static_cast<float>(x - y * z);
      }
      EXPECT_EQ(wrong, 0) << "prefix " << n << ", field " << fname;
    }
  }
  return accepted;
}

}  // namespace

TEST(VtkLegacy, EveryTruncatedPrefixOfABinaryFileIsRejectedOrHoldsFewerArraysWithTheRightValues) {
  for (const char* name : {"points_binary.vtk", "rect_binary.vtk"}) {
    SCOPED_TRACE(name);
    // Array ends: after s, v (each with or without the newline), and the whole file.
    EXPECT_LE(accepted_prefixes(name), 6);
  }
}

// VTK 9.1's vtkDataSetWriter (file version 5.1) follows arrays that have component names or
// information keys with a METADATA block, inside FIELD data as well; these files were rejected
// with "FIELD array METADATA needs 3 parameters".
TEST(VtkLegacy, Vtk9MetadataBlocksAfterFieldArraysScalarsVectorsAndCoordinatesAreSkipped) {
  const std::map<std::string, int> blocks = {{"field_metadata_ascii.vtk", 4}, {"field_metadata_binary.vtk", 4},
                                             {"attribute_metadata_ascii.vtk", 5}, {"attribute_metadata_binary.vtk", 5}};
  for (const auto& [name, count] : blocks) {
    SCOPED_TRACE(name);
    // The fixture must hold what it is for: version 5.1, the blocks, and every key type.
    const std::string text = slurp(kData + name);
    EXPECT_TRUE(text.starts_with("# vtk DataFile Version 5.1\n"));
    int found = 0;
    for (size_t at = text.find("\nMETADATA\n"); at != std::string::npos; at = text.find("\nMETADATA\n", at + 1)) ++found;
    EXPECT_EQ(found, count);
    EXPECT_NE(text.find("COMPONENT_NAMES\nvx\n\nv%20z\n"), std::string::npos) << "an unnamed component is an empty line";
    EXPECT_NE(text.find("NAME TVZ_TAGS LOCATION tvzFixture\nDATA 3\nfirst\n\ntwo%20words\n"), std::string::npos);
    EXPECT_NE(text.find("NAME TVZ_LEVEL LOCATION tvzFixture\nDATA 2\nNAME TVZ_TAGS"), std::string::npos);
    const bool field = name.starts_with("field_");
    if (field) EXPECT_EQ(text.find("SCALARS"), std::string::npos) << "every array should be FIELD data";
    else EXPECT_NE(text.find("VECTORS v double\n"), std::string::npos);
    auto ds = open_dataset(kData + name);
    ASSERT_TRUE(ds.ok()) << ds.error().message;
    if (field) expect_uniform_grid((*ds)->info().grid);
    else expect_stretched_grid((*ds)->info().grid);
    expect_analytic_fields(**ds, 0);
  }
}

TEST(VtkLegacy, EveryTruncatedPrefixOfABinaryFileWithMetadataIsRejectedOrHoldsFewerArraysWithTheRightValues) {
  // All FIELD data: the FIELD line announces 3 arrays, so only cuts after the last array's data
  // (with or without its newline, before its METADATA block) hold them all; never inside a block.
  EXPECT_EQ(accepted_prefixes("field_metadata_binary.vtk"), 2);
  // SCALARS s, VECTORS v, FIELD t: cut after s's data (with or without its newline) or after its
  // closed METADATA block, the same after v, and after t's data.
  EXPECT_EQ(accepted_prefixes("attribute_metadata_binary.vtk"), 8);
}

TEST(VtkLegacy, MetadataBlockCutShortOrGarbledIsRejectedNamingTheArray) {
  auto cut = open_dataset(kReject + "legacy_metadata_cut_in_names.vtk");
  ASSERT_FALSE(cut.ok());
  EXPECT_EQ(cut.code(), ErrorCode::truncated);
  EXPECT_NE(cut.error().message.find("FIELD array v: METADATA COMPONENT_NAMES ends after 1 of 3 names"), std::string::npos)
      << cut.error().message;
  auto key = open_dataset(kReject + "legacy_metadata_bad_key.vtk");
  ASSERT_FALSE(key.ok());
  EXPECT_NE(key.error().message.find("FIELD array s: METADATA INFORMATION key 1 of 1: \"UNITS_LABEL K\", expected NAME"),
            std::string::npos)
      << key.error().message;
  auto keys = open_dataset(kReject + "legacy_metadata_binary_cut_in_keys.vtk");
  ASSERT_FALSE(keys.ok());
  EXPECT_EQ(keys.code(), ErrorCode::truncated);
  EXPECT_NE(keys.error().message.find("FIELD array v: METADATA INFORMATION key 2 of 2 (TVZ_TAGS): file ends inside the DATA of 3 strings"),
            std::string::npos)
      << keys.error().message;
  auto unclosed = open_dataset(kReject + "legacy_metadata_unclosed.vtk");
  ASSERT_FALSE(unclosed.ok());
  EXPECT_NE(unclosed.error().message.find("METADATA line \"v 3 60 double\""), std::string::npos) << unclosed.error().message;
  // A METADATA block where no array precedes it.
  const fs::path p = scratch_dir() / "stray_metadata.vtk";
  std::string text = slurp(kData + "points_ascii.vtk");
  text.insert(text.find("DIMENSIONS"), "METADATA\nINFORMATION 0\n\n");
  spit(p.string(), text);
  auto stray = open_dataset(p.string());
  ASSERT_FALSE(stray.ok());
  EXPECT_EQ(stray.code(), ErrorCode::syntax);
  EXPECT_NE(stray.error().message.find("METADATA block that follows no array"), std::string::npos) << stray.error().message;
}

TEST(VtkRealData, IsoturbCollectionMatchesTheReadmeChecks) {
  const std::string dir = std::string(TVZ_SHARED_DATA_DIR) + "/isoturb";
  if (!fs::exists(dir + "/isoturb.pvd")) GTEST_SKIP() << dir << "/isoturb.pvd not present";
  auto ds = open_dataset(dir + "/isoturb.pvd");
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  const auto& info = (*ds)->info();
  ASSERT_EQ((*ds)->step_count(), 24u);
  EXPECT_DOUBLE_EQ(info.times.front(), 14.1);
  EXPECT_DOUBLE_EQ(info.times.back(), 23.3);
  EXPECT_EQ(info.grid.dims, (std::array<int64_t, 3>{48, 48, 48}));
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(info.grid.spacing[a], 0.020833, 5e-7);
    EXPECT_NEAR(info.grid.origin[a], 0.010417, 5e-7);
  }
  auto f = (*ds)->find_field("velocity");
  ASSERT_TRUE(f.has_value());
  EXPECT_EQ(info.fields[*f].components, 3);
  auto u = (*ds)->read(0, *f);
  ASSERT_TRUE(u.ok()) << u.error().message;
  ASSERT_EQ(u->values.size(), 48u * 48 * 48 * 3);
  double sum2[3] = {0, 0, 0}, sum[3] = {0, 0, 0}, max_mag = 0;
  const size_t n = u->values.size() / 3;
  for (size_t i = 0; i < n; ++i) {
    double m = 0;
    for (int c = 0; c < 3; ++c) {
      const double x = u->values[3 * i + c];
      sum[c] += x;
      sum2[c] += x * x;
      m += x * x;
    }
    max_mag = std::max(max_mag, std::sqrt(m));
  }
  const double rms_readme[3] = {0.1667, 0.2188, 0.1736};
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(std::sqrt(sum2[c] / static_cast<double>(n)), rms_readme[c], 0.00005) << "component " << c;
    EXPECT_LT(std::fabs(sum[c] / static_cast<double>(n)), 1e-6) << "mean of component " << c;
  }
  EXPECT_NEAR(max_mag, 0.689, 0.0005);
  auto last = (*ds)->read(23, *f);
  ASSERT_TRUE(last.ok()) << last.error().message;
}

// ---------------------------------------------------------------------------------------------
// Writer.

namespace {

struct TestVolume {
  Grid grid;
  FieldData scalar, vector;
};

TestVolume make_volume(bool rectilinear) {
  TestVolume v;
  v.grid.dims = {7, 5, 3};
  if (rectilinear) {
    v.grid.rectilinear = true;
    v.grid.coords[0] = {-1.0, -0.5, 0.0, 0.1, 0.25, 1.0, 3.0};
    v.grid.coords[1] = {0.0, 1.0 / 3.0, 1.0, 2.0, 10.0};
    v.grid.coords[2] = {5.0, 5.5, 7.25};
    for (int a = 0; a < 3; ++a) v.grid.origin[a] = v.grid.coords[a][0];
  } else {
    v.grid.origin = {0.1, -2.0, 1.0 / 3.0};
    v.grid.spacing = {0.125, 1.0 / 7.0, 2.0};
  }
  const size_t n = 7 * 5 * 3;
  v.scalar.components = 1;
  v.vector.components = 3;
  for (size_t i = 0; i < n; ++i) {
    v.scalar.values.push_back(std::sin(static_cast<float>(i)) * 1e3f);
    for (int c = 0; c < 3; ++c) v.vector.values.push_back(static_cast<float>(i) * 0.1f - static_cast<float>(c));
  }
  return v;
}

void expect_round_trip(bool rectilinear, const std::string& ext) {
  const TestVolume v = make_volume(rectilinear);
  const std::string path = (scratch_dir() / ("written" + ext)).string();
  Status st = write_vtk_xml(path, v.grid, {{"pressure", &v.scalar}, {"velocity & more", &v.vector}});
  ASSERT_TRUE(st.ok()) << st.message();
  auto ds = open_vtk_xml(path);
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  const auto& g = (*ds)->info().grid;
  EXPECT_EQ(g.dims, v.grid.dims);
  EXPECT_EQ(g.rectilinear, rectilinear);
  if (rectilinear) {
    for (int a = 0; a < 3; ++a) EXPECT_EQ(g.coords[a], v.grid.coords[a]);
  } else {
    EXPECT_EQ(g.origin, v.grid.origin);
    EXPECT_EQ(g.spacing, v.grid.spacing);
  }
  ASSERT_EQ((*ds)->info().fields.size(), 2u);
  EXPECT_EQ((*ds)->info().fields[1].name, "velocity & more");
  auto s = (*ds)->read(0, 0);
  auto w = (*ds)->read(0, 1);
  ASSERT_TRUE(s.ok()) << s.error().message;
  ASSERT_TRUE(w.ok()) << w.error().message;
  EXPECT_EQ(s->values, v.scalar.values);
  EXPECT_EQ(w->components, 3);
  EXPECT_EQ(w->values, v.vector.values);
}

bool python_vtk_available() { return std::system("/usr/bin/python3 -c 'import vtk' > /dev/null 2>&1") == 0; }

// Runs VTK's own reader on `path` and returns what the script printed.
std::string run_vtk(const std::string& script) {
  const fs::path py = scratch_dir() / "check.py";
  spit(py.string(), script);
  std::string out;
  FILE* pipe = ::popen(("/usr/bin/python3 " + py.string() + " 2>&1").c_str(), "r");
  if (!pipe) return "popen failed";
  char buf[512];
  while (std::fgets(buf, sizeof buf, pipe)) out += buf;
  ::pclose(pipe);
  return out;
}

}  // namespace

TEST(VtkWriter, ImageDataRoundTripsExactly) { expect_round_trip(false, ".vti"); }

TEST(VtkWriter, RectilinearGridRoundTripsExactly) { expect_round_trip(true, ".vtr"); }

TEST(VtkWriter, RejectsWrongExtensionAndWrongSizes) {
  const TestVolume v = make_volume(false);
  const std::string dir = scratch_dir().string();
  EXPECT_EQ(write_vtk_xml(dir + "/a.vtr", v.grid, {{"p", &v.scalar}}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_vtk_xml(dir + "/a.nrrd", v.grid, {{"p", &v.scalar}}).code(), ErrorCode::bad_argument);
  FieldData short_field{1, {1.0f, 2.0f}};
  EXPECT_EQ(write_vtk_xml(dir + "/a.vti", v.grid, {{"p", &short_field}}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_vtk_xml(dir + "/a.vti", v.grid, {{"p", nullptr}}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_vtk_xml(dir + "/a.vti", v.grid, {}).code(), ErrorCode::bad_argument);
  EXPECT_FALSE(fs::exists(dir + "/a.vti"));
}

// What `tvz features` writes for a series: numbered .vti files and a .pvd collection with the
// input's time values, which the .pvd reader takes back as one series, exactly.
TEST(VtkWriter, PvdCollectionOfWrittenStepsReadsBackAsASeriesWithItsTimes) {
  const TestVolume v = make_volume(false);
  const fs::path dir = scratch_dir() / "pvd_series";
  fs::create_directories(dir);
  const std::vector<double> times = {0.1, 0.35, 2.0 / 3.0};
  std::vector<std::string> files;
  for (size_t s = 0; s < times.size(); ++s) {
    FieldData p = v.scalar;
    for (auto& x : p.values) x += 1000.0f * static_cast<float>(s);
    files.push_back("step_" + std::to_string(s) + ".vti");
    ASSERT_TRUE(write_vtk_xml((dir / files.back()).string(), v.grid, {{"p & q", &p}}).ok());
  }
  const std::string pvd = (dir / "series.pvd").string();
  Status st = write_pvd(pvd, files, times);
  ASSERT_TRUE(st.ok()) << st.message();
  auto ds = open_dataset(pvd);
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  EXPECT_EQ((*ds)->info().format, "pvd");
  EXPECT_EQ((*ds)->info().times, times);  // shortest round-trip spelling: exact
  ASSERT_EQ((*ds)->info().fields.size(), 1u);
  EXPECT_EQ((*ds)->info().fields[0].name, "p & q");
  auto last = (*ds)->read(2, 0);
  ASSERT_TRUE(last.ok()) << last.error().message;
  EXPECT_EQ(last->values[17], v.scalar.values[17] + 2000.0f);

  EXPECT_EQ(write_pvd((dir / "a.pvd").string(), files, {0.0, 1.0}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_pvd((dir / "a.pvd").string(), files, {0.0, 1.0, 1.0}).code(), ErrorCode::non_monotone);
  EXPECT_EQ(write_pvd((dir / "a.pvd").string(), files, {0.0, NAN, 1.0}).code(), ErrorCode::not_finite);
  EXPECT_EQ(write_pvd((dir / "a.pvd").string(), {"x.nrrd"}, {0.0}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_pvd((dir / "a.xml").string(), files, times).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_pvd((dir / "a.pvd").string(), {}, {}).code(), ErrorCode::bad_argument);
  EXPECT_FALSE(fs::exists(dir / "a.pvd"));
}

TEST(VtkWriter, RealVtkReadsTheWrittenImageAndRectilinearFiles) {
  if (!python_vtk_available()) GTEST_SKIP() << "/usr/bin/python3 with vtk (python3-vtk9) not available";
  const TestVolume u = make_volume(false);
  const TestVolume r = make_volume(true);
  const std::string vti = (scratch_dir() / "for_vtk.vti").string();
  const std::string vtr = (scratch_dir() / "for_vtk.vtr").string();
  ASSERT_TRUE(write_vtk_xml(vti, u.grid, {{"pressure", &u.scalar}, {"velocity", &u.vector}}).ok());
  ASSERT_TRUE(write_vtk_xml(vtr, r.grid, {{"pressure", &r.scalar}, {"velocity", &r.vector}}).ok());
  const std::string out = run_vtk(
      "import vtk\n"
      "for cls, path in ((vtk.vtkXMLImageDataReader, '" + vti + "'), (vtk.vtkXMLRectilinearGridReader, '" + vtr + "')):\n"
      "    r = cls(); r.SetFileName(path); r.Update(); d = r.GetOutput()\n"
      "    p = d.GetPointData().GetArray('pressure'); v = d.GetPointData().GetArray('velocity')\n"
      "    print(d.GetDimensions(), p.GetNumberOfTuples(), repr(p.GetValue(17)), v.GetNumberOfComponents(),\n"
      "          repr(v.GetComponent(33, 2)), repr(d.GetPoint(7 * 5 * 3 - 1)))\n");
  // Float32 values printed by Python's repr of the double they convert to.
  char expect_u[256], expect_r[256];
  std::snprintf(expect_u, sizeof expect_u, "(7, 5, 3) 105 %.17g 3 %.17g (%.17g, %.17g, %.17g)",
                static_cast<double>(u.scalar.values[17]), static_cast<double>(u.vector.values[33 * 3 + 2]),
                u.grid.origin[0] + 6 * u.grid.spacing[0], u.grid.origin[1] + 4 * u.grid.spacing[1],
                u.grid.origin[2] + 2 * u.grid.spacing[2]);
  std::snprintf(expect_r, sizeof expect_r, "(7, 5, 3) 105 %.17g 3 %.17g (3.0, 10.0, 7.25)",
                static_cast<double>(r.scalar.values[17]), static_cast<double>(r.vector.values[33 * 3 + 2]));
  // Compare numbers, not spellings: parse what Python printed back.
  std::istringstream lines(out);
  std::string line_u, line_r;
  std::getline(lines, line_u);
  std::getline(lines, line_r);
  auto numbers = [](std::string s) {
    for (char& c : s)
      if (c == '(' || c == ')' || c == ',') c = ' ';
    std::istringstream in(s);
    std::vector<double> v;
    double x;
    while (in >> x) v.push_back(x);
    return v;
  };
  const auto got_u = numbers(line_u), want_u = numbers(expect_u);
  const auto got_r = numbers(line_r), want_r = numbers(expect_r);
  ASSERT_EQ(got_u.size(), want_u.size()) << "VTK printed: " << out;
  ASSERT_EQ(got_r.size(), want_r.size()) << "VTK printed: " << out;
  for (size_t i = 0; i < got_u.size(); ++i) EXPECT_DOUBLE_EQ(got_u[i], want_u[i]) << "image item " << i << ": " << line_u;
  for (size_t i = 0; i < got_r.size(); ++i) EXPECT_DOUBLE_EQ(got_r[i], want_r[i]) << "rectilinear item " << i << ": " << line_r;
}
