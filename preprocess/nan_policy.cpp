// NaN/Inf in the input (issue 3): rejected by default with the step, field and voxel index, or
// replaced by a value the user chose with --nan=VALUE. Runs before any derivative so a single
// bad sample cannot spread into its neighbours' features.
#include <atomic>
#include <charconv>
#include <cmath>
#include <limits>
#include <string>

#include "core/parallel.hpp"
#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {

Result<NanPolicy> parse_nan_policy(std::string_view text) {
  NanPolicy p;
  if (text.empty() || text == "reject") return p;
  double v = 0;
  const auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || ptr != text.data() + text.size() || !std::isfinite(v) ||
      std::fabs(v) > std::numeric_limits<float>::max())
    return Error{ErrorCode::bad_argument, "--nan \"" + std::string(text) +
                                              "\": expected \"reject\" or a finite float replacement value"};
  p.replace = true;
  p.value = static_cast<float>(v);
  return p;
}

Result<int64_t> apply_nan_policy(const Grid& grid, FieldData& data, const NanPolicy& policy, size_t step,
                                 std::string_view field) {
  const int64_t n = grid.voxel_count();
  const int C = data.components;
  if (C < 1 || data.values.size() != static_cast<size_t>(n) * static_cast<size_t>(C))
    return Error{ErrorCode::bad_argument, "step " + std::to_string(step) + " field " + std::string(field) + ": " +
                                              std::to_string(data.values.size()) + " values, expected " +
                                              std::to_string(n) + " voxels of " + std::to_string(C) + " components"};
  const int64_t total = n * C;
  float* v = data.values.data();
  std::atomic<int64_t> first{std::numeric_limits<int64_t>::max()};
  std::atomic<int64_t> replaced{0};
  parallel_for(total, 1 << 16, [&](int64_t b, int64_t e) {
    int64_t count = 0;
    for (int64_t i = b; i < e; ++i) {
      if (std::isfinite(v[i])) continue;
      if (!policy.replace) {
        int64_t cur = first.load();
        while (i < cur && !first.compare_exchange_weak(cur, i)) {
        }
        return;  // the first one in this chunk is all the message needs
      }
      v[i] = policy.value;
      ++count;
    }
    replaced += count;
  });
  if (!policy.replace && first.load() != std::numeric_limits<int64_t>::max()) {
    const int64_t idx = first.load();
    const int64_t vox = idx / C;
    const int64_t i = vox % grid.dims[0], j = (vox / grid.dims[0]) % grid.dims[1],
                  k = vox / (grid.dims[0] * grid.dims[1]);
    const float bad = v[idx];
    return Error{ErrorCode::not_finite,
                 "step " + std::to_string(step) + " field " + std::string(field) + ": " +
                     (std::isnan(bad) ? "NaN" : bad > 0 ? "+Inf" : "-Inf") + " at voxel (" + std::to_string(i) +
                     "," + std::to_string(j) + "," + std::to_string(k) + ")" +
                     (C > 1 ? " component " + std::to_string(idx % C) : std::string()) +
                     "; pass --nan=VALUE to replace non-finite values"};
  }
  return replaced.load();
}

}  // namespace tvz::preprocess
