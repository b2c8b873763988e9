// NRRD reader and writer: fixtures written by teem's unu (tests/data/nrrd/make_fixtures.sh) read
// back with exact values, the must-reject folder, truncated prefixes, and write → read / write →
// teem round trips.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "formats/dataset.hpp"
#include "formats/writers.hpp"
#include "tests/support/support.hpp"

using tvz::test::open_ok;
using tvz::test::read_ok;

namespace fs = std::filesystem;
using namespace tvz;
using namespace tvz::formats;

namespace {

const std::string kData = std::string(TVZ_SOURCE_DIR) + "/tests/data/nrrd/";
const std::string kReject = std::string(TVZ_SOURCE_DIR) + "/tests/data/reject/nrrd/";

// The fixtures' pattern: x + 10 y + 100 z on 5 x 4 x 3.
float pattern(int64_t i) { return static_cast<float>(i % 5 + 10 * ((i / 5) % 4) + 100 * (i / 20)); }

void expect_scalar_pattern(const FieldData& f, float offset = 0) {
  ASSERT_EQ(f.components, 1);
  ASSERT_EQ(f.values.size(), 60u);
  for (int64_t i = 0; i < 60; ++i) ASSERT_EQ(f.values[i], pattern(i) + offset) << "voxel " << i;
}

void expect_dims_543(const Grid& g) {
  EXPECT_FALSE(g.rectilinear);
  EXPECT_EQ(g.dims[0], 5);
  EXPECT_EQ(g.dims[1], 4);
  EXPECT_EQ(g.dims[2], 3);
}

class TempDir {
 public:
  TempDir() : path_(fs::temp_directory_path() / ("tvz_test_nrrd_" + std::to_string(::getpid()))) {
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  fs::path path_;
};

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void spit(const std::string& path, const std::string& bytes) {
  // Removing first: rewriting a file in place through O_TRUNC makes ext4 flush it on close
  // (auto_da_alloc), which turned the prefix test from 0.5 s into 15 s.
  std::error_code ec;
  fs::remove(path, ec);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Opens and reads every step; the first error, or ok.
ErrorCode open_and_read_all(const std::string& path) {
  auto ds = open_dataset(path);
  if (!ds) return ds.code();
  for (size_t s = 0; s < (*ds)->step_count(); ++s)
    for (size_t k = 0; k < (*ds)->info().fields.size(); ++k) {
      auto f = (*ds)->read(s, k);
      if (!f) return f.code();
    }
  return ErrorCode::ok;
}

bool have_teem() { return std::system("command -v teem-unu > /dev/null 2>&1") == 0; }

}  // namespace

TEST(NrrdReader, AttachedRawWithSpacingsGivesDimsSpacingContentNameAndExactValues) {
  auto ds = open_ok(kData + "scalar_raw.nrrd");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  EXPECT_EQ(info.format, "nrrd");
  expect_dims_543(info.grid);
  EXPECT_EQ(info.grid.spacing, (std::array<double, 3>{0.5, 1, 2}));
  EXPECT_EQ(info.grid.origin, (std::array<double, 3>{0, 0, 0}));
  ASSERT_EQ(info.fields.size(), 1u);
  EXPECT_EQ(info.fields[0].name, "temperature");
  EXPECT_EQ(info.fields[0].stored, DType::f32);
  EXPECT_EQ(info.fields[0].components, 1);
  ASSERT_EQ(info.times, (std::vector<double>{0}));
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, AttachedGzipWithSpaceDirectionsGivesOriginSpacingAndExactValues) {
  auto ds = open_ok(kData + "scalar_gzip.nrrd");
  ASSERT_TRUE(ds);
  expect_dims_543(ds->info().grid);
  EXPECT_EQ(ds->info().grid.spacing, (std::array<double, 3>{0.5, 1, 2}));
  EXPECT_EQ(ds->info().grid.origin, (std::array<double, 3>{1, 2, 3}));
  EXPECT_EQ(ds->info().fields[0].name, "pressure");
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, DetachedHeaderReadsUint16DataFileNextToIt) {
  auto ds = open_ok(kData + "detached_u16.nhdr");
  ASSERT_TRUE(ds);
  expect_dims_543(ds->info().grid);
  EXPECT_EQ(ds->info().grid.spacing, (std::array<double, 3>{1, 2, 3}));
  EXPECT_EQ(ds->info().fields[0].stored, DType::u16);
  EXPECT_EQ(ds->info().fields[0].name, "value");
  ASSERT_EQ(ds->info().step_files.size(), 1u);
  EXPECT_EQ(fs::path(ds->info().step_files[0]).filename(), "detached_u16.raw");
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, BigEndianInt16IsByteSwapped) {
  auto ds = open_ok(kData + "bigendian_i16.nrrd");
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].stored, DType::i16);
  expect_scalar_pattern(read_ok(*ds), -150);
}

