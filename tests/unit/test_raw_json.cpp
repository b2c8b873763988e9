// The raw + JSON descriptor reader: every documented option, and rejection of bad descriptors.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>

#include "formats/dataset.hpp"
#include "formats/raw_json.hpp"

namespace fs = std::filesystem;
using namespace tvz;
using namespace tvz::formats;

namespace {

fs::path fresh_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("tvz_test_raw_json_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void write_text(const fs::path& p, const std::string& s) { std::ofstream(p) << s; }

template <class T>
void write_raw(const fs::path& p, const std::vector<T>& v, bool big_endian = false) {
  std::ofstream out(p, std::ios::binary);
  for (T x : v) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &x, sizeof(T));
    if (big_endian) std::reverse(b, b + sizeof(T));
    out.write(reinterpret_cast<const char*>(b), sizeof(T));
  }
}

// value(i, j, k) = i + 10 j + 100 k, the pattern used throughout the reader tests.
float pattern(int i, int j, int k) { return static_cast<float>(i + 10 * j + 100 * k); }

}  // namespace

TEST(RawJson, ReadsScalarF64BigEndianWithPatternStepsAndTimes) {
  const auto d = fresh_dir("f64be");
  for (int s = 0; s < 3; ++s) {
    std::vector<double> v;
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 4; ++j)
        for (int i = 0; i < 5; ++i) v.push_back(pattern(i, j, k) + 1000.0 * s);
    char name[32];
    std::snprintf(name, sizeof name, "p_%03d.raw", s + 7);
    write_raw(d / name, v, /*big_endian=*/true);
  }
  write_text(d / "dataset.json", R"({"dims": [5, 4, 3], "dtype": "f64", "endian": "big",
    "origin": [1, 2, 3], "spacing": [0.5, 0.25, 2],
    "fields": [{"name": "pressure", "units": "Pa"}],
    "time": {"start": 0.5, "step": 0.1}, "step_count": 3, "first_step": 7, "steps": "p_%03d.raw"})");
  auto ds = open_dataset((d / "dataset.json").string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  const auto& info = (*ds)->info();
  EXPECT_EQ(info.format, "raw+json");
  EXPECT_EQ(info.grid.dims, (std::array<int64_t, 3>{5, 4, 3}));
  EXPECT_FALSE(info.grid.rectilinear);
  EXPECT_DOUBLE_EQ(info.grid.position(0, 4), 3.0);
  EXPECT_DOUBLE_EQ(info.grid.position(2, 2), 7.0);
  ASSERT_EQ(info.times.size(), 3u);
  EXPECT_DOUBLE_EQ(info.times[2], 0.7);
  EXPECT_EQ(info.fields[0].units, "Pa");
  EXPECT_EQ(info.fields[0].stored, DType::f64);
  auto f = (*ds)->read(2, 0);
  ASSERT_TRUE(f.ok()) << f.error().message;
  EXPECT_EQ(f->values[(2 * 4 + 3) * 5 + 4], pattern(4, 3, 2) + 2000.0f);
}

