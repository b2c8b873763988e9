#include "eval/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "render/color.hpp"

namespace tvz::eval {

namespace {
template <class R>
void accumulate(const float* decoded, const R* reference, size_t n, double& max, double& sum2) {
  for (size_t i = 0; i < n; ++i) {
    const double ref = static_cast<double>(reference[i]);
    const double e = std::isfinite(ref) ? std::abs(static_cast<double>(decoded[i]) - ref) : std::numeric_limits<double>::infinity();
    max = std::max(max, e);
    sum2 += e * e;
  }
}
}  // namespace

void VoxelError::add(const float* decoded, const float* reference, size_t n) {
  accumulate(decoded, reference, n, max_, sum2_);
  n_ += n;
}
void VoxelError::add(const float* decoded, const double* reference, size_t n) {
  accumulate(decoded, reference, n, max_, sum2_);
  n_ += n;
}

double VoxelError::rmse() const { return n_ ? std::sqrt(sum2_ / static_cast<double>(n_)) : 0.0; }

double VoxelError::psnr(double range) const {
  if (n_ == 0) return 0;
  const double r = rmse();
  return r > 0 ? 20.0 * std::log10(range / r) : std::numeric_limits<double>::infinity();
}

bool ImageDeltaE::add(const formats::ImageRGBA& a, const formats::ImageRGBA& b) {
  if (a.width != b.width || a.height != b.height || a.pixels.size() != b.pixels.size()) return false;
  const size_t n = a.pixels.size() / 4;
  const auto luv = [this](const formats::ImageRGBA& img, size_t i) {
    const float alpha = img.pixels[4 * i + 3];
    double c[3];
    for (size_t k = 0; k < 3; ++k)
      c[k] = std::clamp(static_cast<double>(img.pixels[4 * i + k] + (1 - alpha) * background_[k]), 0.0, 1.0);
    return render::linear_srgb_to_luv(c[0], c[1], c[2]);
  };
  de_.reserve(de_.size() + n);
  for (size_t i = 0; i < n; ++i) {
    const double d = render::delta_e76(luv(a, i), luv(b, i));
    de_.push_back(static_cast<float>(d));
    sum_ += d;
  }
  return true;
}

double ImageDeltaE::mean() const { return de_.empty() ? 0.0 : sum_ / static_cast<double>(de_.size()); }

double ImageDeltaE::quantile(double q) const {
  if (de_.empty()) return 0;
  std::vector<float> v = de_;
  const double rank = std::ceil(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size()));
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(std::max(1.0, rank)) - 1);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

std::vector<size_t> pareto_front(const std::vector<std::array<double, 2>>& points) {
  std::vector<size_t> idx;
  for (size_t i = 0; i < points.size(); ++i)
    if (std::isfinite(points[i][0]) && std::isfinite(points[i][1])) idx.push_back(i);
  // By x, then y: a point is on the front when its y is below every y seen so far.
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) {
    return points[a][0] != points[b][0] ? points[a][0] < points[b][0] : (points[a][1] != points[b][1] ? points[a][1] < points[b][1] : a < b);
  });
  std::vector<size_t> front;
  double best_y = std::numeric_limits<double>::infinity();
  for (size_t i : idx)
    if (points[i][1] < best_y) {
      front.push_back(i);
      best_y = points[i][1];
    }
  return front;
}

}  // namespace tvz::eval
