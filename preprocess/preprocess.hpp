#pragma once
// preprocess: the first half of `tvz convert` (seed thesis §2.2, §4.3–4.4). From velocity (or
// scalar) fields on a rectilinear grid, one time step at a time, to feature volumes on a uniform
// grid, quantized to 12 or 16 bits with the mapping (lo, hi, bits) kept beside the data.
//
//   gradient.cpp   second-order finite differences on non-uniform rectilinear grids
//   eigen3.cpp     symmetric 3×3 eigenvalues (scaled trigonometric solver; batched, vectorized λ2)
//   features.cpp   feature registry and fused gradient+feature kernels (λ2, Q, |ω|, |u|, u')
//   nan_policy.cpp NaN/Inf in the input: reject naming step/field/voxel, or replace
//   resample.cpp   trilinear rectilinear → uniform resampling (thesis algorithm 4.1)
//   range.cpp      range of interest: "--range name=lo:hi" / "name=pLO:pHI", streaming percentiles
//   quantize.cpp   the (lo, hi, bits) mapping to unsigned normalized integers and back
//   pipeline.cpp   the per-step driver `tvz convert` / `tvz features` call
//
// Only formats' value types (Grid, FieldData) are used; the pipeline reads its input through a
// callback so this room never depends on a reader. Heavy loops run on all cores
// (tvz::parallel_for) and write disjoint outputs, so every result is deterministic.
#include <array>
#include <cstdint>
#include <functional>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::preprocess {

using formats::FieldData;
using formats::Grid;

// ---------------------------------------------------------------------------------------------
// Symmetric 3×3 eigenvalues (eigen3.cpp)

// A symmetric 3×3 matrix by its six distinct entries.
struct Sym3 {
  double xx = 0, yy = 0, zz = 0, xy = 0, xz = 0, yz = 0;
};

// Eigenvalues of `m` in ascending order. The matrix is first scaled by a power of two (exact)
// so entries of any finite magnitude (1e-300 .. 1e300) neither overflow nor underflow; the
// error of each eigenvalue is a small multiple of machine epsilon times the largest |entry|
// (a norm-wise bound, as for any backward-stable method). Zero matrix gives zeros; any
// non-finite entry gives three NaNs.
std::array<double, 3> sym3_eigenvalues(const Sym3& m);

// The middle eigenvalue only (λ2's eigenvalue), by the same method, one cosine instead of three.
double sym3_middle_eigenvalue(const Sym3& m);

// n symmetric 3×3 matrices as six arrays of entries (structure of arrays, so that the batched
// solver below runs several matrices per instruction).
struct Sym3Arrays {
  const double *xx, *yy, *zz, *xy, *xz, *yz;
};

// Middle eigenvalues of the n matrices of `m` into out[0 .. n), for λ2 over a volume. Same
// contract and error bound as sym3_middle_eigenvalue for every matrix (any finite magnitude,
// zero gives 0, a non-finite entry gives NaN); the result of each matrix depends on that matrix
// only, not on n or its neighbours, so it is deterministic. The common case (moderate scale,
// distinct eigenvalues) takes the middle root of the characteristic cubic by Newton's method,
// branch-free; the rest is redone by sym3_middle_eigenvalue. `out` must not alias the inputs.
void sym3_middle_eigenvalues(const Sym3Arrays& m, size_t n, double* out);

// ---------------------------------------------------------------------------------------------
// Finite differences (gradient.cpp)

// Derivative weights along one axis: d/dx at sample i = sum_k w[i][k] * f[index[i][k]].
// Central three-point (second order on non-uniform spacing) inside, one-sided second order at
// both ends, first order when the axis has 2 samples, zero when it has 1.
struct AxisStencil {
  std::vector<std::array<int64_t, 3>> index;
  std::vector<std::array<double, 3>> weight;
};

// Stencils for the three axes of `grid`, spacing taken from its coordinates. Rejects an invalid
// grid (validate_grid: bad_dims, non_monotone, not_finite).
Result<std::array<AxisStencil, 3>> make_stencils(const Grid& grid);