TEST(RawJson, ReadsTwoFieldsVectorComponentInterleavedAndRectilinearCoordsFromFiles) {
  const auto d = fresh_dir("vec");
  const int nx = 4, ny = 3, nz = 2, n = nx * ny * nz;
  std::vector<float> step;
  for (int i = 0; i < n; ++i) step.push_back(static_cast<float>(-i));  // scalar "p"
  for (int c = 0; c < 3; ++c)                                         // vector, component planes
    for (int i = 0; i < n; ++i) step.push_back(static_cast<float>(i + 1000 * c));
  write_raw(d / "s0.raw", step);
  write_text(d / "x.txt", "0 1 3 7\n");
  write_raw(d / "y.f64", std::vector<double>{-1, 0, 0.5});
  write_text(d / "dataset.json", R"({"dims": [4, 3, 2], "dtype": "float32",
    "coordinates": {"x": "x.txt", "y": {"file": "y.f64", "dtype": "f64"}, "z": [0, 0.1]},
    "fields": [{"name": "p"}, {"name": "velocity", "components": 3, "interleave": "component"}],
    "steps": ["s0.raw"]})");
  auto ds = open_dataset((d / "dataset.json").string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  const auto& g = (*ds)->info().grid;
  EXPECT_TRUE(g.rectilinear);
  EXPECT_EQ(g.coords[0], (std::vector<double>{0, 1, 3, 7}));
  EXPECT_EQ(g.coords[1], (std::vector<double>{-1, 0, 0.5}));
  EXPECT_DOUBLE_EQ(g.upper(2), 0.1);
  auto p = (*ds)->read(0, 0);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->values[5], -5.0f);
  auto v = (*ds)->read(0, 1);
  ASSERT_TRUE(v.ok()) << v.error().message;
  ASSERT_EQ(v->components, 3);
  EXPECT_EQ(v->values[3 * 7 + 0], 7.0f);  // interleaved on read: u v w per voxel
  EXPECT_EQ(v->values[3 * 7 + 2], 2007.0f);
  EXPECT_EQ((*ds)->read(1, 0).code(), ErrorCode::bad_argument);
}

TEST(RawJson, ReadsU16I16U8) {
  const auto d = fresh_dir("ints");
  write_raw(d / "a.raw", std::vector<uint16_t>{0, 1, 65535, 7, 8, 9, 10, 11});
  write_raw(d / "b.raw", std::vector<int16_t>{-32768, 1, 32767, 7, 8, 9, 10, 11});
  write_raw(d / "c.raw", std::vector<uint8_t>{0, 1, 255, 7, 8, 9, 10, 11});
  for (auto [t, f, hi] : {std::tuple{"u16", "a.raw", 65535.0f}, {"i16", "b.raw", 32767.0f}, {"u8", "c.raw", 255.0f}}) {
    write_text(d / "d.json", std::string(R"({"dims":[2,2,2],"dtype":")") + t + R"(","fields":[{"name":"v"}],"steps":[")" + f + "\"]}");
    auto ds = open_dataset((d / "d.json").string());
    ASSERT_TRUE(ds.ok()) << t << ": " << ds.error().message;
    auto v = (*ds)->read(0, 0);
    ASSERT_TRUE(v.ok());
    EXPECT_EQ(v->values[2], hi) << t;
  }
}

// A binary coordinate file given as {"file"} alone is read with the descriptor's dtype and
// endianness; "dtype" and "endian" override them; a misspelt "endian" is an error, not "little".
TEST(RawJson, BinaryCoordinateFilesDefaultToTheDescriptorsDtypeAndEndian) {
  const auto d = fresh_dir("coordbin");
  write_raw(d / "s.raw", std::vector<float>(4 * 3 * 2, 2.5f), /*big_endian=*/true);
  write_raw(d / "x.f32", std::vector<float>{0, 0.5f, 2, 4.25f}, /*big_endian=*/true);
  write_raw(d / "y.f64", std::vector<double>{-3, -1, 1e-3});
  const std::string head = R"({"dims": [4, 3, 2], "dtype": "f32", "endian": "big", "fields": [{"name": "t"}], "steps": ["s.raw"],
    "coordinates": {"x": {"file": "x.f32"}, "z": [0, 7], "y": )";
  write_text(d / "d.json", head + R"({"file": "y.f64", "dtype": "f64", "endian": "little"}}})");
  auto ds = open_dataset((d / "d.json").string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  const auto& g = (*ds)->info().grid;
  EXPECT_EQ(g.coords[0], (std::vector<double>{0, 0.5, 2, 4.25}));
  EXPECT_EQ(g.coords[1], (std::vector<double>{-3, -1, 1e-3}));
  auto v = (*ds)->read(0, 0);
  ASSERT_TRUE(v.ok()) << v.error().message;
  EXPECT_EQ(v->values[23], 2.5f);

  write_text(d / "d.json", head + R"({"file": "y.f64", "dtype": "f64", "endian": "bigg"}}})");
  auto bad = open_dataset((d / "d.json").string());
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.code(), ErrorCode::syntax) << bad.error().message;
  EXPECT_NE(bad.error().message.find("coordinates.y"), std::string::npos) << bad.error().message;
  write_text(d / "d.json", head + R"({"file": "y.f64", "dtype": "f16"}}})");
  EXPECT_EQ(open_dataset((d / "d.json").string()).code(), ErrorCode::bad_dtype);
}

