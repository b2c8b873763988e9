// EXR and PNG output: exact float round trip, sRGB encoding, and bad arguments.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "formats/image.hpp"

using namespace tvz;
using namespace tvz::formats;

namespace {
ImageRGBA gradient_image(int w, int h) {
  ImageRGBA img{w, h, std::vector<float>(static_cast<size_t>(w * h * 4))};
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      float* p = &img.pixels[static_cast<size_t>((y * w + x) * 4)];
      p[0] = static_cast<float>(x) / (w - 1);
      p[1] = static_cast<float>(y) / (h - 1);
      p[2] = 0.123456789f * (x % 3);
      p[3] = 1.0f;
    }
  return img;
}
std::string tmp(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("tvz_test_image_" + std::to_string(::getpid()) + name)).string();
}
}  // namespace

TEST(Image, ExrRoundTripIsBitExactForFloatChannels) {
  auto img = gradient_image(17, 9);
  img.pixels[5] = 1e-30f;
  img.pixels[6] = 65504.5f;  // beyond half range: must survive as float
  const auto path = tmp("a.exr");
  ASSERT_TRUE(write_exr(path, img).ok());
  auto back = read_exr(path);
  ASSERT_TRUE(back.ok()) << back.error().message;
  EXPECT_EQ(back->width, 17);
  EXPECT_EQ(back->height, 9);
  EXPECT_EQ(back->pixels, img.pixels);
}

TEST(Image, PngIsSrgbEncodedAndRoundTripsWithinQuantization) {
  auto img = gradient_image(32, 8);
  const auto path = tmp("a.png");
  ASSERT_TRUE(write_png(path, img).ok());
  auto back = read_png(path);
  ASSERT_TRUE(back.ok()) << back.error().message;
  ASSERT_EQ(back->pixels.size(), img.pixels.size());
  double worst = 0;
  for (size_t i = 0; i < img.pixels.size(); ++i) {
    // One 8-bit step in sRGB space, measured back in linear space.
    const float enc = srgb_encode(img.pixels[i]);
    const double tol = srgb_decode(std::min(1.0f, enc + 0.5f / 255)) - srgb_decode(std::max(0.0f, enc - 0.5f / 255));
    const double err = std::abs(back->pixels[i] - img.pixels[i]);
    EXPECT_LE(err, tol + 1e-6) << "index " << i;
    worst = std::max(worst, err);
  }
  EXPECT_GT(worst, 0.0);  // 8-bit quantization does show
}

TEST(Image, SrgbTransferIsMonotoneAndInverse) {
  EXPECT_FLOAT_EQ(srgb_encode(0.0f), 0.0f);
  EXPECT_FLOAT_EQ(srgb_encode(1.0f), 1.0f);
  EXPECT_NEAR(srgb_encode(0.5f), 0.735357f, 1e-5);
  EXPECT_EQ(srgb_encode(std::nanf("")), 0.0f);
  float prev = -1;
  for (int i = 0; i <= 1000; ++i) {
    const float x = i / 1000.0f, e = srgb_encode(x);
    EXPECT_GT(e, prev);
    EXPECT_NEAR(srgb_decode(e), x, 1e-6);
    prev = e;
  }
}

TEST(Image, RejectsEmptyOrInconsistentImages) {
  ImageRGBA bad{4, 4, std::vector<float>(10)};
  EXPECT_EQ(write_png(tmp("b.png"), bad).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_exr(tmp("b.exr"), ImageRGBA{}).code(), ErrorCode::bad_argument);
  EXPECT_EQ(write_png("/nonexistent-dir/x.png", gradient_image(2, 2)).code(), ErrorCode::io);
  EXPECT_FALSE(read_png(tmp("missing.png")).ok());
  EXPECT_FALSE(read_exr(tmp("missing.exr")).ok());
}