// Gradient of every component of `field` on `grid`: components * 3 floats per voxel, in the
// order d(c)/dx, d(c)/dy, d(c)/dz for c = 0.. (for a velocity, J[i][j] = du_i/dx_j at 3*i + j).
// Sizes are checked against the grid (bad_argument); the output is components*3 times the input.
Result<std::vector<float>> gradient(const Grid& grid, const FieldData& field);

// ---------------------------------------------------------------------------------------------
// Features (features.cpp)

enum class FeatureKind {
  lambda2,      // second eigenvalue of S² + Ω² (Jeong & Hussain 1995); < 0 inside a vortex
  q,            // Q-criterion ½(|Ω|² − |S|²)
  vorticity,    // |∇ × u|
  speed,        // |u|
  udist,        // velocity disturbance u_c − ⟨u_c⟩ along an axis (thesis eq. 2.1)
  passthrough,  // a scalar input field, unchanged
};

struct FeatureSpec {
  FeatureKind kind = FeatureKind::lambda2;
  std::string name;   // output name; for passthrough also the input field's name
  int axis = 2;       // udist: axis the mean is taken along (spanwise z by default)
  int component = 0;  // udist: velocity component (streamwise u by default)
};

// Parses one feature name: "lambda2" (also "l2"), "q", "vorticity", "speed", "udist" with an
// optional ":x|y|z" averaging axis; any other non-empty name is a pass-through of the input
// field of that name. Empty or malformed names are bad_argument.
Result<FeatureSpec> parse_feature(std::string_view name);
// Comma-separated list ("lambda2,udist,pressure"); duplicates are bad_argument.
Result<std::vector<FeatureSpec>> parse_feature_list(std::string_view list);
// True for features computed from the velocity vector (everything but passthrough).
bool is_vector_derived(FeatureKind kind);
const char* feature_kind_name(FeatureKind kind);
// "lambda2, q, vorticity, speed, udist[:x|y|z], or the name of a scalar input field", for --help.
std::string feature_help();

// Computes one feature on `grid` into a scalar float volume on the same grid. `input` is the
// velocity (3 components) for lambda2/q/vorticity/speed, the velocity or a scalar for udist,
// and a scalar for passthrough; anything else, or a size that does not match the grid, is
// bad_argument. Gradient and feature are fused per voxel (no gradient field is stored). A result
// that is not finite in float (overflow of huge inputs) is not_finite naming the voxel (i,j,k).
// Input must be finite (apply_nan_policy first).
Result<FieldData> compute_feature(const Grid& grid, const FieldData& input, const FeatureSpec& spec);

// ---------------------------------------------------------------------------------------------
// NaN / Inf policy (nan_policy.cpp)

struct NanPolicy {
  bool replace = false;  // false: reject; true: replace every NaN/±Inf by `value`
  float value = 0.0f;
};

// "reject" (default) or a finite number used as replacement ("0", "-1e30").
Result<NanPolicy> parse_nan_policy(std::string_view text);

// Applies `policy` to `data` (on `grid`, for the message): reject returns not_finite naming
// step, field, the first offending voxel (i,j,k) and component; replace rewrites the values in
// place and returns how many were replaced. Size mismatch is bad_argument.
Result<int64_t> apply_nan_policy(const Grid& grid, FieldData& data, const NanPolicy& policy,
                                 size_t step, std::string_view field);

// ---------------------------------------------------------------------------------------------
// Resampling (resample.cpp)

// Parses "X,Y,Z" (positive counts, each ≤ 2^20); bad_argument otherwise.
Result<std::array<int64_t, 3>> parse_grid_dims(std::string_view text);

// The uniform grid spanning exactly the physical extent of `src` with `dims` samples per axis
// (a dim ≤ 0 keeps the source count). Rejects invalid source grids (validate_grid codes) and
// target sizes beyond kMaxVoxels (bad_dims).
Result<Grid> uniform_target(const Grid& src, std::array<int64_t, 3> dims = {0, 0, 0});

// Trilinear interpolation of `field` (any component count) from `src` (uniform or rectilinear)
// onto the uniform grid `dst`. Target positions outside the source extent are clamped to it;
// positions within 1e-9 of a cell of a boundary snap to it, so the last cell face is reproduced
// exactly. Non-monotone source coordinates are non_monotone; size mismatch is bad_argument.
Result<FieldData> resample_trilinear(const Grid& src, const FieldData& field, const Grid& dst);