TEST(NrrdReader, BigEndianFloatGzipIsByteSwapped) {
  auto ds = open_ok(kData + "bigendian_f32_gzip.nrrd");
  ASSERT_TRUE(ds);
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, VectorKindAxisFirstGivesThreeInterleavedComponents) {
  auto ds = open_ok(kData + "vector_f32.nrrd");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  expect_dims_543(info.grid);
  EXPECT_EQ(info.grid.spacing, (std::array<double, 3>{0.25, 0.25, 0.25}));
  EXPECT_EQ(info.grid.origin, (std::array<double, 3>{-1, 0, 0.5}));
  EXPECT_EQ(info.fields[0].name, "velocity");
  EXPECT_EQ(info.fields[0].components, 3);
  const auto f = read_ok(*ds);
  ASSERT_EQ(f.components, 3);
  ASSERT_EQ(f.values.size(), 180u);
  for (int64_t i = 0; i < 60; ++i)
    for (int c = 0; c < 3; ++c) ASSERT_EQ(f.values[3 * i + c], pattern(i) + 1000 * c) << "voxel " << i << " component " << c;
}

TEST(NrrdReader, DoubleAsciiEncodingReadsExactValues) {
  auto ds = open_ok(kData + "double_ascii.nrrd");
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].stored, DType::f64);
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, DoubleHexEncodingReadsExactValues) {
  auto ds = open_ok(kData + "double_hex.nrrd");
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].stored, DType::f64);
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, FourthAxisOfKindTimeBecomesStepsWithAxisMinAndSpacing) {
  auto ds = open_ok(kData + "time_f32.nrrd");
  ASSERT_TRUE(ds);
  expect_dims_543(ds->info().grid);
  ASSERT_EQ(ds->info().times, (std::vector<double>{10, 10.5}));
  expect_scalar_pattern(read_ok(*ds, 0));
  expect_scalar_pattern(read_ok(*ds, 1), 1000);
  EXPECT_EQ(ds->read(2, 0).code(), ErrorCode::bad_argument);
  EXPECT_EQ(ds->read(0, 1).code(), ErrorCode::bad_argument);
}

TEST(NrrdReader, DataFileListJoinsOneSlicePerFile) {
  auto ds = open_ok(kData + "slices_list.nhdr");
  ASSERT_TRUE(ds);
  expect_dims_543(ds->info().grid);
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, DataFilePrintfRangeJoinsOneSlicePerFile) {
  auto ds = open_ok(kData + "slices_pattern.nhdr");
  ASSERT_TRUE(ds);
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, LineSkipThenByteSkipFindTheDataAfterAForeignHeader) {
  auto ds = open_ok(kData + "skip.nhdr");
  ASSERT_TRUE(ds);
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, CrlfLinesCommentsKeyValuesAndUnknownFieldsAreTolerated) {
  TempDir tmp;
  std::string data(240, '\0');
  for (int i = 0; i < 60; ++i) {
    const float v = pattern(i);
    std::memcpy(&data[4 * static_cast<size_t>(i)], &v, 4);
  }
  const std::string path = tmp.file("crlf.nrrd");
  spit(path, "NRRD0005\r\n# a comment\r\nmy key:=my: value\r\ntype: float\r\ndimension: 3\r\nsizes: 5 4 3\r\n"
             "sample units: \"K\"\r\nlabels: \"x\" \"y\" \"z\"\r\nendian: little\r\nencoding: raw\r\n\r\n" + data);
  auto ds = open_ok(path);
  ASSERT_TRUE(ds);
  EXPECT_EQ(ds->info().fields[0].units, "K");
  expect_scalar_pattern(read_ok(*ds));
}

