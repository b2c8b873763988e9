// OpenDX native (.dx) reader: fixtures written by tests/data/opendx/make_fixtures.py (known
// analytic values per grid index), real samples from Debian's dxsamples package
// (tests/data/opendx/samples/), the must-reject folder, and truncated prefixes of binary files.
//
// Axis convention under test: DX lists counts as (x, y, z) with the LAST count (z) varying fastest
// in the file; tvz's FieldData is x fastest. So the DX item (i, j, k) -- item number
// (i * ny + j) * nz + k -- must land at tvz index i + nx * (j + ny * k).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "formats/dataset.hpp"
#include "tests/support/support.hpp"

using tvz::test::open_ok;
using tvz::test::read_ok;

namespace fs = std::filesystem;
using namespace tvz;
using namespace tvz::formats;

namespace {

const std::string kData = std::string(TVZ_SOURCE_DIR) + "/tests/data/opendx/";
const std::string kSamples = kData + "samples/";
const std::string kReject = std::string(TVZ_SOURCE_DIR) + "/tests/data/reject/opendx/";

// Opens and reads every step and field; the first error's code, or ok.
ErrorCode open_and_read_all(const std::string& path) {
  auto ds = open_dataset(path);
  if (!ds) return ds.code();
  for (size_t s = 0; s < (*ds)->step_count(); ++s)
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) {
      auto r = (*ds)->read(s, f);
      if (!r) return r.code();
    }
  return ErrorCode::ok;
}

size_t tvz_index(const Grid& g, int64_t i, int64_t j, int64_t k) {
  return static_cast<size_t>(i + g.dims[0] * (j + g.dims[1] * k));
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void spit(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << bytes;
}

struct TempDir {
  fs::path dir = fs::temp_directory_path() / ("tvz_test_opendx_" + std::to_string(::getpid()));
  TempDir() { fs::create_directories(dir); }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
  std::string file(const std::string& name) const { return (dir / name).string(); }
};

}  // namespace

TEST(OpenDxReader, RegularAsciiScalarLandsXFastestWithOriginAndSpacing) {
  auto ds = open_ok(kData + "regular_scalar_ascii.dx");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  EXPECT_EQ(info.format, "opendx");
  const Grid& g = info.grid;
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{5, 4, 3}));
  EXPECT_FALSE(g.rectilinear);
  EXPECT_EQ(g.origin, (std::array<double, 3>{1, -2, 0.5}));
  EXPECT_EQ(g.spacing, (std::array<double, 3>{0.5, 0.25, 2}));
  ASSERT_EQ(info.fields.size(), 1u);
  EXPECT_EQ(info.fields[0].name, "pressure");  // the field's "name" attribute
  EXPECT_EQ(info.fields[0].components, 1);
  EXPECT_EQ(info.fields[0].stored, DType::f32);
  EXPECT_EQ(info.times, (std::vector<double>{0.0}));
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 60u);
  for (int64_t k = 0; k < 3; ++k)
    for (int64_t j = 0; j < 4; ++j)
      for (int64_t i = 0; i < 5; ++i)
        EXPECT_EQ(f.values[tvz_index(g, i, j, k)], static_cast<float>(100 * i + 10 * j + k)) << i << " " << j << " " << k;
}

TEST(OpenDxReader, RegularAsciiVectorWithNamedReferencesKeepsComponentsInterleaved) {
  auto ds = open_ok(kData + "regular_vector_ascii.dx");
  ASSERT_TRUE(ds);
  const Grid& g = ds->info().grid;
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{5, 4, 3}));
  EXPECT_EQ(ds->info().fields[0].name, "velocity");  // quoted name of the field object
  EXPECT_EQ(ds->info().fields[0].components, 3);
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.components, 3);
  ASSERT_EQ(f.values.size(), 180u);
  for (int64_t k = 0; k < 3; ++k)
    for (int64_t j = 0; j < 4; ++j)
      for (int64_t i = 0; i < 5; ++i) {
        const size_t n = 3 * tvz_index(g, i, j, k);
        EXPECT_EQ(f.values[n + 0], static_cast<float>(i + 0.5));
        EXPECT_EQ(f.values[n + 1], static_cast<float>(-j));
        EXPECT_EQ(f.values[n + 2], static_cast<float>(2 * k + 0.25));
      }
}

