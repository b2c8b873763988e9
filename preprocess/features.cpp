// Feature registry and the fused kernels: each voxel's velocity gradient is computed from the
// shared stencils (stencil.hpp) and reduced to the feature right away, so λ2 on a 256×128×128
// step needs 4 bytes per voxel of output and no 36-byte gradient field.
//
//   λ2 (Jeong & Hussain 1995): middle eigenvalue of S² + Ω² = (J² + Jᵀ²)/2, J = ∇u.
//   Q: ½(|Ω|² − |S|²) = −½ tr(J²).  |ω|: |∇ × u|.  u′ = u_c − ⟨u_c⟩ (thesis eq. 2.1): the mean
//   is the plain sample mean along the axis, the exact spatial mean on the uniform, periodic
//   spanwise axis of a channel flow.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <string>

#include "core/parallel.hpp"
#include "preprocess/stencil.hpp"

namespace tvz::preprocess {

namespace {

std::string voxel_name(const Grid& g, int64_t idx) {
  const int64_t i = idx % g.dims[0], j = (idx / g.dims[0]) % g.dims[1], k = idx / (g.dims[0] * g.dims[1]);
  return "(" + std::to_string(i) + "," + std::to_string(j) + "," + std::to_string(k) + ")";
}

// Lowest voxel index at which a kernel produced a non-finite float, across threads.
class FirstBad {
 public:
  void note(int64_t idx) {
    int64_t cur = v_.load(std::memory_order_relaxed);
    while (idx < cur && !v_.compare_exchange_weak(cur, idx, std::memory_order_relaxed)) {
    }
  }
  bool any() const { return v_.load() != kNone; }
  int64_t get() const { return v_.load(); }