TEST(NrrdReader, EveryTruncatedPrefixOfAttachedFilesIsRejected) {
  TempDir tmp;
  // (ascii is left out: a file cut inside its last number still parses.)
  for (const char* name : {"scalar_raw.nrrd", "scalar_gzip.nrrd", "vector_f32.nrrd", "double_hex.nrrd"}) {
    const std::string whole = slurp(kData + name);
    ASSERT_FALSE(whole.empty()) << name;
    const std::string path = tmp.file(std::string("prefix_") + name);
    for (size_t len = 0; len < whole.size(); ++len) {
      // Cutting only trailing whitespace (the hex file's last newline) leaves the data whole.
      if (whole.find_first_not_of(" \n", len) == std::string::npos) continue;
      spit(path, whole.substr(0, len));
      EXPECT_NE(open_and_read_all(path), ErrorCode::ok) << name << " cut to " << len << " bytes";
    }
    spit(path, whole);
    EXPECT_EQ(open_and_read_all(path), ErrorCode::ok) << name;
  }
}

namespace {

Grid test_grid() {
  Grid g;
  g.dims = {5, 4, 3};
  g.origin = {-1.5, 0.25, 1e-3};
  g.spacing = {0.5, 1.0 / 3.0, 2};
  return g;
}

FieldData test_field(int comps) {
  FieldData f;
  f.components = comps;
  for (int64_t i = 0; i < 60; ++i)
    for (int c = 0; c < comps; ++c) f.values.push_back(pattern(i) * 0.1f + 1000.f * c - 7.25f);
  return f;
}

void expect_same(const Dataset& ds, const Grid& g, const FieldData& want, const FieldData& got, const std::string& name) {
  expect_dims_543(ds.info().grid);
  EXPECT_EQ(ds.info().grid.spacing, g.spacing);
  EXPECT_EQ(ds.info().grid.origin, g.origin);
  EXPECT_EQ(ds.info().fields[0].name, name);
  EXPECT_EQ(got.components, want.components);
  ASSERT_EQ(got.values.size(), want.values.size());
  for (size_t i = 0; i < want.values.size(); ++i) ASSERT_EQ(got.values[i], want.values[i]) << "value " << i;
}

}  // namespace

TEST(NrrdWriter, ScalarAndVectorRoundTripExactlyThroughOpenNrrd) {
  TempDir tmp;
  const Grid g = test_grid();
  for (int comps : {1, 3}) {
    for (bool gzip : {false, true}) {
      const FieldData f = test_field(comps);
      const std::string path = tmp.file("w" + std::to_string(comps) + (gzip ? "g" : "r") + ".nrrd");
      ASSERT_TRUE(write_nrrd(path, g, NamedField{"lambda2", &f}, gzip).ok());
      auto ds = open_nrrd(path);
      ASSERT_TRUE(ds.ok()) << ds.error().message;
      auto got = (*ds)->read(0, 0);
      ASSERT_TRUE(got.ok()) << got.error().message;
      expect_same(**ds, g, f, *got, "lambda2");
      EXPECT_EQ(slurp(path).find(gzip ? "encoding: gzip" : "encoding: raw") != std::string::npos, true);
    }
  }
}