// ---------------------------------------------------------------------------------------------
// Quantization (quantize.cpp)

// Maps [lo, hi] linearly onto the integers 0 .. 2^bits − 1 (values outside clamp). All arithmetic
// is in double, so ranges up to ±FLT_MAX do not overflow. lo == hi (a constant field) maps
// everything to 0 and back to lo.
struct Quantizer {
  double lo = 0, hi = 1;
  int bits = 16;

  // Checks lo ≤ hi, both finite and within float range (not_finite / out_of_range /
  // bad_argument), and bits in [1, 16] (bad_argument).
  static Result<Quantizer> make(double lo, double hi, int bits);

  uint32_t max_code() const { return (1u << bits) - 1u; }
  // Width of one code step in physical units (0 for a constant range).
  double step() const { return hi > lo ? (hi - lo) / max_code() : 0.0; }
  // Largest |dequantize(quantize(x)) − x| for x in [lo, hi]: half a step.
  double max_error() const { return 0.5 * step(); }

  // Nearest code; values below lo give 0, above hi max_code(), NaN gives 0 (callers reject
  // NaN first: quantize_volume does).
  uint16_t quantize(float x) const;
  // Physical value of a code, in double; codes above max_code() are clamped.
  double dequantize(uint32_t code) const;
};

// Quantizes a scalar volume on all cores. NaN/Inf is not_finite naming `field`, `step` and the
// voxel (i,j,k) on `grid`; a size mismatch is bad_argument.
Result<std::vector<uint16_t>> quantize_volume(const Grid& grid, const FieldData& field, const Quantizer& q,
                                              std::string_view name, size_t step);

// ---------------------------------------------------------------------------------------------
// Range of interest (range.cpp)

// A range of interest asked for with --range: each end is a physical value ("-0.5") or a
// percentile of the field over the series ("p0.5"). Fields without one get their full
// [min, max] over the series, so no voxel is clipped unless the user asks for it.
struct RangeSpec {
  std::string field;
  double lo = 0, hi = 0;  // physical values, or percentiles in [0, 100] where the flag says so
  bool lo_percentile = false, hi_percentile = false;
  // Both ends are values: the range is known without reading the series.
  bool values_only() const { return !lo_percentile && !hi_percentile; }
  // "p0.5:p99.5", "-0.5:0": the text after "NAME=", in canonical form (for metadata and messages).
  std::string text() const;
};

// Parses "lambda2=-0.5:0", "lambda2=p0.5:p99.5" or a mix ("lambda2=p1:0"): a field name, '=',
// two ends separated by ':', each a finite number or 'p' and a percentile in [0, 100]
// (bad_argument otherwise, also for lo > hi when both ends are of one kind).
Result<RangeSpec> parse_range_spec(std::string_view text);

// Streaming percentile estimator in bounded memory: a uniform reservoir sample of at most
// `capacity` values (Vitter/Li's algorithm L) with a fixed-seed generator, so the same values in
// the same order always give the same answer. Exact while fewer than `capacity` values were
// added. Non-finite values are counted and skipped. Memory: 4 bytes × capacity.
class PercentileEstimator {
 public:
  static constexpr size_t kDefaultCapacity = size_t{1} << 20;
  explicit PercentileEstimator(size_t capacity = kDefaultCapacity, uint64_t seed = 0x7f4a7c159e3779b9ull);

  void add(const float* values, size_t n);
  // Percentile p in [0, 100] (clamped), linear between order statistics (numpy's default);
  // NaN when no finite value was added.
  double percentile(double p) const;

  uint64_t count() const { return seen_; }          // finite values added
  uint64_t non_finite() const { return non_finite_; }
  double min() const { return min_; }                // exact over everything added
  double max() const { return max_; }
  bool exact() const { return seen_ <= capacity_; }
  size_t capacity() const { return capacity_; }

