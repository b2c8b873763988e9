#pragma once
// Image output: linear float RGBA to OpenEXR (exact float channels) and to 8-bit sRGB PNG.
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::formats {

// Row-major RGBA image, row 0 at the top, linear (not gamma-encoded) colour, premultiplied
// alpha as the compositing produces it.
struct ImageRGBA {
  int width = 0;
  int height = 0;
  std::vector<float> pixels;  // width * height * 4
};

// Writes 32-bit float R, G, B, A channels (ZIP compression); values are stored unchanged.
Status write_exr(const std::string& path, const ImageRGBA& img);
// Reads an EXR written by write_exr (or any RGBA/RGB EXR; missing A reads as 1).
Result<ImageRGBA> read_exr(const std::string& path);

// Writes 8-bit RGBA PNG: colour un-premultiplied, clamped to [0, 1] and sRGB-encoded; alpha linear.
Status write_png(const std::string& path, const ImageRGBA& img);
// Reads an 8-bit RGBA/RGB/gray PNG back to linear floats (inverse sRGB), alpha premultiplied.
Result<ImageRGBA> read_png(const std::string& path);

// sRGB transfer functions (IEC 61966-2-1), exact piecewise definition.
float srgb_encode(float linear);
float srgb_decode(float encoded);

}  // namespace tvz::formats