 private:
  static constexpr int64_t kNone = std::numeric_limits<int64_t>::max();
  std::atomic<int64_t> v_{kNone};
};

template <class F>
Status gradient_feature(const Grid& g, const FieldData& in, const FeatureSpec& spec, FieldData& out, F&& f) {
  auto st = make_stencils(g);
  if (!st) return st.error();
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  FirstBad bad;
  const float* v = in.values.data();
  float* o = out.values.data();
  parallel_for(ny * nz, 2, [&](int64_t r0, int64_t r1) {
    for (int64_t r = r0; r < r1; ++r) {
      const detail::RowStencil<3> row(*st, g, v, r % ny, r / ny);
      float* orow = o + r * nx;
      double J[3][3];
      for (int64_t i = 0; i < nx; ++i) {
        row.derivatives(i, J);
        const float x = static_cast<float>(f(J));
        orow[i] = x;
        if (!std::isfinite(x)) bad.note(r * nx + i);
      }
    }
  });
  if (bad.any())
    return Error{ErrorCode::not_finite, "feature " + spec.name + ": value at voxel " + voxel_name(g, bad.get()) +
                                            " is not finite in float (input too large)"};
  return {};
}

// λ2 is latency-bound one voxel at a time, so a row is taken in runs: the gradient of each voxel
// of the run, then S² + Ω² into six arrays, then the batched eigen solver over the run
// (eigen3.cpp); every step is a simple loop over the run that the compiler vectorizes.
Status lambda2_feature(const Grid& g, const FieldData& in, const FeatureSpec& spec, FieldData& out) {
  auto st = make_stencils(g);
  if (!st) return st.error();
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  FirstBad bad;
  const float* v = in.values.data();
  float* o = out.values.data();
  constexpr int64_t kRun = 64;
  auto run = [&](const detail::RowStencil<3>& row, int64_t r, int64_t i0, int64_t len) {
    double d[9][kRun], m[6][kRun], ev[kRun];
    // J over the run, one entry at a time, with the arithmetic of RowStencil::derivatives, so
    // λ2 sees exactly the gradient that gradient() computes. Between the run's first and last
    // voxel the x stencil is centred unless the row ends there (checked, not assumed): those
    // samples are read without the index table (no gathers); the two ends through it.
    bool centred = len > 2;
    for (int64_t l = 1; l + 1 < len; ++l) {
      const auto& ix = row.sx->index[i0 + l];
      centred = centred && ix[0] == i0 + l - 1 && ix[1] == i0 + l && ix[2] == i0 + l + 1;
    }
    for (int c = 0; c < 3; ++c) {
      double *dx = d[3 * c], *dy = d[3 * c + 1], *dz = d[3 * c + 2];
      auto indexed = [&](int64_t l) {
        const auto& ix = row.sx->index[i0 + l];
        const auto& wx = row.sx->weight[i0 + l];
        dx[l] = wx[0] * row.x_row[ix[0] * 3 + c] + wx[1] * row.x_row[ix[1] * 3 + c] + wx[2] * row.x_row[ix[2] * 3 + c];
      };
      if (centred) {
        indexed(0);
        const float* xc = row.x_row + i0 * 3 + c;
        for (int64_t l = 1; l + 1 < len; ++l) {
          const auto& wx = row.sx->weight[i0 + l];
          dx[l] = wx[0] * xc[3 * l - 3] + wx[1] * xc[3 * l] + wx[2] * xc[3 * l + 3];
        }
        indexed(len - 1);
      } else {
        for (int64_t l = 0; l < len; ++l) indexed(l);
      }
      const float *y0 = row.y_rows[0] + i0 * 3 + c, *y1 = row.y_rows[1] + i0 * 3 + c, *y2 = row.y_rows[2] + i0 * 3 + c;
      for (int64_t l = 0; l < len; ++l) dy[l] = row.wy[0] * y0[3 * l] + row.wy[1] * y1[3 * l] + row.wy[2] * y2[3 * l];
      const float *z0 = row.z_rows[0] + i0 * 3 + c, *z1 = row.z_rows[1] + i0 * 3 + c, *z2 = row.z_rows[2] + i0 * 3 + c;
      for (int64_t l = 0; l < len; ++l) dz[l] = row.wz[0] * z0[3 * l] + row.wz[1] * z1[3 * l] + row.wz[2] * z2[3 * l];
    }
    // (J² + Jᵀ²)/2 entry (a, b) = ½ Σ_c (J[a][c] J[c][b] + J[c][a] J[b][c]).
    auto entry = [&d](int a, int b, int64_t l) {
      auto J = [&d, l](int x, int y) { return d[3 * x + y][l]; };
      return 0.5 * (J(a, 0) * J(0, b) + J(a, 1) * J(1, b) + J(a, 2) * J(2, b) + J(0, a) * J(b, 0) +
                    J(1, a) * J(b, 1) + J(2, a) * J(b, 2));
    };
    for (int64_t l = 0; l < len; ++l) {
      m[0][l] = entry(0, 0, l);
      m[1][l] = entry(1, 1, l);
      m[2][l] = entry(2, 2, l);
      m[3][l] = entry(0, 1, l);
      m[4][l] = entry(0, 2, l);
      m[5][l] = entry(1, 2, l);
    }
    sym3_middle_eigenvalues(Sym3Arrays{m[0], m[1], m[2], m[3], m[4], m[5]}, static_cast<size_t>(len), ev);
    float* orow = o + r * nx;
    for (int64_t l = 0; l < len; ++l) {
      const float x = static_cast<float>(ev[l]);
      orow[i0 + l] = x;
      if (!std::isfinite(x)) bad.note(r * nx + i0 + l);
    }
  };
  // Rows go out in blocks of ≈ 16 K voxels from a shared counter, not in equal shares fixed up
  // front: on a shared machine one core is often slower, and the others then take over its
  // rows. Every voxel depends on the input only, so the result does not depend on who computes it.
  const int64_t rows = ny * nz, block = std::max<int64_t>(1, (int64_t{1} << 14) / nx);
  std::atomic<int64_t> next{0};
  const int64_t workers = std::min<int64_t>(thread_count(), (rows + block - 1) / block);
  parallel_for(workers, 1, [&](int64_t, int64_t) {
    for (int64_t r0; (r0 = next.fetch_add(block, std::memory_order_relaxed)) < rows;) {
      for (int64_t r = r0; r < std::min(rows, r0 + block); ++r) {
        const detail::RowStencil<3> row(*st, g, v, r % ny, r / ny);
        for (int64_t i0 = 0; i0 < nx; i0 += kRun) run(row, r, i0, std::min(kRun, nx - i0));
      }
    }
  });
  if (bad.any())
    return Error{ErrorCode::not_finite, "feature " + spec.name + ": value at voxel " + voxel_name(g, bad.get()) +
                                            " is not finite in float (input too large)"};
  return {};
}

double q_of(const double J[3][3]) {
  return -0.5 * (J[0][0] * J[0][0] + J[1][1] * J[1][1] + J[2][2] * J[2][2]) -
         (J[0][1] * J[1][0] + J[0][2] * J[2][0] + J[1][2] * J[2][1]);
}

double vorticity_of(const double J[3][3]) {
  const double wx = J[2][1] - J[1][2], wy = J[0][2] - J[2][0], wz = J[1][0] - J[0][1];
  return std::sqrt(wx * wx + wy * wy + wz * wz);
}

Status pointwise(const Grid& g, const FieldData& in, const FeatureSpec& spec, FieldData& out) {
  FirstBad bad;
  const int64_t n = g.voxel_count();
  const float* v = in.values.data();
  float* o = out.values.data();
  parallel_for(n, 1 << 14, [&](int64_t b, int64_t e) {
    for (int64_t i = b; i < e; ++i) {
      float x;
      if (spec.kind == FeatureKind::speed) {
        const double u = v[3 * i], w = v[3 * i + 1], z = v[3 * i + 2];
        x = static_cast<float>(std::sqrt(u * u + w * w + z * z));
      } else {
        x = v[i];
      }
      o[i] = x;
      if (!std::isfinite(x)) bad.note(i);
    }
  });
  if (bad.any())
    return Error{ErrorCode::not_finite, "feature " + spec.name + ": value at voxel " + voxel_name(g, bad.get()) +
                                            " is not finite in float"};
  return {};
}

Status disturbance(const Grid& g, const FieldData& in, const FeatureSpec& spec, FieldData& out) {
  const int C = in.components;
  const int c = C == 1 ? 0 : spec.component;
  const int a = spec.axis;
  const int64_t stride[3] = {1, g.dims[0], g.dims[0] * g.dims[1]};
  const int64_t len = g.dims[a];
  // The two other axes enumerate the lines the mean is taken along.
  const int b1 = a == 0 ? 1 : 0, b2 = a == 2 ? 1 : 2;
  const int64_t n1 = g.dims[b1], n2 = g.dims[b2];
  const float* v = in.values.data();
  float* o = out.values.data();
  FirstBad bad;
  parallel_for(n1 * n2, 16, [&](int64_t l0, int64_t l1) {
    for (int64_t l = l0; l < l1; ++l) {
      const int64_t base = (l % n1) * stride[b1] + (l / n1) * stride[b2];
      double sum = 0;
      for (int64_t t = 0; t < len; ++t) sum += v[(base + t * stride[a]) * C + c];
      const double mean = sum / static_cast<double>(len);
      for (int64_t t = 0; t < len; ++t) {
        const int64_t idx = base + t * stride[a];
        const float x = static_cast<float>(static_cast<double>(v[idx * C + c]) - mean);
        o[idx] = x;
        if (!std::isfinite(x)) bad.note(idx);
      }
    }
  });
  if (bad.any())
    return Error{ErrorCode::not_finite, "feature " + spec.name + ": value at voxel " + voxel_name(g, bad.get()) +
                                            " is not finite in float"};
  return {};
}

}  // namespace

bool is_vector_derived(FeatureKind kind) { return kind != FeatureKind::passthrough; }

const char* feature_kind_name(FeatureKind kind) {
  switch (kind) {
    case FeatureKind::lambda2: return "lambda2";
    case FeatureKind::q: return "q";
    case FeatureKind::vorticity: return "vorticity";
    case FeatureKind::speed: return "speed";
    case FeatureKind::udist: return "udist";
    case FeatureKind::passthrough: return "passthrough";
  }
  return "?";
}

std::string feature_help() {
  return "lambda2, q, vorticity, speed, udist[:x|y|z] (mean removed along that axis, default z), "
         "or the name of a scalar input field (field:NAME when NAME is also one of these)";
}

Result<FeatureSpec> parse_feature(std::string_view name) {
  while (!name.empty() && (name.front() == ' ' || name.front() == '\t')) name.remove_prefix(1);
  while (!name.empty() && (name.back() == ' ' || name.back() == '\t')) name.remove_suffix(1);
  if (name.empty()) return Error{ErrorCode::bad_argument, "feature name is empty, expected " + feature_help()};
  FeatureSpec s;
  s.name = std::string(name);
  // "field:NAME" passes input field NAME through even when NAME is also a feature's name (an
  // input scalar called "q" or "lambda2").
  if (name.substr(0, 6) == "field:") {
    const std::string_view field = name.substr(6);
    if (field.empty() || field.find_first_of(":=,") != std::string_view::npos)
      return Error{ErrorCode::bad_argument, "feature \"" + std::string(name) + "\": expected field:NAME with the name of a scalar input field"};
    s.kind = FeatureKind::passthrough;
    s.name = std::string(field);
    return s;
  }
  if (name == "lambda2" || name == "l2") {
    s.kind = FeatureKind::lambda2;
    s.name = "lambda2";
  } else if (name == "q") {
    s.kind = FeatureKind::q;
  } else if (name == "vorticity") {
    s.kind = FeatureKind::vorticity;
  } else if (name == "speed") {
    s.kind = FeatureKind::speed;
  } else if (name.substr(0, 5) == "udist" && (name.size() == 5 || name[5] == ':')) {
    s.kind = FeatureKind::udist;
    s.name = "udist";
    if (name.size() > 5) {
      const std::string_view ax = name.substr(6);
      if (ax == "x") s.axis = 0;
      else if (ax == "y") s.axis = 1;
      else if (ax == "z") s.axis = 2;
      else
        return Error{ErrorCode::bad_argument, "feature \"" + std::string(name) + "\": averaging axis must be x, y or z"};
      if (s.axis != 2) s.name = "udist_" + std::string(ax);
    }
  } else {
    if (name.find_first_of(":=,") != std::string_view::npos)
      return Error{ErrorCode::bad_argument, "feature \"" + std::string(name) + "\" is not one of " + feature_help()};
    s.kind = FeatureKind::passthrough;
  }
  return s;
}

Result<std::vector<FeatureSpec>> parse_feature_list(std::string_view list) {
  std::vector<FeatureSpec> out;
  size_t pos = 0;
  while (true) {
    const size_t comma = list.find(',', pos);
    auto f = parse_feature(list.substr(pos, comma == std::string_view::npos ? std::string_view::npos : comma - pos));
    if (!f) return f.error();
    for (const auto& e : out)
      if (e.name == f->name) return Error{ErrorCode::bad_argument, "feature \"" + f->name + "\" is listed twice"};
    out.push_back(std::move(*f));
    if (comma == std::string_view::npos) break;
    pos = comma + 1;
  }
  return out;
}

Result<FieldData> compute_feature(const Grid& grid, const FieldData& input, const FeatureSpec& spec) {
  TVZ_TRY(formats::validate_grid(grid, "feature " + spec.name, 1));
  const int C = input.components;
  const bool needs_vector = spec.kind != FeatureKind::passthrough && spec.kind != FeatureKind::udist;
  const bool ok_components = needs_vector ? C == 3 : (spec.kind == FeatureKind::udist ? (C == 1 || C == 3) : C == 1);
  if (!ok_components)
    return Error{ErrorCode::bad_argument, "feature " + spec.name + ": input has " + std::to_string(C) +
                                              " components, expected " +
                                              (needs_vector ? "3 (a velocity)" : spec.kind == FeatureKind::udist
                                                                                     ? "1 or 3"
                                                                                     : "1 (a scalar field)")};
  const size_t n = static_cast<size_t>(grid.voxel_count());
  if (input.values.size() != n * static_cast<size_t>(C))
    return Error{ErrorCode::bad_argument, "feature " + spec.name + ": input has " + std::to_string(input.values.size()) +
                                              " values, expected " + std::to_string(n * C)};
  if (spec.kind == FeatureKind::udist && (spec.axis < 0 || spec.axis > 2 || spec.component < 0 || spec.component >= C))
    return Error{ErrorCode::bad_argument, "feature " + spec.name + ": axis or component out of range"};
  FieldData out;
  out.components = 1;
  out.values.resize(n);
  Status s;
  switch (spec.kind) {
    case FeatureKind::lambda2: s = lambda2_feature(grid, input, spec, out); break;
    case FeatureKind::q: s = gradient_feature(grid, input, spec, out, q_of); break;
    case FeatureKind::vorticity: s = gradient_feature(grid, input, spec, out, vorticity_of); break;
    case FeatureKind::speed:
    case FeatureKind::passthrough: s = pointwise(grid, input, spec, out); break;
    case FeatureKind::udist: s = disturbance(grid, input, spec, out); break;
  }
  if (!s) return s.error();
  return out;
}

}  // namespace tvz::preprocess
