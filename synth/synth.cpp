// Built-in flows. Everything here is deterministic: a fixed-seed splitmix64 generator (not the
// standard library's distributions, whose output differs between implementations) places the
// boundary layer's hairpins, so the same options give bit-identical files on every machine.
#include "synth/synth.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/parallel.hpp"
#include "formats/raw_json.hpp"

namespace tvz::synth {

namespace {

constexpr double kPi = std::numbers::pi;

struct SplitMix64 {
  uint64_t state;
  uint64_t next() {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }  // [0, 1)
};

// Coordinates clustered symmetrically around the middle of [lo, hi] (sinh mapping): fine cells
// at a vortex core, so the analytic vortices exercise non-uniform derivatives.
std::vector<double> clustered_centre(int64_t n, double lo, double hi, double beta) {
  std::vector<double> c(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    const double s = n > 1 ? -1.0 + 2.0 * static_cast<double>(i) / static_cast<double>(n - 1) : 0.0;
    c[static_cast<size_t>(i)] = 0.5 * (lo + hi) + 0.5 * (hi - lo) * std::sinh(beta * s) / std::sinh(beta);
  }
  return c;
}

// Wall-normal coordinates clustered towards y = 0 (tanh mapping, as a channel/BL DNS mesh).
std::vector<double> clustered_wall(int64_t n, double height, double gamma) {
  std::vector<double> c(static_cast<size_t>(n));
  for (int64_t j = 0; j < n; ++j) {
    const double s = n > 1 ? static_cast<double>(j) / static_cast<double>(n - 1) : 0.0;
    c[static_cast<size_t>(j)] = height * (1.0 - std::tanh(gamma * (1.0 - s)) / std::tanh(gamma));
  }
  c[0] = 0.0;
  return c;
}

std::vector<double> uniform_coords(int64_t n, double lo, double hi) {
  std::vector<double> c(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i)
    c[static_cast<size_t>(i)] = n > 1 ? lo + (hi - lo) * static_cast<double>(i) / static_cast<double>(n - 1) : lo;
  return c;
}

// ---- analytic vortex (Lamb–Oseen / Burgers) ----

constexpr double kVortexNu = 0.01;
constexpr double kVortexT0 = 1.0;   // Lamb–Oseen: δ² = 4ν(t + t0)
constexpr double kBurgersAlpha = 1.0;

// u_θ(r) and du_θ/dr of the Lamb–Oseen profile, with the series limits near the axis where the
// closed forms cancel catastrophically.
void swirl(const VortexParams& p, double r, double* ut, double* dut) {
  const double d2 = p.core_radius * p.core_radius;
  const double g = p.circulation / (2.0 * kPi);
  const double x = r * r / d2;
  if (x < 1e-6) {  // 1 − e^{−x} = x − x²/2 + ...
    *ut = g * r / d2 * (1.0 - 0.5 * x);
    *dut = g / d2 * (1.0 - 1.5 * x);
    return;
  }
  const double e = std::exp(-x);
  *ut = g / r * (1.0 - e);
  *dut = -g / (r * r) * (1.0 - e) + g * 2.0 / d2 * e;
}

// ---- boundary layer ----

struct Hairpin {
  double birth_time, birth_x, z, scale, strength;
};

struct BoundaryLayer {
  double lx = 10.0, ly = 2.0, lz = 3.0;
  double transition_x = 4.0;  // streaks upstream, hairpins downstream
  double convection = 0.6;    // hairpin advection speed / U∞
  std::vector<Hairpin> hairpins;
};

double smoothstep(double a, double b, double x) {
  const double t = std::clamp((x - a) / (b - a), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

BoundaryLayer make_boundary_layer(uint64_t seed, double t_end) {
  BoundaryLayer bl;
  SplitMix64 rng{seed * 0x632BE59BD9B4E019ull + 12345};
  const int n = 90;
  for (int i = 0; i < n; ++i) {
    Hairpin h;
    h.birth_time = -10.0 + (t_end + 10.0) * rng.uniform();
    // Birth positions denser towards the outlet (pdf ∝ x − x_t), so the vortex population grows
    // downstream like a transitional boundary layer's.
    h.birth_x = bl.transition_x + (bl.lx - bl.transition_x) * std::sqrt(rng.uniform());
    h.z = bl.lz * rng.uniform();
    h.scale = 0.22 + 0.12 * rng.uniform();
    h.strength = 0.25 + 0.15 * rng.uniform();
    bl.hairpins.push_back(h);
  }
  return bl;
}

// Velocity induced at p by the straight vortex segment a→b of circulation gamma with a smooth
// core of radius delta (regularized Biot–Savart, finite everywhere).
void segment_velocity(const double* p, const double* a, const double* b, double gamma, double delta, double* u) {
  const double r1[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
  const double r2[3] = {p[0] - b[0], p[1] - b[1], p[2] - b[2]};
  const double r0[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
  const double c[3] = {r1[1] * r2[2] - r1[2] * r2[1], r1[2] * r2[0] - r1[0] * r2[2], r1[0] * r2[1] - r1[1] * r2[0]};
  const double n1 = std::sqrt(r1[0] * r1[0] + r1[1] * r1[1] + r1[2] * r1[2]);
  const double n2 = std::sqrt(r2[0] * r2[0] + r2[1] * r2[1] + r2[2] * r2[2]);
  const double l2 = r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2];
  const double den = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + delta * delta * l2;
  if (n1 < 1e-12 || n2 < 1e-12 || den < 1e-30) return;
  const double k = gamma / (4.0 * kPi) / den *
                   ((r0[0] * r1[0] + r0[1] * r1[1] + r0[2] * r1[2]) / n1 - (r0[0] * r2[0] + r0[1] * r2[1] + r0[2] * r2[2]) / n2);
  u[0] += k * c[0];
  u[1] += k * c[1];
  u[2] += k * c[2];
}

// Velocity of one hairpin (legs inclined 45° downstream, an arched head) at point p, with its
// foot centre at (x0, 0, z0). Traversed right foot → head → left foot so the head carries the
// negative spanwise vorticity of the mean shear.
void hairpin_velocity(const double* p, double x0, double z0, double s, double gamma, double* u) {
  static const double shape[][3] = {
      {0.0, 0.12, 0.45}, {0.9, 0.95, 0.32}, {1.1, 1.12, 0.16}, {1.15, 1.18, 0.0},
      {1.1, 1.12, -0.16}, {0.9, 0.95, -0.32}, {0.0, 0.12, -0.45}};
  constexpr int n = sizeof shape / sizeof shape[0];
  double pts[n][3];
  for (int i = 0; i < n; ++i) {
    pts[i][0] = x0 + s * shape[i][0];
    pts[i][1] = s * shape[i][1];
    pts[i][2] = z0 + s * shape[i][2];
  }
  for (int i = 0; i + 1 < n; ++i) segment_velocity(p, pts[i], pts[i + 1], gamma, 0.22 * s, u);
}

}  // namespace

Result<Flow> parse_flow(std::string_view name) {
  std::string n(name);
  std::replace(n.begin(), n.end(), '_', '-');
  if (n == "taylor-green") return Flow::taylor_green;
  if (n == "lamb-oseen") return Flow::lamb_oseen;
  if (n == "burgers") return Flow::burgers;
  if (n == "boundary-layer") return Flow::boundary_layer;
  return Error{ErrorCode::bad_argument, "unknown flow \"" + std::string(name) + "\", expected one of " + flow_names()};
}

const char* flow_name(Flow f) {
  switch (f) {
    case Flow::taylor_green: return "taylor-green";
    case Flow::lamb_oseen: return "lamb-oseen";
    case Flow::burgers: return "burgers";
    case Flow::boundary_layer: return "boundary-layer";
  }
  return "?";
}

std::string flow_names() { return "taylor-green, lamb-oseen, burgers, boundary-layer"; }

Options with_defaults(Options o) {
  std::array<int64_t, 3> d{};
  int steps = 0;
  switch (o.flow) {
    case Flow::taylor_green: d = {64, 64, 64}; steps = 8; break;
    case Flow::lamb_oseen: d = {64, 64, 16}; steps = 8; break;
    case Flow::burgers: d = {64, 64, 16}; steps = 2; break;
    case Flow::boundary_layer: d = {128, 48, 32}; steps = 24; break;
  }
  for (int a = 0; a < 3; ++a)
    if (o.dims[a] == 0) o.dims[a] = d[a];
  if (o.steps == 0) o.steps = steps;
  return o;
}

Result<formats::DatasetInfo> describe(const Options& opt) {
  const Options o = with_defaults(opt);
  if (o.steps < 1 || o.steps > 100000) return Error{ErrorCode::bad_argument, "steps must be in 1..100000"};
  for (int a = 0; a < 3; ++a)
    if (o.dims[a] < 4) return Error{ErrorCode::bad_argument, "each dimension must be at least 4"};
  formats::DatasetInfo info;
  info.format = "raw+json";
  info.fields.push_back({"velocity", 3, "", formats::DType::f32});
  auto& g = info.grid;
  g.dims = o.dims;
  double dt = 1.0;
  switch (o.flow) {
    case Flow::taylor_green:
      g.spacing = {2 * kPi / static_cast<double>(o.dims[0] - 1), 2 * kPi / static_cast<double>(o.dims[1] - 1),
                   2 * kPi / static_cast<double>(o.dims[2] - 1)};
      dt = 0.25;
      break;
    case Flow::lamb_oseen:
    case Flow::burgers:
      g.rectilinear = true;
      g.coords[0] = clustered_centre(o.dims[0], -1.0, 1.0, 1.5);
      g.coords[1] = clustered_centre(o.dims[1], -1.0, 1.0, 1.5);
      g.coords[2] = uniform_coords(o.dims[2], -0.5, 0.5);
      dt = 0.5;
      break;
    case Flow::boundary_layer: {
      const BoundaryLayer bl;
      g.rectilinear = true;
      g.coords[0] = uniform_coords(o.dims[0], 0.0, bl.lx);
      g.coords[1] = clustered_wall(o.dims[1], bl.ly, 2.0);
      g.coords[2] = uniform_coords(o.dims[2], 0.0, bl.lz);
      dt = 0.25;
      break;
    }
  }
  if (g.rectilinear)
    for (int a = 0; a < 3; ++a) g.origin[a] = g.coords[a][0];
  for (int s = 0; s < o.steps; ++s) info.times.push_back(s * dt);
  TVZ_TRY(formats::validate_grid(g, flow_name(o.flow)));
  return info;
}

VortexParams vortex_params(const Options& o, double time) {
  VortexParams p;
  p.circulation = 1.0;
  if (o.flow == Flow::burgers) {
    p.strain = kBurgersAlpha;
    p.core_radius = std::sqrt(4.0 * kVortexNu / kBurgersAlpha);
  } else {
    p.core_radius = std::sqrt(4.0 * kVortexNu * (time + kVortexT0));
  }
  return p;
}

std::array<double, 3> vortex_velocity(const VortexParams& p, double x, double y, double z) {
  const double dx = x - p.center[0], dy = y - p.center[1];
  const double r = std::hypot(dx, dy);
  double ut, dut;
  swirl(p, r, &ut, &dut);
  // u_θ / r is finite at the axis (swirl's series), so write the swirl as (u_θ/r)·(−y, x).
  const double ut_over_r = r > 0 ? ut / r : p.circulation / (2.0 * kPi * p.core_radius * p.core_radius);
  return {-ut_over_r * dy - 0.5 * p.strain * dx, ut_over_r * dx - 0.5 * p.strain * dy, p.strain * (z - p.center[2])};
}

double vortex_lambda2(const VortexParams& p, double x, double y, double /*z*/) {
  // For u_θ(r) plus the axial strain diag(−α/2, −α/2, α): in the plane, S = S₂ − α/2·I with S₂
  // traceless of eigenvalues ±s, s = |u_θ' − u_θ/r|/2, and Ω² = −(ω/2)² I with ω = u_θ' + u_θ/r.
  // So S² + Ω² has in-plane eigenvalues s² + α²/4 − ω²/4 ∓ αs and α² along the axis.
  const double r = std::hypot(x - p.center[0], y - p.center[1]);
  double ut, dut;
  swirl(p, r, &ut, &dut);
  const double d2 = p.core_radius * p.core_radius;
  const double g = p.circulation / (2.0 * kPi);
  double ut_over_r, shear;  // shear = u_θ' − u_θ/r, computed without cancellation near the axis
  const double xx = r * r / d2;
  if (xx < 1e-6) {
    ut_over_r = g / d2 * (1.0 - 0.5 * xx);
    shear = g / d2 * (-xx);  // (1 − 1.5x) − (1 − 0.5x)
  } else {
    ut_over_r = ut / r;
    shear = dut - ut_over_r;
  }
  const double s = 0.5 * std::abs(shear);
  const double w = dut + ut_over_r;
  const double a = p.strain;
  double e[3] = {s * s + a * a / 4 - w * w / 4 - a * s, s * s + a * a / 4 - w * w / 4 + a * s, a * a};
  std::sort(e, e + 3);
  return e[1];
}

Result<formats::FieldData> velocity_step(const Options& opt, const formats::DatasetInfo& info, int step) {
  const Options o = with_defaults(opt);
  if (step < 0 || static_cast<size_t>(step) >= info.times.size())
    return Error{ErrorCode::bad_argument, "step " + std::to_string(step) + " out of range"};
  const auto& g = info.grid;
  const double t = info.times[static_cast<size_t>(step)];
  formats::FieldData out;
  out.components = 3;
  out.values.resize(static_cast<size_t>(g.voxel_count()) * 3);
  const int64_t nx = g.dims[0], ny = g.dims[1], nz = g.dims[2];
  float* v = out.values.data();

  BoundaryLayer bl;
  std::vector<std::array<double, 5>> active;  // x0, z0, scale, strength, influence radius
  if (o.flow == Flow::boundary_layer) {
    bl = make_boundary_layer(o.seed, info.times.back());
    for (const auto& h : bl.hairpins) {
      const double age = t - h.birth_time;
      if (age < 0) continue;
      const double x0 = h.birth_x + bl.convection * age;
      const double s = h.scale * std::min(2.0, 1.0 + 0.12 * age);  // grows as it travels
      if (x0 > bl.lx + 2 * s) continue;
      const double gamma = h.strength * (1.0 - std::exp(-age / 0.75));  // switches on smoothly
      active.push_back({x0, h.z, s, gamma, 3.0 * s});
    }
  }

  parallel_for(ny * nz, 4, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t j = row % ny, k = row / ny;
      const double y = g.position(1, j), z = g.position(2, k);
      for (int64_t i = 0; i < nx; ++i) {
        const double x = g.position(0, i);
        double u[3] = {0, 0, 0};
        switch (o.flow) {
          case Flow::taylor_green: {
            const double f = std::exp(-3.0 * 0.05 * t);  // viscous decay, ν = 0.05
            u[0] = f * std::sin(x) * std::cos(y) * std::cos(z);
            u[1] = -f * std::cos(x) * std::sin(y) * std::cos(z);
            break;
          }
          case Flow::lamb_oseen:
          case Flow::burgers: {
            const auto w = vortex_velocity(vortex_params(o, t), x, y, z);
            u[0] = w[0]; u[1] = w[1]; u[2] = w[2];
            break;
          }
          case Flow::boundary_layer: {
            // Laminar profile with a growing thickness δ(x).
            const double delta = 0.25 * std::sqrt(1.0 + 0.6 * x);
            u[0] = std::tanh(2.5 * y / delta);
            // Streamwise streaks: ± u-disturbances across the span, strongest in the laminar
            // part and fading after transition; they meander slowly in time.
            const double amp = 0.14 * smoothstep(0.3, 2.0, x) * (1.0 - smoothstep(bl.transition_x, bl.lx, x) * 0.7);
            const double eta = y / (0.6 * delta);
            const double phase = 0.35 * std::sin(0.5 * x - 0.08 * t);
            u[0] += amp * eta * std::exp(1.0 - eta) * std::cos(2.0 * kPi * 4.0 * z / bl.lz + phase);
            const double p[3] = {x, y, z};
            for (const auto& h : active) {
              // Periodic in z: evaluate the nearest image of the hairpin.
              double z0 = h[1];
              if (z - z0 > 0.5 * bl.lz) z0 += bl.lz;
              if (z0 - z > 0.5 * bl.lz) z0 -= bl.lz;
              const double cx = h[0] + 0.6 * h[2], cy = 0.6 * h[2];
              const double d = std::sqrt((x - cx) * (x - cx) + (y - cy) * (y - cy) + (z - z0) * (z - z0));
              if (d > h[4]) continue;
              double hu[3] = {0, 0, 0};
              hairpin_velocity(p, h[0], z0, h[2], h[3], hu);
              // Taper to zero at the influence radius (continuous field) and at the wall.
              const double taper = 1.0 - smoothstep(0.6 * h[4], h[4], d);
              const double wall = 1.0 - std::exp(-(y / (0.15 * h[2])) * (y / (0.15 * h[2])));
              for (int c = 0; c < 3; ++c) u[c] += taper * wall * hu[c];
            }
            break;
          }
        }
        float* dst = v + 3 * ((k * ny + j) * nx + i);
        dst[0] = static_cast<float>(u[0]);
        dst[1] = static_cast<float>(u[1]);
        dst[2] = static_cast<float>(u[2]);
      }
    }
  });
  return out;
}

Status write_dataset(const Options& opt, const std::string& json_path, const std::function<void(int, int)>& on_step) {
  const Options o = with_defaults(opt);
  auto info = describe(o);
  if (!info) return info.error();
  auto writer = formats::RawJsonWriter::create(json_path, *info);
  if (!writer) return writer.error();
  for (int s = 0; s < o.steps; ++s) {
    auto v = velocity_step(o, *info, s);
    if (!v) return v.error();
    std::vector<formats::FieldData> fields;
    fields.push_back(std::move(*v));
    TVZ_TRY(writer->write_step(static_cast<size_t>(s), fields));
    if (on_step) on_step(s + 1, o.steps);
  }
  return writer->finish();
}

}  // namespace tvz::synth
