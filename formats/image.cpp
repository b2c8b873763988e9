#include "formats/image.hpp"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>
#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>

namespace tvz::formats {

float srgb_encode(float x) {
  if (!(x > 0.0f)) return 0.0f;  // also maps NaN to 0
  if (x >= 1.0f) return 1.0f;
  return x <= 0.0031308f ? 12.92f * x : 1.055f * std::pow(x, 1.0f / 2.4f) - 0.055f;
}

float srgb_decode(float y) {
  if (!(y > 0.0f)) return 0.0f;
  if (y >= 1.0f) return 1.0f;
  return y <= 0.04045f ? y / 12.92f : std::pow((y + 0.055f) / 1.055f, 2.4f);
}

static Status check_image(const std::string& path, const ImageRGBA& img) {
  if (img.width <= 0 || img.height <= 0 ||
      img.pixels.size() != static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4)
    return {ErrorCode::bad_argument, path + ": image has size " + std::to_string(img.width) + "x" +
                                         std::to_string(img.height) + " and " + std::to_string(img.pixels.size()) +
                                         " floats, expected width*height*4 > 0"};
  return {};
}

Status write_exr(const std::string& path, const ImageRGBA& img) {
  TVZ_TRY(check_image(path, img));
  try {
    Imf::Header header(img.width, img.height);
    header.compression() = Imf::ZIP_COMPRESSION;
    Imf::FrameBuffer fb;
    const size_t xs = 4 * sizeof(float), ys = xs * static_cast<size_t>(img.width);
    const char* names[4] = {"R", "G", "B", "A"};
    char* base = reinterpret_cast<char*>(const_cast<float*>(img.pixels.data()));
    for (int c = 0; c < 4; ++c) {
      header.channels().insert(names[c], Imf::Channel(Imf::FLOAT));
      fb.insert(names[c], Imf::Slice(Imf::FLOAT, base + c * sizeof(float), xs, ys));
    }
    Imf::OutputFile out(path.c_str(), header);
    out.setFrameBuffer(fb);
    out.writePixels(img.height);
  } catch (const std::exception& e) {
    return {ErrorCode::io, path + ": cannot write EXR: " + e.what()};
  }
  return {};
}

Result<ImageRGBA> read_exr(const std::string& path) {
  try {
    Imf::InputFile in(path.c_str());
    const auto dw = in.header().dataWindow();
    ImageRGBA img;
    img.width = dw.max.x - dw.min.x + 1;
    img.height = dw.max.y - dw.min.y + 1;
    if (img.width <= 0 || img.height <= 0 || int64_t{img.width} * img.height > (int64_t{1} << 28))
      return Error{ErrorCode::bad_dims, path + ": EXR data window has an unusable size"};
    img.pixels.assign(static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4, 0.0f);
    Imf::FrameBuffer fb;
    const size_t xs = 4 * sizeof(float), ys = xs * static_cast<size_t>(img.width);
    char* base = reinterpret_cast<char*>(img.pixels.data()) -
                 (static_cast<ptrdiff_t>(dw.min.x) * static_cast<ptrdiff_t>(xs) +
                  static_cast<ptrdiff_t>(dw.min.y) * static_cast<ptrdiff_t>(ys));
    const char* names[4] = {"R", "G", "B", "A"};
    for (int c = 0; c < 4; ++c)
      fb.insert(names[c], Imf::Slice(Imf::FLOAT, base + c * sizeof(float), xs, ys, 1, 1, c == 3 ? 1.0 : 0.0));
    in.setFrameBuffer(fb);
    in.readPixels(dw.min.y, dw.max.y);
    return img;
  } catch (const std::exception& e) {
    return Error{ErrorCode::io, path + ": cannot read EXR: " + e.what()};
  }
}

namespace {
struct FileCloser {
  void operator()(FILE* f) const { if (f) std::fclose(f); }
};
}  // namespace

Status write_png(const std::string& path, const ImageRGBA& img) {
  TVZ_TRY(check_image(path, img));
  std::unique_ptr<FILE, FileCloser> fp(std::fopen(path.c_str(), "wb"));
  if (!fp) return {ErrorCode::io, path + ": cannot open for writing"};
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_write_struct(&png, &info);
    return {ErrorCode::io, path + ": libpng init failed"};
  }
  std::vector<uint8_t> row(static_cast<size_t>(img.width) * 4);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return {ErrorCode::io, path + ": libpng write failed"};
  }
  png_init_io(png, fp.get());
  png_set_IHDR(png, info, static_cast<png_uint_32>(img.width), static_cast<png_uint_32>(img.height), 8,
               PNG_COLOR_TYPE_RGBA, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
  png_write_info(png, info);
  auto to8 = [](float v) { return static_cast<uint8_t>(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); };
  for (int y = 0; y < img.height; ++y) {
    const float* p = &img.pixels[static_cast<size_t>(y) * static_cast<size_t>(img.width) * 4];
    for (int x = 0; x < img.width; ++x) {
      const float a = std::isfinite(p[4 * x + 3]) ? std::clamp(p[4 * x + 3], 0.0f, 1.0f) : 0.0f;
      for (int c = 0; c < 3; ++c) {
        const float straight = a > 0.0f ? p[4 * x + c] / a : 0.0f;
        row[4 * static_cast<size_t>(x) + c] = to8(srgb_encode(straight));
      }
      row[4 * static_cast<size_t>(x) + 3] = to8(a);
    }
    png_write_row(png, row.data());
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return {};
}

Result<ImageRGBA> read_png(const std::string& path) {
  std::unique_ptr<FILE, FileCloser> fp(std::fopen(path.c_str(), "rb"));
  if (!fp) return Error{ErrorCode::io, path + ": cannot open"};
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_read_struct(&png, &info, nullptr);
    return Error{ErrorCode::io, path + ": libpng init failed"};
  }
  ImageRGBA img;
  std::vector<uint8_t> row;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    return Error{ErrorCode::corrupt, path + ": not a readable PNG"};
  }
  png_init_io(png, fp.get());
  png_read_info(png, info);
  png_set_expand(png);
  png_set_strip_16(png);
  png_set_gray_to_rgb(png);
  png_set_add_alpha(png, 0xFF, PNG_FILLER_AFTER);
  png_read_update_info(png, info);
  img.width = static_cast<int>(png_get_image_width(png, info));
  img.height = static_cast<int>(png_get_image_height(png, info));
  if (img.width <= 0 || img.height <= 0 || int64_t{img.width} * img.height > (int64_t{1} << 28) ||
      png_get_rowbytes(png, info) != static_cast<size_t>(img.width) * 4) {
    png_destroy_read_struct(&png, &info, nullptr);
    return Error{ErrorCode::bad_dims, path + ": unusable PNG size or layout"};
  }
  img.pixels.resize(static_cast<size_t>(img.width) * static_cast<size_t>(img.height) * 4);
  row.resize(static_cast<size_t>(img.width) * 4);
  for (int y = 0; y < img.height; ++y) {
    png_read_row(png, row.data(), nullptr);
    float* p = &img.pixels[static_cast<size_t>(y) * static_cast<size_t>(img.width) * 4];
    for (int x = 0; x < img.width * 4; x += 4) {
      const float a = row[static_cast<size_t>(x) + 3] / 255.0f;
      for (int c = 0; c < 3; ++c) p[x + c] = srgb_decode(row[static_cast<size_t>(x + c)] / 255.0f) * a;
      p[x + 3] = a;
    }
  }
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return img;
}

}  // namespace tvz::formats
