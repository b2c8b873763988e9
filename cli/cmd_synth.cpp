// tvz synth FLOW -o DIR/dataset.json: write a built-in flow as a raw + JSON dataset.
#include <cstdio>

#include "cli/common.hpp"
#include "cli/progress.hpp"
#include "synth/synth.hpp"

namespace tvz::cli {

void add_synth_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand(
      "synth",
      "Write a built-in flow (velocity u,v,w per step) as a raw + JSON dataset.\n"
      "Flows: taylor-green (decaying Taylor-Green vortex), lamb-oseen (diffusing vortex, analytic lambda2),\n"
      "burgers (steady strained vortex, analytic lambda2), boundary-layer (transitional flat-plate boundary\n"
      "layer with streaks and hairpin vortices, the seed thesis's scene; default 128x48x32 x 24 steps).");
  struct Args {
    std::string flow = "boundary-layer", out;
    std::vector<int64_t> dims;
    int steps = 0;
    uint64_t seed = 1;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("FLOW", a->flow, "taylor-green | lamb-oseen | burgers | boundary-layer")->capture_default_str();
  cmd->add_option("-o,--out", a->out, "Descriptor to write, e.g. bl/dataset.json (steps are written beside it)")->required();
  cmd->add_option("--dims", a->dims, "Grid size X,Y,Z (default depends on the flow)")->delimiter(',')->expected(3);
  cmd->add_option("--steps", a->steps, "Number of time steps (default depends on the flow)")->check(CLI::Range(1, 100000));
  cmd->add_option("--seed", a->seed, "boundary-layer: seed for the placement of streaks and hairpins")->capture_default_str();
  cmd->callback([a, &g] {
    synth::Options o;
    o.flow = unwrap(synth::parse_flow(a->flow));
    if (!a->dims.empty())
      for (int i = 0; i < 3; ++i) o.dims[i] = a->dims[static_cast<size_t>(i)];
    o.steps = a->steps;
    o.seed = a->seed;
    o = synth::with_defaults(o);
    Progress progress("synth " + a->flow, o.steps, "steps", g.quiet);
    check(synth::write_dataset(o, a->out, [&](int done, int) { progress.update(done); }));
    progress.finish();
    std::printf("wrote %s: %s, %lld x %lld x %lld, %d steps, field velocity (3 x f32)\n", a->out.c_str(),
                synth::flow_name(o.flow), static_cast<long long>(o.dims[0]), static_cast<long long>(o.dims[1]),
                static_cast<long long>(o.dims[2]), o.steps);
  });
}

}  // namespace tvz::cli
