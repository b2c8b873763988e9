// The must-reject folders (zstd's tests/golden-decompression-errors habit): every file in
// tests/data/reject/<format>/ is listed in that folder's EXPECTED with the error code it must
// get, from open_dataset or at the latest when its steps and fields are read, and the message
// must name the file. `support` marks data that listed files refer to; it is not opened itself.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "formats/dataset.hpp"

namespace fs = std::filesystem;
using namespace tvz;

namespace {

Status open_and_read_all(const std::string& path) {
  auto ds = formats::open_dataset(path);
  if (!ds.ok()) return ds.status();
  for (size_t s = 0; s < (*ds)->step_count(); ++s)
    for (size_t f = 0; f < (*ds)->info().fields.size(); ++f) {
      auto v = (*ds)->read(s, f);
      if (!v.ok()) return v.status();
    }
  return {};
}

void check_folder(const fs::path& dir) {
  std::ifstream list(dir / "EXPECTED");
  ASSERT_TRUE(list) << "missing " << (dir / "EXPECTED");
  std::map<std::string, std::string> expected;
  std::string line;
  while (std::getline(list, line)) {
    std::istringstream ls(line);
    std::string file, code;
    if (ls >> file >> code) expected[file] = code;
  }
  ASSERT_GE(expected.size(), 10u) << dir;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (e.is_regular_file() && name != "EXPECTED") {
      EXPECT_TRUE(expected.count(name)) << dir.filename() << "/" << name << " is not listed in EXPECTED";
    }
  }
  int checked = 0;
  for (const auto& [file, code] : expected) {
    SCOPED_TRACE(dir.filename().string() + "/" + file);
    ASSERT_TRUE(fs::exists(dir / file)) << "listed in EXPECTED but missing";
    if (code == "support") continue;
    const Status st = open_and_read_all((dir / file).string());
    ASSERT_FALSE(st.ok()) << "accepted a file that must be rejected";
    EXPECT_EQ(std::string(error_code_name(st.code())), code) << st.message();
    EXPECT_NE(st.message().find(file), std::string::npos) << "the message should name the file: " << st.message();
    ++checked;
  }
  EXPECT_GE(checked, 10) << dir;
}

}  // namespace

class RejectFolder : public ::testing::TestWithParam<std::string> {};

TEST_P(RejectFolder, EveryFileFailsWithItsListedCodeNamingTheFile) {
  check_folder(fs::path(TVZ_SOURCE_DIR) / "tests/data/reject" / GetParam());
}

INSTANTIATE_TEST_SUITE_P(Formats, RejectFolder, ::testing::Values("raw_json", "nrrd", "opendx", "vtk"),
                         [](const auto& info) { return info.param; });

TEST(RejectFolders, EveryFormatFolderIsCovered) {
  std::set<std::string> covered{"raw_json", "nrrd", "opendx", "vtk"};
  for (const auto& e : fs::directory_iterator(fs::path(TVZ_SOURCE_DIR) / "tests/data/reject"))
    EXPECT_TRUE(covered.count(e.path().filename().string())) << e.path() << " has no test instance";
}
