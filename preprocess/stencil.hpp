#pragma once
// Internal to preprocess/: the per-row view of the derivative stencils that gradient.cpp and the
// fused feature kernels in features.cpp share, so both compute exactly the same derivatives.
#include <array>
#include <cstdint>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess::detail {

// Derivatives of a `C`-component field along one x-row (fixed j, k): the y and z stencils are
// constant along the row, so their three source rows are resolved once.
template <int C>
struct RowStencil {
  const float* y_rows[3];
  const float* z_rows[3];
  double wy[3], wz[3];
  const AxisStencil* sx;
  const float* x_row;

  RowStencil(const std::array<AxisStencil, 3>& st, const Grid& g, const float* v, int64_t j, int64_t k) {
    const int64_t nx = g.dims[0], ny = g.dims[1];
    sx = &st[0];
    x_row = v + (k * ny + j) * nx * C;
    for (int m = 0; m < 3; ++m) {
      y_rows[m] = v + (k * ny + st[1].index[j][m]) * nx * C;
      z_rows[m] = v + (st[2].index[k][m] * ny + j) * nx * C;
      wy[m] = st[1].weight[j][m];
      wz[m] = st[2].weight[k][m];
    }
  }

  // d[c][a] = d(component c)/d(axis a) at sample i of the row.
  void derivatives(int64_t i, double d[C][3]) const {
    const auto& ix = sx->index[i];
    const auto& wx = sx->weight[i];
    for (int c = 0; c < C; ++c) {
      d[c][0] = wx[0] * x_row[ix[0] * C + c] + wx[1] * x_row[ix[1] * C + c] + wx[2] * x_row[ix[2] * C + c];
      d[c][1] = wy[0] * y_rows[0][i * C + c] + wy[1] * y_rows[1][i * C + c] + wy[2] * y_rows[2][i * C + c];
      d[c][2] = wz[0] * z_rows[0][i * C + c] + wz[1] * z_rows[1][i * C + c] + wz[2] * z_rows[2][i * C + c];
    }
  }
};

}  // namespace tvz::preprocess::detail
