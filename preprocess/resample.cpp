// Trilinear resampling from a rectilinear (or uniform) grid to a uniform one (seed thesis
// algorithm 4.1): for every target sample, the source cell containing it is found once per axis
// (binary search on the coordinate array, tabulated per axis since the grid is a tensor
// product), then each voxel is three nested lerps of the eight cell corners.
//
// Exactness on the last face: a target position at the source's upper bound lands in the last
// cell with weight t = 1 exactly, and (1 − t)·a + t·b with t = 1 is b bit for bit.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <string>

#include "core/parallel.hpp"
#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {

namespace {

struct AxisMap {
  std::vector<int64_t> i0, i1;  // the two source samples bracketing each target sample
  std::vector<float> t;         // weight of i1
};

AxisMap axis_map(const Grid& src, const Grid& dst, int a) {
  const int64_t n = src.dims[a], m = dst.dims[a];
  AxisMap map;
  map.i0.resize(m);
  map.i1.resize(m);
  map.t.resize(m);
  std::vector<double> xs(n);
  for (int64_t i = 0; i < n; ++i) xs[i] = src.position(a, i);
  const double lo = xs.front(), hi = xs.back();
  for (int64_t i = 0; i < m; ++i) {
    if (n == 1) {
      map.i0[i] = map.i1[i] = 0;
      map.t[i] = 0;
      continue;
    }
    double x = std::clamp(dst.position(a, i), lo, hi);
    // Snap rounding noise of origin + i·spacing onto the boundary so the faces are exact.
    const double tol_lo = 1e-9 * (xs[1] - xs[0]), tol_hi = 1e-9 * (xs[n - 1] - xs[n - 2]);
    if (x - lo <= tol_lo) x = lo;
    if (hi - x <= tol_hi) x = hi;
    int64_t c = std::upper_bound(xs.begin(), xs.end(), x) - xs.begin() - 1;
    c = std::clamp<int64_t>(c, 0, n - 2);
    map.i0[i] = c;
    map.i1[i] = c + 1;
    map.t[i] = static_cast<float>(std::clamp((x - xs[c]) / (xs[c + 1] - xs[c]), 0.0, 1.0));
  }
  return map;
}

inline float lerp(float a, float b, float t) { return (1.0f - t) * a + t * b; }

template <int C>
void resample_kernel(const Grid& src, const float* v, const Grid& dst, const AxisMap (&m)[3], float* out) {
  const int64_t sx = src.dims[0], sxy = src.dims[0] * src.dims[1];
  const int64_t mx = dst.dims[0], my = dst.dims[1], mz = dst.dims[2];
  parallel_for(my * mz, 8, [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) {
      const int64_t j = r % my, k = r / my;
      const float ty = m[1].t[j], tz = m[2].t[k];
      const float* p00 = v + (m[2].i0[k] * sxy + m[1].i0[j] * sx) * C;
      const float* p10 = v + (m[2].i0[k] * sxy + m[1].i1[j] * sx) * C;
      const float* p01 = v + (m[2].i1[k] * sxy + m[1].i0[j] * sx) * C;
      const float* p11 = v + (m[2].i1[k] * sxy + m[1].i1[j] * sx) * C;
      float* o = out + r * mx * C;
      for (int64_t i = 0; i < mx; ++i) {
        const int64_t a = m[0].i0[i] * C, b = m[0].i1[i] * C;
        const float tx = m[0].t[i];
        for (int c = 0; c < C; ++c) {
          const float y0 = lerp(lerp(p00[a + c], p00[b + c], tx), lerp(p10[a + c], p10[b + c], tx), ty);
          const float y1 = lerp(lerp(p01[a + c], p01[b + c], tx), lerp(p11[a + c], p11[b + c], tx), ty);
          o[i * C + c] = lerp(y0, y1, tz);
        }
      }
    }
  });
}

}  // namespace

Result<std::array<int64_t, 3>> parse_grid_dims(std::string_view text) {
  std::array<int64_t, 3> d{};
  const char* p = text.data();
  const char* end = text.data() + text.size();
  for (int a = 0; a < 3; ++a) {
    const auto [q, ec] = std::from_chars(p, end, d[a]);
    const bool sep_ok = a < 2 ? (q < end && *q == ',') : q == end;
    if (ec != std::errc() || !sep_ok || d[a] <= 0 || d[a] > (int64_t{1} << 20))
      return Error{ErrorCode::bad_argument, "--grid \"" + std::string(text) +
                                                "\": expected X,Y,Z with three positive counts up to 1048576"};
    p = q + 1;
  }
  return d;
}

Result<Grid> uniform_target(const Grid& src, std::array<int64_t, 3> dims) {
  TVZ_TRY(formats::validate_grid(src, "resample source", 1));
  Grid g;
  g.rectilinear = false;
  for (int a = 0; a < 3; ++a) {
    g.dims[a] = dims[a] > 0 ? dims[a] : src.dims[a];
    g.origin[a] = src.lower(a);
    const double extent = src.upper(a) - src.lower(a);
    g.spacing[a] = g.dims[a] > 1 ? extent / static_cast<double>(g.dims[a] - 1) : 1.0;
    if (!(g.spacing[a] > 0)) g.spacing[a] = 1.0;  // one source sample: any positive spacing
  }
  TVZ_TRY(formats::validate_grid(g, "resample target", 1));
  return g;
}

Result<FieldData> resample_trilinear(const Grid& src, const FieldData& field, const Grid& dst) {
  TVZ_TRY(formats::validate_grid(src, "resample source", field.components > 0 ? field.components : 1));
  TVZ_TRY(formats::validate_grid(dst, "resample target", field.components > 0 ? field.components : 1));
  const int C = field.components;
  if (C < 1 || field.values.size() != static_cast<size_t>(src.voxel_count()) * static_cast<size_t>(C))
    return Error{ErrorCode::bad_argument, "resample: field has " + std::to_string(field.values.size()) +
                                              " values, expected " + std::to_string(src.voxel_count()) + " x " +
                                              std::to_string(C)};
  const AxisMap m[3] = {axis_map(src, dst, 0), axis_map(src, dst, 1), axis_map(src, dst, 2)};
  FieldData out;
  out.components = C;
  out.values.resize(static_cast<size_t>(dst.voxel_count()) * static_cast<size_t>(C));
  switch (C) {
    case 1: resample_kernel<1>(src, field.values.data(), dst, m, out.values.data()); break;
    case 3: resample_kernel<3>(src, field.values.data(), dst, m, out.values.data()); break;
    default: {
      // Rare component counts: one component at a time through the scalar kernel.
      const int64_t ns = src.voxel_count(), nd = dst.voxel_count();
      std::vector<float> in1(ns), out1(nd);
      for (int c = 0; c < C; ++c) {
        for (int64_t i = 0; i < ns; ++i) in1[i] = field.values[i * C + c];
        resample_kernel<1>(src, in1.data(), dst, m, out1.data());
        for (int64_t i = 0; i < nd; ++i) out.values[i * C + c] = out1[i];
      }
    }
  }
  return out;
}

}  // namespace tvz::preprocess