TEST(OpenDxReader, ProductOfIrregularArraysGivesStretchedRectilinearGridAndMsbBinaryData) {
  auto ds = open_ok(kData + "product_vector_msb.dx");
  ASSERT_TRUE(ds);
  const Grid& g = ds->info().grid;
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{5, 4, 3}));
  ASSERT_TRUE(g.rectilinear);
  // The y term's constant x component (0.5) is added to every x coordinate: product positions
  // are sums of the terms' points.
  EXPECT_EQ(g.coords[0], (std::vector<double>{0.5, 0.625, 1.0, 1.625, 2.5}));
  EXPECT_EQ(g.coords[1], (std::vector<double>{-1.0, -0.875, 0.0, 2.375}));
  EXPECT_EQ(g.coords[2], (std::vector<double>{0.0, 1.0, 3.0}));  // msb float64 term in the data section
  EXPECT_EQ(g.origin[0], 0.5);
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 180u);
  for (int64_t k = 0; k < 3; ++k)
    for (int64_t j = 0; j < 4; ++j)
      for (int64_t i = 0; i < 5; ++i) {
        const size_t n = 3 * tvz_index(g, i, j, k);
        EXPECT_EQ(f.values[n + 0], static_cast<float>(i));
        EXPECT_EQ(f.values[n + 1], static_cast<float>(10 * j));
        EXPECT_EQ(f.values[n + 2], static_cast<float>(100 * k));
      }
}

TEST(OpenDxReader, LsbShortsInSeparateDataFileAtOffset) {
  auto ds = open_ok(kData + "separate_lsb.dx");
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].stored, DType::i16);
  EXPECT_EQ(fs::path(ds->info().step_files[0]).filename(), "separate_lsb.bin");
  const Grid& g = ds->info().grid;
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 60u);
  for (int64_t k = 0; k < 3; ++k)
    for (int64_t j = 0; j < 4; ++j)
      for (int64_t i = 0; i < 5; ++i) EXPECT_EQ(f.values[tvz_index(g, i, j, k)], static_cast<float>(i - 2 * j + 3 * k));
}

TEST(OpenDxReader, DoubleBinaryWithoutByteOrderIsMsbByDefault) {
  auto ds = open_ok(kData + "double_default_msb.dx");
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].stored, DType::f64);
  const Grid& g = ds->info().grid;
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 60u);
  for (int64_t k = 0; k < 3; ++k)
    for (int64_t j = 0; j < 4; ++j)
      for (int64_t i = 0; i < 5; ++i)
        EXPECT_EQ(f.values[tvz_index(g, i, j, k)],
                  static_cast<float>(static_cast<double>(i) * 0.1 + static_cast<double>(j) * 1e-3 +
                                     static_cast<double>(k) * 1e-5));
}

TEST(OpenDxReader, SeriesMembersAreStepsAtTheirPositions) {
  auto ds = open_ok(kData + "series3.dx");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  EXPECT_EQ(info.times, (std::vector<double>{0.0, 0.5, 1.25}));
  EXPECT_EQ(info.fields[0].name, "velocity");
  EXPECT_EQ(info.grid.dims, (std::array<int64_t, 3>{4, 3, 2}));
  EXPECT_EQ(info.grid.spacing, (std::array<double, 3>{0.5, 0.5, 0.5}));
  for (size_t s = 0; s < 3; ++s) {
    const FieldData f = read_ok(*ds, s);
    ASSERT_EQ(f.values.size(), 72u);
    const float fs_ = static_cast<float>(s);
    for (int64_t k = 0; k < 2; ++k)
      for (int64_t j = 0; j < 3; ++j)
        for (int64_t i = 0; i < 4; ++i) {
          const size_t n = 3 * tvz_index(info.grid, i, j, k);
          EXPECT_EQ(f.values[n + 0], static_cast<float>(i) + fs_) << "step " << s;
          EXPECT_EQ(f.values[n + 1], static_cast<float>(j) * fs_) << "step " << s;
          EXPECT_EQ(f.values[n + 2], static_cast<float>(k) - fs_) << "step " << s;
        }
  }
  auto bad = ds->read(3, 0);
  EXPECT_EQ(bad.code(), ErrorCode::bad_argument);
  EXPECT_EQ(ds->read(0, 1).code(), ErrorCode::bad_argument);
}