TEST(NrrdWriter, RejectsRectilinearGridsOddComponentCountsAndWrongSizes) {
  TempDir tmp;
  Grid rect = test_grid();
  rect.rectilinear = true;
  rect.coords = {std::vector<double>{0, 1, 2, 3, 4}, {0, 1, 2, 3}, {0, 1, 2}};
  const FieldData f = test_field(1);
  EXPECT_EQ(write_nrrd(tmp.file("r.nrrd"), rect, NamedField{"v", &f}).code(), ErrorCode::unsupported);
  FieldData two = test_field(1);
  two.components = 2;
  EXPECT_EQ(write_nrrd(tmp.file("c.nrrd"), test_grid(), NamedField{"v", &two}).code(), ErrorCode::unsupported);
  FieldData small = test_field(1);
  small.values.pop_back();
  EXPECT_EQ(write_nrrd(tmp.file("s.nrrd"), test_grid(), NamedField{"v", &small}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_nrrd(tmp.file("n.nrrd"), test_grid(), NamedField{"v", nullptr}).code(), ErrorCode::bad_argument);
  EXPECT_FALSE(fs::exists(tmp.file("r.nrrd")) || fs::exists(tmp.file("c.nrrd")) || fs::exists(tmp.file("s.nrrd")));
}

TEST(NrrdWriter, TeemReadsWrittenFilesAndItsResaveReadsBackExactly) {
  if (!have_teem()) GTEST_SKIP() << "teem-unu not installed (Debian package teem-apps)";
  TempDir tmp;
  const Grid g = test_grid();
  for (int comps : {1, 3}) {
    const FieldData f = test_field(comps);
    const std::string path = tmp.file("t" + std::to_string(comps) + ".nrrd");
    const std::string resaved = tmp.file("t" + std::to_string(comps) + "_teem.nrrd");
    ASSERT_TRUE(write_nrrd(path, g, NamedField{"vel", &f}, true).ok());
    ASSERT_EQ(std::system(("teem-unu head " + path + " > /dev/null 2>&1").c_str()), 0);
    ASSERT_EQ(std::system(("teem-unu save -i " + path + " -f nrrd -e raw -o " + resaved + " > /dev/null 2>&1").c_str()), 0);
    auto ds = open_nrrd(resaved);
    ASSERT_TRUE(ds.ok()) << ds.error().message;
    auto got = (*ds)->read(0, 0);
    ASSERT_TRUE(got.ok()) << got.error().message;
    expect_same(**ds, g, f, *got, "vel");
  }
}

// `unu make -s 3 X Y Z` writes a vector volume with no kinds field; it used to be refused as
// ambiguous. Axis 0 of 3 samples without a spacing or space direction is read as the components,
// and the dataset carries a notice saying so (the command line prints it on stderr).
TEST(NrrdReader, FourDWithoutKindsAndAFirstAxisOfThreeIsReadAsAThreeVectorFieldWithANotice) {
  const std::string header = slurp(kData + "vector_nokinds.nrrd").substr(0, 200);
  ASSERT_EQ(header.find("kinds"), std::string::npos) << "the fixture must have no kinds";
  ASSERT_NE(header.find("sizes: 3 5 4 3\n"), std::string::npos);
  auto ds = open_ok(kData + "vector_nokinds.nrrd");
  ASSERT_TRUE(ds);
  const auto& info = ds->info();
  expect_dims_543(info.grid);
  EXPECT_EQ(info.times.size(), 1u);
  ASSERT_EQ(info.fields.size(), 1u);
  EXPECT_EQ(info.fields[0].components, 3);
  ASSERT_EQ(info.notices.size(), 1u);
  EXPECT_NE(info.notices[0].find("vector_nokinds.nrrd: no \"kinds\" field; axis 0"), std::string::npos) << info.notices[0];
  EXPECT_NE(info.notices[0].find("3-vector field on a 5 x 4 x 3 grid"), std::string::npos) << info.notices[0];
  const auto f = read_ok(*ds);
  ASSERT_EQ(f.components, 3);
  ASSERT_EQ(f.values.size(), 180u);
  for (int64_t i = 0; i < 60; ++i)
    for (int c = 0; c < 3; ++c) ASSERT_EQ(f.values[3 * i + c], pattern(i) + 1000 * c) << "voxel " << i << " component " << c;
  // Files whose layout the header states carry no notice.
  for (const char* name : {"vector_f32.nrrd", "time_f32.nrrd", "scalar_raw.nrrd"}) {
    auto other = open_ok(kData + name);
    ASSERT_TRUE(other);
    EXPECT_TRUE(other->info().notices.empty()) << name;
  }
}

TEST(NrrdReader, FourDWithoutKindsStaysRefusedWhereTheLayoutIsAmbiguous) {
  const std::map<std::string, std::string> why = {
      {"ambiguous_4d.nrrd", "axis 0 has 3 samples but a spacing"},
      {"ambiguous_4d_direction_first.nrrd", "axis 0 has 3 samples but a space direction"},
      {"ambiguous_4d_first_axis_5.nrrd", "axis 0 has 5 samples"},
      {"ambiguous_4d_three_last.nrrd", "axis 0 has 5 samples"},
      {"ambiguous_5d.nrrd", "dimension 5 without \"kinds\""},
  };
  for (const auto& [name, reason] : why) {
    auto ds = open_dataset(kReject + name);
    ASSERT_FALSE(ds.ok()) << name;
    EXPECT_EQ(ds.code(), ErrorCode::unsupported) << name;
    EXPECT_NE(ds.error().message.find(reason), std::string::npos) << ds.error().message;
    EXPECT_NE(ds.error().message.find("unu axinfo -k"), std::string::npos) << ds.error().message;
  }
}

// The sizes a detached header's data file falls short of are written in the header, so the
// message names the header the user opened (and the data file too).
TEST(NrrdReader, DetachedHeaderSizeErrorsNameTheHeaderAndTheDataFile) {
  auto lying = open_dataset(kReject + "lying_sizes.nhdr");
  ASSERT_FALSE(lying.ok());
  EXPECT_EQ(lying.code(), ErrorCode::truncated);
  const std::string& m = lying.error().message;
  EXPECT_TRUE(m.starts_with(kReject + "lying_sizes.nhdr: data file ")) << m;
  EXPECT_NE(m.find("lying_sizes.raw: raw data at offset 0: 160 bytes, the header needs 240"), std::string::npos) << m;

  // Found short only when read (ascii text long enough for the open check, too few values).
  TempDir tmp;
  std::string text;
  for (int i = 0; i < 30; ++i) text += std::to_string(i) + " ";
  spit(tmp.file("few.txt"), text + std::string(80, ' '));
  spit(tmp.file("few.nhdr"), "NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nencoding: ascii\ndata file: few.txt\n");
  auto ds = open_ok(tmp.file("few.nhdr"));
  ASSERT_TRUE(ds);
  auto r = ds->read(0, 0);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.code(), ErrorCode::truncated);
  EXPECT_TRUE(r.error().message.starts_with(tmp.file("few.nhdr") + ": data file " + tmp.file("few.txt") + ": ascii data holds 30 values"))
      << r.error().message;
  // An attached file's messages name it once.
  spit(tmp.file("few.nrrd"), "NRRD0004\ntype: float\ndimension: 3\nsizes: 5 4 3\nencoding: ascii\n\n" + text + std::string(80, ' '));
  auto attached = open_ok(tmp.file("few.nrrd"));
  ASSERT_TRUE(attached);
  auto ra = attached->read(0, 0);
  ASSERT_FALSE(ra.ok());
  EXPECT_TRUE(ra.error().message.starts_with(tmp.file("few.nrrd") + ": ascii data holds 30 values")) << ra.error().message;
}