// The two-byte integer types swap bytes on a big-endian descriptor, header_bytes are skipped in
// every data file, and a field may live in step files of its own (a pattern) beside the shared ones.
TEST(RawJson, BigEndianIntegersHeaderBytesAndPerFieldStepFiles) {
  const auto d = fresh_dir("perfield");
  const std::string header(16, '#');
  for (int s = 0; s < 2; ++s) {
    std::vector<int16_t> p;
    std::vector<uint16_t> q;
    for (int i = 0; i < 8; ++i) p.push_back(static_cast<int16_t>(-300 * i - s)), q.push_back(static_cast<uint16_t>(60000 + i + 10 * s));
    // Big-endian 16-bit values after a 16-byte header, written byte by byte.
    std::ofstream ps(d / ("shared_" + std::to_string(s) + ".raw"), std::ios::binary);
    std::ofstream qs(d / ("q_" + std::to_string(s) + ".raw"), std::ios::binary);
    ps << header;
    qs << header;
    for (int16_t x : p) ps.put(static_cast<char>((static_cast<uint16_t>(x) >> 8) & 0xFF)).put(static_cast<char>(x & 0xFF));
    for (uint16_t x : q) qs.put(static_cast<char>(x >> 8)).put(static_cast<char>(x & 0xFF));
  }
  for (const char* dt : {"i16", "u16"}) {
    // Both fields share the file dtype; read the shared file as i16 and the per-field one as u16
    // in two descriptors, so each type's swap is checked on values that need all 16 bits.
    write_text(d / "d.json", std::string(R"({"dims": [2, 2, 2], "dtype": ")") + dt + R"(", "endian": "big", "header_bytes": 16,
      "fields": [{"name": "p"}, {"name": "q", "steps": "q_%d.raw"}], "steps": "shared_%d.raw", "step_count": 2})");
    auto ds = open_dataset((d / "d.json").string());
    ASSERT_TRUE(ds.ok()) << dt << ": " << ds.error().message;
    auto p = (*ds)->read(1, 0);
    auto q = (*ds)->read(1, 1);
    ASSERT_TRUE(p.ok() && q.ok()) << dt;
    const bool is_signed = std::string(dt) == "i16";
    // -300*7-1 = -2101 as i16 is 0xF7CB; read as u16 that is 63435.
    EXPECT_EQ(p->values[7], is_signed ? -2101.0f : 63435.0f) << dt;
    // 60017 as u16 is 0xEA71; read as i16 that is -5519.
    EXPECT_EQ(q->values[7], is_signed ? -5519.0f : 60017.0f) << dt;
  }
}