 private:
  double uniform();  // in (0, 1), deterministic
  size_t capacity_;
  std::mt19937_64 rng_;
  std::vector<float> sample_;
  mutable std::vector<float> sorted_;
  mutable bool sorted_valid_ = false;
  uint64_t seen_ = 0, non_finite_ = 0, next_ = 0;
  double w_ = 0;
  double min_ = 0, max_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Per-step driver (pipeline.cpp)

struct InputField {
  std::string name;
  int components = 1;
};

// Reads field `field` of step `step` (the CLI adapts formats::Dataset::read).
using StepReader = std::function<Result<FieldData>(size_t step, size_t field)>;

struct SeriesInput {
  Grid grid;
  std::vector<InputField> fields;
  size_t steps = 0;
  StepReader read;
  std::string where;  // file name for messages
};

struct PipelineOptions {
  std::vector<FeatureSpec> features;
  std::string velocity;              // input field used for vector features; empty: first 3-vector
  bool resample = true;              // false: features stay on the input grid
  std::array<int64_t, 3> grid_dims{0, 0, 0};  // target counts (0: same as input)
  NanPolicy nan;
  std::vector<RangeSpec> ranges;     // ranges asked for; the other features get their full [min, max]
  int bits = 16;
  size_t range_step_stride = 1;      // estimate ranges from every n-th step
  size_t first_step = 0;             // run_series starts here (resume: skip what is already done)
  size_t reservoir = PercentileEstimator::kDefaultCapacity;
};

// One feature volume of one step, handed to the sink; valid only during the call.
struct StepFeature {
  size_t step = 0;
  size_t feature = 0;                          // index into options.features
  const FeatureSpec* spec = nullptr;
  const Grid* grid = nullptr;                  // the uniform target (or input) grid
  const FieldData* values = nullptr;           // scalar float volume on *grid
  const Quantizer* quantizer = nullptr;        // set when quantizers were given
  const std::vector<uint16_t>* codes = nullptr;  // set when quantizers were given
};
using StepSink = std::function<Status(const StepFeature&)>;

// Checks the options against the input (fields exist, vector/scalar kinds fit, ranges name
// requested features) and returns the grid the features will be written on.
Result<Grid> plan(const SeriesInput& in, const PipelineOptions& opt);

// How a feature's quantization range was chosen, and what the range pass saw of the feature.
struct FieldRange {
  Quantizer quantizer;
  enum class Kind { full, values, percentiles } kind = Kind::full;
  std::string spec;  // RangeSpec::text() of the --range given ("" for full)
  // Exact min/max of the feature over the steps read (NaN when the pass did not read it:
  // a --range of two values needs no pass).
  double min = std::numeric_limits<double>::quiet_NaN(), max = std::numeric_limits<double>::quiet_NaN();
};
// "full", "values" or "percentiles" (the archive metadata's range_kind).
const char* range_kind_name(FieldRange::Kind k);

// First pass: one range per feature, shared by every step. A --range of two values is used as
// given without reading anything; the others come from every range_step_stride-th step (one
// step in memory at a time): the exact [min, max] by default, percentiles where a --range
// asks for them (streaming estimate, PercentileEstimator). A range that collapses (constant
// field) gives lo == hi; lo > hi from a mixed value/percentile spec is bad_argument.
Result<std::vector<FieldRange>> estimate_field_ranges(const SeriesInput& in, const PipelineOptions& opt);
// How the range of feature `f` is chosen by `opt` (kind and spec, the last --range naming it
// wins), with `q` as its mapping and min/max unknown (NaN): the FieldRange of a run that takes
// its mapping from elsewhere (a resumed conversion's recorded ranges). f < opt.features.size().
FieldRange chosen_field_range(const PipelineOptions& opt, size_t f, const Quantizer& q);
// The quantizers of estimate_field_ranges.
Result<std::vector<Quantizer>> estimate_ranges(const SeriesInput& in, const PipelineOptions& opt);

// Second pass: for each step in order, reads what the features need, applies the NaN policy,
// computes each feature, resamples it, quantizes it when `quantizers` is non-empty (one per
// feature), and calls `sink` (within a step, features that share an input field come together,
// so each field is read once). Holds one step's input plus one feature at a time; a failing
// reader, policy, feature or sink stops the run with its Status.
Status run_series(const SeriesInput& in, const PipelineOptions& opt, const std::vector<Quantizer>& quantizers,
                  const StepSink& sink);

}  // namespace tvz::preprocess
