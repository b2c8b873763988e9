#pragma once
// What tvz eval measures, as library code: voxel errors of a decoded field against its reference
// (max, RMSE, PSNR), the CIE76 colour difference of two rendered images (mean and 99th
// percentile over pixels), and the Pareto front of (cost, error) points. GL-free, no I/O.
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "formats/image.hpp"

namespace tvz::eval {

// Accumulates |decoded − reference| over any number of voxels (several steps, several calls).
class VoxelError {
 public:
  // Adds n voxels. Non-finite references count as errors of +inf (a decoder cannot be within
  // a bound of NaN); both arrays hold at least n values.
  void add(const float* decoded, const float* reference, size_t n);
  void add(const float* decoded, const double* reference, size_t n);
  double max_error() const { return max_; }
  double rmse() const;
  // 20 log10(range / RMSE) with `range` the reference's value range (max − min, as zfp and SZ
  // report PSNR); +inf for an exact match (RMSE 0), 0 for an empty accumulator.
  double psnr(double range) const;
  uint64_t count() const { return n_; }

 private:
  double max_ = 0, sum2_ = 0;
  uint64_t n_ = 0;
};

// Pixel colour difference of two images of the same size: each pixel composited over
// `background` (linear RGB), clamped to [0, 1], converted to CIELUV (render/color.hpp), CIE76
// ΔE*uv. Pixels are pooled across calls, so several frames give one mean and one percentile.
class ImageDeltaE {
 public:
  explicit ImageDeltaE(std::array<float, 3> background = {0, 0, 0}) : background_(background) {}
  // Returns false (and adds nothing) when the sizes differ.
  bool add(const formats::ImageRGBA& a, const formats::ImageRGBA& b);
  double mean() const;
  // The q-th quantile (q in [0, 1]) of the pooled pixel differences by nearest rank: the
  // ⌈q·n⌉-th smallest (the smallest for q = 0); 0 when empty.
  double quantile(double q) const;
  double max() const { return quantile(1.0); }
  size_t pixels() const { return de_.size(); }
  // Every pixel's difference, in the order added (row-major per image).
  const std::vector<float>& values() const { return de_; }

 private:
  std::array<float, 3> background_;
  std::vector<float> de_;
  double sum_ = 0;
};

// Indices of the points on the Pareto front when both coordinates are to be minimized: a point
// is on it unless another point is no worse in both and better in one. Points with a non-finite
// coordinate are never on it. Sorted by x ascending.
std::vector<size_t> pareto_front(const std::vector<std::array<double, 2>>& points);

}  // namespace tvz::eval
