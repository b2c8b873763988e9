// The GL-free parts of the viewer's presenter (viewer/presenter.hpp): letterboxing, render size
// under --max-size, and the screenshot bytes' round trip through write_png.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "formats/image.hpp"
#include "viewer/presenter.hpp"

namespace {

using tvz::viewer::fit_render_size;
using tvz::viewer::letterbox;

TEST(ViewerPresenter, LetterboxOfEqualSizesIsTheWholeFramebuffer) {
  EXPECT_EQ(letterbox(640, 360, 640, 360), (std::array<int, 4>{0, 0, 640, 360}));
}

TEST(ViewerPresenter, LetterboxKeepsTheAspectAndCentres) {
  // 2:1 image in a square framebuffer: bars above and below.
  EXPECT_EQ(letterbox(200, 100, 400, 400), (std::array<int, 4>{0, 100, 400, 200}));
  // 1:2 image in a 4:3 framebuffer: bars left and right.
  EXPECT_EQ(letterbox(100, 200, 400, 300), (std::array<int, 4>{125, 0, 150, 300}));
  EXPECT_EQ(letterbox(0, 10, 10, 10), (std::array<int, 4>{0, 0, 0, 0}));
}

TEST(ViewerPresenter, RenderSizeFitsInTheMaximumWithTheAspectKept) {
  EXPECT_EQ(fit_render_size(640, 360, 1920, 1080), (std::array<int, 2>{640, 360}));
  EXPECT_EQ(fit_render_size(3840, 2160, 1920, 1080), (std::array<int, 2>{1920, 1080}));
  EXPECT_EQ(fit_render_size(1000, 3000, 1920, 1080), (std::array<int, 2>{360, 1080}));
  const auto tiny = fit_render_size(16384, 1, 100, 100);
  EXPECT_EQ(tiny[0], 100);
  EXPECT_EQ(tiny[1], 1);
}

TEST(ViewerPresenter, ScreenshotBytesSurviveWritePngExactly) {
  // image_from_rgb8_bottom_up decodes sRGB bytes to linear; write_png encodes them again with
  // lround(srgb_encode(v) * 255): every byte value must come back unchanged.
  for (int v = 0; v < 256; ++v) {
    const float lin = tvz::formats::srgb_decode(static_cast<float>(v) / 255.0f);
    EXPECT_EQ(std::lround(std::clamp(tvz::formats::srgb_encode(lin), 0.0f, 1.0f) * 255.0f), v) << "byte " << v;
  }
}

TEST(ViewerPresenter, ScreenshotRowsAreFlippedToTopFirst) {
  // 1 x 2 image, bottom row first as glReadPixels gives it: bottom red, top blue.
  const std::vector<uint8_t> rgb{255, 0, 0, 0, 0, 255};
  const auto img = tvz::viewer::image_from_rgb8_bottom_up(rgb, 1, 2);
  ASSERT_EQ(img.width, 1);
  ASSERT_EQ(img.height, 2);
  EXPECT_EQ(img.pixels[2], 1.0f);  // row 0 (top): blue
  EXPECT_EQ(img.pixels[4], 1.0f);  // row 1 (bottom): red
  EXPECT_EQ(img.pixels[3], 1.0f);
  EXPECT_TRUE(tvz::viewer::image_from_rgb8_bottom_up(rgb, 2, 2).pixels.empty()) << "size mismatch gives an empty image";
}

}  // namespace