TEST(RawJson, RejectsBadDescriptorsWithTypedErrors) {
  const auto d = fresh_dir("bad");
  write_raw(d / "s.raw", std::vector<float>(8, 1.0f));
  struct Case {
    const char* json;
    ErrorCode code;
  };
  const Case cases[] = {
      {R"({"dims": [2, 2], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::syntax},
      {R"({"dims": [2, 2, 0], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::bad_dims},
      {R"({"dims": [2, -2, 2], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::bad_dims},
      {R"({"dims": [1048576, 1048576, 1048576], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::bad_dims},
      {R"({"dims": [2, 2, 2], "dtype": "f16", "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::bad_dtype},
      {R"({"dims": [2, 2, 3], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::truncated},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": ["missing.raw"]})", ErrorCode::io},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": ["s.raw"], "time": [0, 1]})", ErrorCode::bad_dims},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": ["s.raw", "s.raw"], "time": [1, 0]})", ErrorCode::non_monotone},
      {R"({"dims": [2, 2, 2], "coordinates": {"x": [0, 0], "y": [0, 1], "z": [0, 1]}, "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::non_monotone},
      {R"({"dims": [2, 2, 2], "coordinates": {"x": [0, 1, 2], "y": [0, 1], "z": [0, 1]}, "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::bad_dims},
      {R"({"dims": [2, 2, 2], "spacing": [1, 0, 1], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::non_monotone},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v", "components": 2}], "steps": ["s.raw"]})", ErrorCode::unsupported},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": "s_%d_%d.raw", "step_count": 1})", ErrorCode::syntax},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": "s_%s.raw", "step_count": 1})", ErrorCode::syntax},
      {R"({"version": 2, "dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": ["s.raw"]})", ErrorCode::bad_version},
      {R"({"dims": [2, 2, 2], "fields": [{"name": "v"}], "steps": ["s.raw"])", ErrorCode::syntax},
      {R"([1, 2, 3])", ErrorCode::syntax},
  };
  for (const auto& c : cases) {
    write_text(d / "d.json", c.json);
    auto ds = open_dataset((d / "d.json").string());
    ASSERT_FALSE(ds.ok()) << c.json;
    EXPECT_STREQ(error_code_name(ds.code()), error_code_name(c.code)) << c.json << "\n -> " << ds.error().message;
    EXPECT_NE(ds.error().message.find("d.json"), std::string::npos) << "message should name the file: " << ds.error().message;
  }
}

TEST(RawJson, NanCoordinateInTextFileIsRejected) {
  const auto d = fresh_dir("nan");
  write_raw(d / "s.raw", std::vector<float>(8, 1.0f));
  write_text(d / "x.txt", "0 nan\n");
  write_text(d / "d.json", R"({"dims": [2, 2, 2], "coordinates": {"x": "x.txt", "y": [0, 1], "z": [0, 1]}, "fields": [{"name": "v"}], "steps": ["s.raw"]})");
  EXPECT_EQ(open_dataset((d / "d.json").string()).code(), ErrorCode::not_finite);
}

TEST(RawJson, WriterRoundTripsThroughTheReader) {
  const auto d = fresh_dir("writer");
  DatasetInfo info;
  info.grid.dims = {3, 2, 2};
  info.grid.rectilinear = true;
  info.grid.coords = {std::vector<double>{0, 1, 5}, std::vector<double>{0, 2}, std::vector<double>{-1, 1}};
  info.fields = {{"velocity", 3, "m/s", DType::f32}, {"t", 1, "K", DType::f32}};
  info.times = {0.0, 0.5};
  auto w = RawJsonWriter::create((d / "out.json").string(), info);
  ASSERT_TRUE(w.ok());
  for (size_t s = 0; s < 2; ++s) {
    FieldData v{3, std::vector<float>(36)}, t{1, std::vector<float>(12)};
    for (size_t i = 0; i < 36; ++i) v.values[i] = static_cast<float>(i) + 100.0f * s;
    for (size_t i = 0; i < 12; ++i) t.values[i] = -static_cast<float>(i);
    ASSERT_TRUE(w->write_step(s, {v, t}).ok());
  }
  EXPECT_FALSE(fs::exists(d / "out.json")) << "the descriptor appears only when the series is complete";
  ASSERT_TRUE(w->finish().ok());
  auto ds = open_dataset((d / "out.json").string());
  ASSERT_TRUE(ds.ok()) << ds.error().message;
  EXPECT_EQ((*ds)->info().grid.coords[0], info.grid.coords[0]);
  EXPECT_EQ((*ds)->info().fields[0].units, "m/s");
  auto v = (*ds)->read(1, 0);
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(v->values[35], 135.0f);
  auto t = (*ds)->read(1, 1);
  ASSERT_TRUE(t.ok());
  EXPECT_EQ(t->values[11], -11.0f);
}

