#pragma once
// Built-in datasets, generated deterministically in code (no download): velocity fields (u, v, w)
// per step, for the demo, the tests and verification against analytic results.
//
//   taylor-green    the Taylor–Green initial field on [0, 2π]³ with viscous decay e^(−3νt) (exact
//                   for the Stokes equations, not for Navier–Stokes, whose 3D solution turns turbulent)
//   lamb-oseen      a diffusing Lamb–Oseen vortex along z (analytic λ2, see vortex_lambda2)
//   burgers         a steady Burgers vortex: Lamb–Oseen core held by axial strain α
//   boundary-layer  the seed thesis's scene: a flat-plate boundary layer on a grid stretched
//                   towards the wall, streamwise streaks in the laminar part, hairpin vortices
//                   that appear, grow and advect downstream, denser towards the outlet
#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::synth {

enum class Flow { taylor_green, lamb_oseen, burgers, boundary_layer };

// "taylor-green", "lamb-oseen", "burgers", "boundary-layer" (also with '_').
Result<Flow> parse_flow(std::string_view name);
const char* flow_name(Flow f);
// Names of all flows, for --help.
std::string flow_names();

struct Options {
  Flow flow = Flow::boundary_layer;
  std::array<int64_t, 3> dims{0, 0, 0};  // 0: the flow's default
  int steps = 0;                          // 0: the flow's default
  uint64_t seed = 1;                      // boundary-layer: placement of streaks and hairpins
};

// Default dims and steps of a flow (boundary-layer: 128×48×32 × 24 steps, small enough for CI).
Options with_defaults(Options o);

// Grid, the single field "velocity" (3 components) and the time values, without generating data.
Result<formats::DatasetInfo> describe(const Options& o);

// Velocity of step `step` (interleaved u v w, x fastest), computed on all cores.
Result<formats::FieldData> velocity_step(const Options& o, const formats::DatasetInfo& info, int step);

// Writes the dataset as raw + JSON at `json_path` (steps beside it); `on_step(done, total)` is
// called after each step.
Status write_dataset(const Options& o, const std::string& json_path,
                     const std::function<void(int, int)>& on_step = {});

// Parameters of the analytic vortices (lamb-oseen, burgers) so tests can compare with theory.
struct VortexParams {
  double circulation = 1.0;  // Γ
  double core_radius = 0.0;  // δ at this time (u_θ = Γ/(2πr) (1 − exp(−r²/δ²)))
  double strain = 0.0;       // α: u_r = −αr/2, u_z = αz (0 for Lamb–Oseen)
  std::array<double, 3> center{0, 0, 0};
};
VortexParams vortex_params(const Options& o, double time);

// Exact λ2 (second eigenvalue of S² + Ω²) of the vortex at a point, in closed form.
double vortex_lambda2(const VortexParams& p, double x, double y, double z);
// Exact velocity of the vortex at a point.
std::array<double, 3> vortex_velocity(const VortexParams& p, double x, double y, double z);

}  // namespace tvz::synth
