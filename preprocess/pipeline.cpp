// The per-step driver under `tvz convert` and `tvz features` (seed thesis figure 4.1, first
// half): read a step, check it, derive features, resample, quantize, hand on, forget. Peak
// memory is one step's input plus one feature on each grid, independent of the step count;
// the range pass is a separate sweep so that every step shares one mapping.
#include <optional>
#include <string>

#include "preprocess/preprocess.hpp"

namespace tvz::preprocess {

namespace {

struct Plan {
  Grid out_grid;
  std::optional<size_t> velocity;      // input field index used by vector features
  std::vector<size_t> input_of;        // per feature: input field index
};

Result<Plan> make_plan(const SeriesInput& in, const PipelineOptions& opt) {
  const std::string w = in.where.empty() ? std::string("input") : in.where;
  TVZ_TRY(formats::validate_grid(in.grid, w, 3));
  if (!in.read) return Error{ErrorCode::bad_argument, w + ": no step reader"};
  if (opt.features.empty()) return Error{ErrorCode::bad_argument, w + ": no features requested"};
  Plan p;
  auto find = [&](std::string_view name) -> std::optional<size_t> {
    for (size_t i = 0; i < in.fields.size(); ++i)
      if (in.fields[i].name == name) return i;
    return std::nullopt;
  };
  if (!opt.velocity.empty()) {
    p.velocity = find(opt.velocity);
    if (!p.velocity) return Error{ErrorCode::bad_argument, w + ": no field \"" + opt.velocity + "\""};
    if (in.fields[*p.velocity].components != 3)
      return Error{ErrorCode::bad_argument, w + ": field \"" + opt.velocity + "\" is not a 3-vector"};
  } else {
    for (size_t i = 0; i < in.fields.size() && !p.velocity; ++i)
      if (in.fields[i].components == 3) p.velocity = i;
  }
  for (const auto& f : opt.features) {
    if (f.kind == FeatureKind::passthrough) {
      auto idx = find(f.name);
      if (!idx) return Error{ErrorCode::bad_argument, w + ": feature \"" + f.name + "\" is neither a known feature (" +
                                                          feature_help() + ") nor a field of the input"};
      if (in.fields[*idx].components != 1)
        return Error{ErrorCode::bad_argument, w + ": field \"" + f.name + "\" has " +
                                                  std::to_string(in.fields[*idx].components) +
                                                  " components; pass-through takes scalar fields (try speed)"};
      p.input_of.push_back(*idx);
    } else {
      if (!p.velocity)
        return Error{ErrorCode::bad_argument, w + ": feature \"" + f.name + "\" needs a 3-component velocity field"};
      p.input_of.push_back(*p.velocity);
    }
  }
  for (const auto& r : opt.ranges) {
    bool found = false;
    for (const auto& f : opt.features) found = found || f.name == r.field;
    if (!found) return Error{ErrorCode::bad_argument, "--range names \"" + r.field + "\", which is not a requested feature"};
  }
  if (opt.resample) {
    auto g = uniform_target(in.grid, opt.grid_dims);
    if (!g) return g.error();
    p.out_grid = std::move(*g);
  } else {
    p.out_grid = in.grid;
  }
  return p;
}

// Reads and checks one input field of one step.
Result<FieldData> read_input(const SeriesInput& in, const PipelineOptions& opt, size_t step, size_t field) {
  auto data = in.read(step, field);
  if (!data) return data.error();
  const auto& f = in.fields[field];
  if (data->components != f.components ||
      data->values.size() != static_cast<size_t>(in.grid.voxel_count()) * static_cast<size_t>(f.components))
    return Error{ErrorCode::corrupt, in.where + ": step " + std::to_string(step) + " field " + f.name + " has " +
                                         std::to_string(data->values.size()) + " values, expected " +
                                         std::to_string(in.grid.voxel_count() * f.components)};
  auto replaced = apply_nan_policy(in.grid, *data, opt.nan, step, f.name);
  if (!replaced) {
    Error e = replaced.error();
    if (!in.where.empty()) e.message = in.where + ": " + e.message;
    return e;
  }
  return data;
}

// Calls visit(feature index, values on the output grid) for each wanted feature of `step`. The
// features are grouped by input field so each field is read once per step, and only it and the
// current feature are held.
template <class Visit>
Status for_features_of_step(const SeriesInput& in, const PipelineOptions& opt, const Plan& p, size_t step,
                            const std::vector<bool>& wanted, Visit&& visit) {
  std::vector<size_t> order;
  for (size_t f = 0; f < opt.features.size(); ++f) {
    if (!wanted[f]) continue;
    bool seen = false;
    for (size_t o : order) seen = seen || p.input_of[o] == p.input_of[f];
    if (seen) continue;
    for (size_t g = f; g < opt.features.size(); ++g)
      if (wanted[g] && p.input_of[g] == p.input_of[f]) order.push_back(g);
  }
  std::optional<size_t> loaded_index;
  FieldData loaded;
  for (size_t f : order) {
    const size_t src = p.input_of[f];
    if (loaded_index != src) {
      loaded = FieldData{};  // release before reading the next one
      auto d = read_input(in, opt, step, src);
      if (!d) return d.error();
      loaded = std::move(*d);
      loaded_index = src;
    }
    auto feat = compute_feature(in.grid, loaded, opt.features[f]);
    if (!feat) {
      Error e = feat.error();
      e.message = (in.where.empty() ? "" : in.where + ": ") + "step " + std::to_string(step) + ": " + e.message;
      return e;
    }
    if (opt.resample) {
      auto res = resample_trilinear(in.grid, *feat, p.out_grid);
      if (!res) return res.error();
      *feat = FieldData{};
      TVZ_TRY(visit(f, *res));
    } else {
      TVZ_TRY(visit(f, *feat));
    }
  }
  return {};
}

}  // namespace

Result<Grid> plan(const SeriesInput& in, const PipelineOptions& opt) {
  auto p = make_plan(in, opt);
  if (!p) return p.error();
  return p->out_grid;
}

const char* range_kind_name(FieldRange::Kind k) {
  switch (k) {
    case FieldRange::Kind::full: return "full";
    case FieldRange::Kind::values: return "values";
    case FieldRange::Kind::percentiles: return "percentiles";
  }
  return "full";
}

FieldRange chosen_field_range(const PipelineOptions& opt, size_t f, const Quantizer& q) {
  FieldRange r;
  r.quantizer = q;
  for (const auto& spec : opt.ranges)
    if (spec.field == opt.features[f].name) {
      r.kind = spec.values_only() ? FieldRange::Kind::values : FieldRange::Kind::percentiles;
      r.spec = spec.text();
    }
  return r;
}

Result<std::vector<FieldRange>> estimate_field_ranges(const SeriesInput& in, const PipelineOptions& opt) {
  auto p = make_plan(in, opt);
  if (!p) return p.error();
  const size_t nf = opt.features.size();
  std::vector<std::optional<RangeSpec>> given(nf);
  for (const auto& r : opt.ranges)
    for (size_t f = 0; f < nf; ++f)
      if (opt.features[f].name == r.field) given[f] = r;
  // Read a feature unless its range is two values; keep a reservoir only where a percentile is
  // asked for (min and max are exact without one).
  std::vector<bool> wanted(nf);
  bool any = false;
  for (size_t f = 0; f < nf; ++f) any |= (wanted[f] = !(given[f] && given[f]->values_only()));
  std::vector<PercentileEstimator> est;
  est.reserve(nf);
  for (size_t f = 0; f < nf; ++f) est.emplace_back(wanted[f] && given[f] ? opt.reservoir : 1);
  if (any) {
    if (in.steps == 0) return Error{ErrorCode::bad_argument, in.where + ": no steps to estimate ranges from"};
    const size_t stride = opt.range_step_stride == 0 ? 1 : opt.range_step_stride;
    for (size_t s = 0; s < in.steps; s += stride) {
      TVZ_TRY(for_features_of_step(in, opt, *p, s, wanted, [&](size_t f, const FieldData& v) -> Status {
        est[f].add(v.values.data(), v.values.size());
        return {};
      }));
    }
  }
  std::vector<FieldRange> out(nf);
  for (size_t f = 0; f < nf; ++f) {
    FieldRange& r = out[f];
    r = chosen_field_range(opt, f, Quantizer{});
    if (wanted[f] && est[f].count() > 0) {
      r.min = est[f].min();
      r.max = est[f].max();
    }
    double lo = r.min, hi = r.max;
    if (given[f]) {
      lo = given[f]->lo_percentile ? est[f].percentile(given[f]->lo) : given[f]->lo;
      hi = given[f]->hi_percentile ? est[f].percentile(given[f]->hi) : given[f]->hi;
      if (lo > hi)
        return Error{ErrorCode::bad_argument, "--range " + opt.features[f].name + "=" + r.spec + ": gives lo " +
                                                  std::to_string(lo) + " > hi " + std::to_string(hi) + " on " +
                                                  (in.where.empty() ? std::string("the input") : in.where)};
    }
    auto q = Quantizer::make(lo, hi, opt.bits);
    if (!q) {
      Error e = q.error();
      e.message = "feature " + opt.features[f].name + ": " + e.message;
      return e;
    }
    r.quantizer = *q;
  }
  return out;
}

Result<std::vector<Quantizer>> estimate_ranges(const SeriesInput& in, const PipelineOptions& opt) {
  auto r = estimate_field_ranges(in, opt);
  if (!r) return r.error();
  std::vector<Quantizer> out;
  for (const auto& f : *r) out.push_back(f.quantizer);
  return out;
}

Status run_series(const SeriesInput& in, const PipelineOptions& opt, const std::vector<Quantizer>& quantizers,
                  const StepSink& sink) {
  auto p = make_plan(in, opt);
  if (!p) return p.error();
  if (!quantizers.empty() && quantizers.size() != opt.features.size())
    return Error{ErrorCode::bad_argument, "run_series: " + std::to_string(quantizers.size()) + " quantizers for " +
                                              std::to_string(opt.features.size()) + " features"};
  const std::vector<bool> all(opt.features.size(), true);
  for (size_t s = opt.first_step; s < in.steps; ++s) {
    TVZ_TRY(for_features_of_step(in, opt, *p, s, all, [&](size_t f, const FieldData& v) -> Status {
      StepFeature sf;
      sf.step = s;
      sf.feature = f;
      sf.spec = &opt.features[f];
      sf.grid = &p->out_grid;
      sf.values = &v;
      std::vector<uint16_t> codes;
      if (!quantizers.empty()) {
        auto c = quantize_volume(p->out_grid, v, quantizers[f], opt.features[f].name, s);
        if (!c) return c.error();
        codes = std::move(*c);
        sf.quantizer = &quantizers[f];
        sf.codes = &codes;
      }
      return sink ? sink(sf) : Status{};
    }));
  }
  return {};
}

}  // namespace tvz::preprocess