TEST(OpenDxReader, ProductOfRegularTermsIsUniformAndDataModeClauseSetsLsbBinary) {
  auto ds = open_ok(kData + "product_regular_ubyte.dx");
  ASSERT_TRUE(ds);
  const Grid& g = ds->info().grid;
  EXPECT_FALSE(g.rectilinear);
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{5, 4, 3}));
  EXPECT_EQ(g.origin, (std::array<double, 3>{0, 1, -1}));
  EXPECT_EQ(g.spacing, (std::array<double, 3>{0.5, 0.25, 1}));
  EXPECT_EQ(ds->info().fields[0].stored, DType::u8);
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 60u);
  for (int64_t k = 0; k < 3; ++k)
    for (int64_t j = 0; j < 4; ++j)
      for (int64_t i = 0; i < 5; ++i) EXPECT_EQ(f.values[tvz_index(g, i, j, k)], static_cast<float>(i + 5 * j + 20 * k));
}

// --- real samples of the OpenDX distribution ---

TEST(OpenDxSamples, RegularDxMatchesTheGuidesLastIndexFastestOrder) {
  auto ds = open_ok(kSamples + "regular.dx");
  ASSERT_TRUE(ds);
  const Grid& g = ds->info().grid;
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{4, 2, 3}));
  EXPECT_EQ(g.spacing, (std::array<double, 3>{1, 2, 1}));
  // The 24 values as listed in the file: (x0 y0 z0), (x0 y0 z1), (x0 y0 z2), (x0 y1 z0) ...
  const float file[24] = {1, 3.4f, 5, 2, 3.4f, 5.1f, 0.3f, 4.5f, 1, 2.3f, 4.1f, 2.1f,
                          6, 8, 9.1f, 2.3f, 4.5f, 5, 3.0f, 4.3f, 1.2f, 1.2f, 3.0f, 3.2f};
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 24u);
  for (int64_t i = 0; i < 4; ++i)
    for (int64_t j = 0; j < 2; ++j)
      for (int64_t k = 0; k < 3; ++k) EXPECT_EQ(f.values[tvz_index(g, i, j, k)], file[(i * 2 + j) * 3 + k]);
}

TEST(OpenDxSamples, SeriesDxWithDeltasListedZYXMapsFirstCountToZ) {
  auto ds = open_ok(kSamples + "series.dx");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  // counts 2 3 4 with deltas (0 0 1), (0 1 0), (1 0 0): the first count runs along z, so the
  // file is already x fastest and tvz's dims are 4 x 3 x 2.
  EXPECT_EQ(info.grid.dims, (std::array<int64_t, 3>{4, 3, 2}));
  EXPECT_EQ(info.times, (std::vector<double>{15, 25, 30}));
  const FieldData f0 = read_ok(*ds, 0);
  const FieldData f2 = read_ok(*ds, 2);
  ASSERT_EQ(f0.values.size(), 24u);
  ASSERT_EQ(f2.values.size(), 24u);
  EXPECT_EQ(f0.values[0], 1.2f);
  EXPECT_EQ(f0.values[1], 3.2f);
  EXPECT_EQ(f0.values[4], 9.4f);  // x0 y1 z0: fifth in the file
  EXPECT_EQ(f0.values[23], 1.3f);
  EXPECT_EQ(f2.values[0], 1.9f);
  EXPECT_EQ(f2.values[23], 2.3f);
}

TEST(OpenDxSamples, Product2DxIsRectilinearWithIrregularZ) {
  auto ds = open_ok(kSamples + "product2.dx");
  ASSERT_TRUE(ds);
  const Grid& g = ds->info().grid;
  EXPECT_EQ(g.dims, (std::array<int64_t, 3>{4, 2, 3}));
  ASSERT_TRUE(g.rectilinear);
  EXPECT_EQ(g.coords[0], (std::vector<double>{0, 1, 2, 3}));
  EXPECT_EQ(g.coords[1], (std::vector<double>{0, 1}));
  EXPECT_EQ(g.coords[2], (std::vector<double>{0, 1, 3}));
  const FieldData f = read_ok(*ds);
  ASSERT_EQ(f.values.size(), 24u);
  EXPECT_EQ(f.values[tvz_index(g, 0, 0, 1)], 2.1f);  // second value in the file
  EXPECT_EQ(f.values[tvz_index(g, 1, 0, 0)], 8.1f);  // seventh: (x1 y0 z0) = item (1*2+0)*3
  EXPECT_EQ(f.values[tvz_index(g, 3, 1, 2)], 2.0f);  // last
}

