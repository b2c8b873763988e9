// Second-order finite differences on non-uniform rectilinear grids (seed thesis §2.2 computes
// λ2 from the velocity gradient; the channel grids it uses are stretched towards the walls, where
// the naive (f[i+1] − f[i−1]) / (x[i+1] − x[i−1]) is only first order).
//
// Inside, the derivative of the quadratic through (x[i−1], x[i], x[i+1]); at the ends, the
// derivative of the quadratic through the first (last) three samples. Both are exact for
// quadratics, hence second order in the local spacing on any smooth grid.
#include <string>

#include "core/parallel.hpp"
#include "preprocess/stencil.hpp"

namespace tvz::preprocess {

namespace {

AxisStencil axis_stencil(const Grid& g, int axis) {
  const int64_t n = g.dims[axis];
  AxisStencil s;
  s.index.resize(static_cast<size_t>(n));
  s.weight.resize(static_cast<size_t>(n));
  auto x = [&](int64_t i) { return g.position(axis, i); };
  for (int64_t i = 0; i < n; ++i) {
    auto& idx = s.index[i];
    auto& w = s.weight[i];
    if (n == 1) {
      idx = {0, 0, 0};
      w = {0, 0, 0};
    } else if (n == 2) {
      const double h = x(1) - x(0);
      idx = {0, 1, 1};
      w = {-1.0 / h, 1.0 / h, 0.0};
    } else if (i == 0) {
      const double h1 = x(1) - x(0), h2 = x(2) - x(1);
      idx = {0, 1, 2};
      w = {-(2 * h1 + h2) / (h1 * (h1 + h2)), (h1 + h2) / (h1 * h2), -h1 / (h2 * (h1 + h2))};
    } else if (i == n - 1) {
      const double h1 = x(n - 2) - x(n - 3), h2 = x(n - 1) - x(n - 2);
      idx = {n - 3, n - 2, n - 1};
      w = {h2 / (h1 * (h1 + h2)), -(h1 + h2) / (h1 * h2), (h1 + 2 * h2) / (h2 * (h1 + h2))};
    } else {
      const double h1 = x(i) - x(i - 1), h2 = x(i + 1) - x(i);
      idx = {i - 1, i, i + 1};
      w = {-h2 / (h1 * (h1 + h2)), (h2 - h1) / (h1 * h2), h1 / (h2 * (h1 + h2))};
    }
  }
  return s;
}

template <int C>
void gradient_kernel(const std::array<AxisStencil, 3>& st, const Grid& g, const float* v, float* out) {
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  parallel_for(ny * nz, 4, [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) {
      const int64_t j = r % ny, k = r / ny;
      const detail::RowStencil<C> row(st, g, v, j, k);
      float* o = out + r * nx * C * 3;
      double d[C][3];
      for (int64_t i = 0; i < nx; ++i) {
        row.derivatives(i, d);
        for (int c = 0; c < C; ++c)
          for (int a = 0; a < 3; ++a) o[(i * C + c) * 3 + a] = static_cast<float>(d[c][a]);
      }
    }
  });
}

}  // namespace

Result<std::array<AxisStencil, 3>> make_stencils(const Grid& grid) {
  TVZ_TRY(formats::validate_grid(grid, "gradient", 1));
  return std::array<AxisStencil, 3>{axis_stencil(grid, 0), axis_stencil(grid, 1), axis_stencil(grid, 2)};
}

Result<std::vector<float>> gradient(const Grid& grid, const FieldData& field) {
  auto st = make_stencils(grid);
  if (!st) return st.error();
  const int c = field.components;
  if ((c != 1 && c != 3) ||
      field.values.size() != static_cast<size_t>(grid.voxel_count()) * static_cast<size_t>(c))
    return Error{ErrorCode::bad_argument, "gradient: field has " + std::to_string(field.values.size()) +
                                              " values with " + std::to_string(c) + " components, expected " +
                                              std::to_string(grid.voxel_count()) + " voxels of 1 or 3 components"};
  std::vector<float> out(field.values.size() * 3);
  if (c == 1)
    gradient_kernel<1>(*st, grid, field.values.data(), out.data());
  else
    gradient_kernel<3>(*st, grid, field.values.data(), out.data());
  return out;
}

}  // namespace tvz::preprocess
