// Range of interest per field: the full [min, max] over the whole series by default, or on
// request explicit values ("--range lambda2=-0.5:0") or percentiles ("lambda2=p0.5:p99.5"), so
// every step uses the same mapping. The percentiles come from a reservoir
// sample (algorithm L: Li 1994, "Reservoir-sampling algorithms of time complexity
// O(n(1 + log(N/n)))"): memory is fixed, the cost per value is one comparison except for the
// O(k log(N/k)) values that enter the reservoir, and a rank estimate from k samples is off by
// about 1/sqrt(k) of the distribution (0.1 % for the default 2^20).
#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <string>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {

namespace {

bool parse_double(std::string_view s, double* out) {
  while (!s.empty() && s.front() == ' ') s.remove_prefix(1);
  while (!s.empty() && s.back() == ' ') s.remove_suffix(1);
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return !s.empty() && ec == std::errc() && p == s.data() + s.size() && std::isfinite(*out);
}

}  // namespace

Result<RangeSpec> parse_range_spec(std::string_view text) {
  const auto bad = [&](const char* why) {
    return Error{ErrorCode::bad_argument, "--range \"" + std::string(text) + "\": " + why +
                                              " (expected NAME=LO:HI, e.g. lambda2=-0.5:0, or percentiles, e.g. "
                                              "lambda2=p0.5:p99.5)"};
  };
  const size_t eq = text.find('=');
  if (eq == std::string_view::npos || eq == 0) return bad("missing field name");
  const std::string_view nums = text.substr(eq + 1);
  const size_t colon = nums.find(':');
  if (colon == std::string_view::npos) return bad("missing ':'");
  RangeSpec r;
  r.field = std::string(text.substr(0, eq));
  const auto end = [&](std::string_view s, double* v, bool* pct) {
    while (!s.empty() && s.front() == ' ') s.remove_prefix(1);
    *pct = !s.empty() && (s.front() == 'p' || s.front() == 'P');
    if (*pct) s.remove_prefix(1);
    return parse_double(s, v);
  };
  if (!end(nums.substr(0, colon), &r.lo, &r.lo_percentile) || !end(nums.substr(colon + 1), &r.hi, &r.hi_percentile))
    return bad("bounds are not finite numbers");
  if ((r.lo_percentile && !(r.lo >= 0 && r.lo <= 100)) || (r.hi_percentile && !(r.hi >= 0 && r.hi <= 100)))
    return bad("a percentile is outside 0..100");
  if (r.lo_percentile == r.hi_percentile && r.lo > r.hi) return bad("lo > hi");
  return r;
}

std::string RangeSpec::text() const {
  // Shortest decimal that reads back the same, so "p0.5:p99.5" stays as the user wrote it.
  const auto shortest = [](double v) {
    char b[40];
    const auto res = std::to_chars(b, b + sizeof b, v);
    return std::string(b, res.ptr);
  };
  return (lo_percentile ? "p" : "") + shortest(lo) + ":" + (hi_percentile ? "p" : "") + shortest(hi);
}

PercentileEstimator::PercentileEstimator(size_t capacity, uint64_t seed)
    : capacity_(std::max<size_t>(1, capacity)), rng_(seed) {
  sample_.reserve(capacity_);
}

double PercentileEstimator::uniform() {
  // 53 random bits, shifted off zero: log(u) must stay finite. Not std::uniform_real_distribution,
  // whose output is not specified bit for bit across standard libraries.
  return (static_cast<double>(rng_() >> 11) + 0.5) * 0x1.0p-53;
}

void PercentileEstimator::add(const float* values, size_t n) {
  const double k = static_cast<double>(capacity_);
  for (size_t i = 0; i < n; ++i) {
    const float x = values[i];
    if (!std::isfinite(x)) {
      ++non_finite_;
      continue;
    }
    if (seen_ == 0) {
      min_ = max_ = x;
    } else {
      min_ = std::min<double>(min_, x);
      max_ = std::max<double>(max_, x);
    }
    const uint64_t index = seen_++;
    if (sample_.size() < capacity_) {
      sample_.push_back(x);
      sorted_valid_ = false;
      if (sample_.size() == capacity_) {
        w_ = std::exp(std::log(uniform()) / k);
        next_ = seen_ + static_cast<uint64_t>(std::floor(std::log(uniform()) / std::log1p(-w_)));
      }
      continue;
    }
    if (index < next_) continue;
    sample_[static_cast<size_t>(uniform() * k) % capacity_] = x;
    sorted_valid_ = false;
    w_ *= std::exp(std::log(uniform()) / k);
    const double skip = std::floor(std::log(uniform()) / std::log1p(-w_));
    next_ = index + 1 + (skip < 1e18 ? static_cast<uint64_t>(skip) : uint64_t{1} << 62);
  }
}

double PercentileEstimator::percentile(double p) const {
  if (sample_.empty()) return std::numeric_limits<double>::quiet_NaN();
  if (!sorted_valid_) {
    sorted_ = sample_;
    std::sort(sorted_.begin(), sorted_.end());
    sorted_valid_ = true;
  }
  p = std::clamp(std::isnan(p) ? 0.0 : p, 0.0, 100.0);
  if (p == 0) return min_;
  if (p == 100) return max_;
  const double pos = p / 100.0 * static_cast<double>(sorted_.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - static_cast<double>(i);
  if (i + 1 >= sorted_.size()) return sorted_.back();
  return sorted_[i] + f * (static_cast<double>(sorted_[i + 1]) - sorted_[i]);
}

}  // namespace tvz::preprocess
