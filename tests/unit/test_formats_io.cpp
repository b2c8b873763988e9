// formats/io.hpp's SpillFile: the scratch file behind the TSP spills of tvz convert.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <numeric>
#include <string>
#include <vector>

#include "formats/io.hpp"

namespace {

using tvz::ErrorCode;
using tvz::formats::SpillFile;

std::string tmp(const char* name) {
  return (std::filesystem::temp_directory_path() / ("tvz_io_" + std::to_string(::getpid()) + "_" + name)).string();
}

TEST(SpillFile, WritesAndReadsAtOffsetsAndRemovesItself) {
  const auto path = tmp("spill");
  {
    auto f = SpillFile::create(path);
    ASSERT_TRUE(f.ok()) << f.error().message;
    EXPECT_TRUE(std::filesystem::exists(path));
    std::vector<uint8_t> a(1000), b(300);
    std::iota(a.begin(), a.end(), uint8_t{1});
    std::iota(b.begin(), b.end(), uint8_t{77});
    ASSERT_TRUE(f->write(b.data(), b.size(), 5000).ok());  // out of order, leaves a hole
    ASSERT_TRUE(f->write(a.data(), a.size(), 0).ok());
    std::vector<uint8_t> ra(a.size()), rb(b.size()), hole(16, 0xff);
    ASSERT_TRUE(f->read(ra.data(), ra.size(), 0).ok());
    ASSERT_TRUE(f->read(rb.data(), rb.size(), 5000).ok());
    ASSERT_TRUE(f->read(hole.data(), hole.size(), 2000).ok());
    EXPECT_EQ(ra, a);
    EXPECT_EQ(rb, b);
    EXPECT_EQ(hole, std::vector<uint8_t>(16, 0)) << "a hole reads as zeros";
    // Reading past the end is an io error naming the file and the offset, not a short read.
    auto past = f->read(rb.data(), rb.size(), 5200);
    EXPECT_EQ(past.code(), ErrorCode::io);
    EXPECT_NE(past.error().message.find(path), std::string::npos) << past.error().message;
    EXPECT_NE(past.error().message.find("offset"), std::string::npos) << past.error().message;
    SpillFile moved(std::move(*f));  // the moved-from object must not remove the file
    EXPECT_TRUE(std::filesystem::exists(path));
  }
  EXPECT_FALSE(std::filesystem::exists(path)) << "removed when the object goes away";
}

TEST(SpillFile, CreateInAMissingFolderIsAnIoError) {
  auto f = SpillFile::create(tmp("no_such_dir") + "/spill");
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.error().code, ErrorCode::io);
}

}  // namespace