TEST(OpenDxSamples, RegseriesDxTakesItsGridFromAnotherFile) {
  auto ds = open_ok(kSamples + "regseries.dx");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  EXPECT_EQ(info.grid.dims, (std::array<int64_t, 3>{3, 2, 3}));
  EXPECT_EQ(info.grid.spacing, (std::array<double, 3>{1, 2, 1}));
  EXPECT_EQ(info.times, (std::vector<double>{1.3, 2.5, 4.5}));
  EXPECT_EQ(info.fields[0].components, 3);
  const FieldData f1 = read_ok(*ds, 1);
  ASSERT_EQ(f1.values.size(), 54u);
  // Second frame, second item (x0 y0 z1): 0.1 2.2 0.0.
  const size_t n = 3 * tvz_index(info.grid, 0, 0, 1);
  EXPECT_EQ(f1.values[n + 0], 0.1f);
  EXPECT_EQ(f1.values[n + 1], 2.2f);
  EXPECT_EQ(f1.values[n + 2], 0.0f);
}

TEST(OpenDxSamples, NonRectilinearProductAndConnectionsDependentDataAreUnsupported) {
  auto p1 = open_dataset(kSamples + "product1.dx");
  EXPECT_EQ(p1.code(), ErrorCode::unsupported);
  auto dep = open_dataset(kSamples + "datadepconnections.dx");
  ASSERT_EQ(dep.code(), ErrorCode::unsupported);
  EXPECT_NE(dep.error().message.find("connections"), std::string::npos) << dep.error().message;
  EXPECT_NE(dep.error().message.find("datadepconnections.dx"), std::string::npos) << dep.error().message;
}

// --- hostile input ---

TEST(OpenDxReader, ErrorMessagesNameTheFileAndWhatWasExpected) {
  auto r = open_dataset(kReject + "truncated_ascii.dx");
  ASSERT_EQ(r.code(), ErrorCode::truncated);
  EXPECT_NE(r.error().message.find("truncated_ascii.dx"), std::string::npos) << r.error().message;
  EXPECT_NE(r.error().message.find("expected 8 numbers"), std::string::npos) << r.error().message;
  auto m = open_dataset(kReject + "missing_object.dx");
  ASSERT_EQ(m.code(), ErrorCode::out_of_range);
  EXPECT_NE(m.error().message.find("object 9"), std::string::npos) << m.error().message;
}

TEST(OpenDxReader, EveryTruncatedPrefixOfBinaryFixturesIsRejected) {
  TempDir tmp;
  for (const char* name : {"product_vector_msb.dx", "double_default_msb.dx", "product_regular_ubyte.dx"}) {
    const std::string whole = slurp(kData + name);
    ASSERT_FALSE(whole.empty()) << name;
    const std::string path = tmp.file(std::string("prefix_") + name);
    for (size_t len = 0; len < whole.size(); ++len) {
      spit(path, whole.substr(0, len));
      EXPECT_NE(open_and_read_all(path), ErrorCode::ok) << name << " cut to " << len << " bytes";
    }
    spit(path, whole);
    EXPECT_EQ(open_and_read_all(path), ErrorCode::ok) << name;
  }
}

TEST(OpenDxReader, MissingFileIsAnIoError) {
  EXPECT_EQ(open_opendx(kData + "no_such_file.dx").code(), ErrorCode::io);
}

TEST(OpenDxReader, TextDataAtAnOffsetOfTheDataSectionIsReadAndCounted) {
  TempDir tmp;
  const std::string head =
      "object 1 class gridpositions counts 2 1 3\norigin 0 0 0\ndelta 1 0 0\ndelta 0 1 0\ndelta 0 0 1\n"
      "object 2 class array type int rank 0 items 6 text data 4\n"
      "object 3 class field\ncomponent \"positions\" value 1\ncomponent \"data\" value 2\nend\n";
  // The data section starts after the newline that follows `end`; the values sit 4 bytes in.
  const std::string path = tmp.file("text_offset.dx");
  spit(path, head + "xxx 10 11 12\n20 21 22\n");
  auto ds = open_ok(path);
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].stored, DType::i32);
  const FieldData f = read_ok(*ds);
  // DX item (i, 0, k) = 10 (i + 1) + k lands at tvz index i + 2 k.
  EXPECT_EQ(f.values, (std::vector<float>{10, 20, 11, 21, 12, 22}));
  spit(path, head + "xxx 10 11 12\n20 21\n");
  EXPECT_EQ(open_dataset(path).code(), ErrorCode::truncated);
}
