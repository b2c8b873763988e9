// tvz: compressed multiresolution time-varying volumes. One binary, one subcommand per job.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <string>

#include "cli/common.hpp"
#include "formats/archive.hpp"
#include "tvz/version.hpp"

// --version reports the build's format version; it must be the one the archive writer writes.
static_assert(tvz::kFormatVersion == tvz::formats::kArchiveFormatVersion);

int main(int argc, char** argv) {
  using namespace tvz::cli;
  CLI::App app{
      "tvz: compressed, multiresolution time-varying volume data (CFD time series).\n"
      "Run `tvz demo` for an end-to-end example on built-in data; `tvz <command> --help` for each command.\n"
      "Exit codes: 0 success, 1 bad input or usage, 2 internal error.",
      "tvz"};
  app.set_version_flag("--version", std::string("tvz ") + tvz::kVersion + " (archive format version " +
                                        std::to_string(tvz::kFormatVersion) + ")");
  GlobalOptions global;
  app.add_flag("-q,--quiet", global.quiet, "No progress output")->configurable(false);
  app.require_subcommand(1);
  app.fallthrough();

  add_info_command(app, global);
  add_synth_command(app, global);
  add_features_command(app, global);
  add_convert_command(app, global);
  add_decode_command(app, global);
  add_verify_command(app, global);
  add_demo_command(app, global);
  add_render_command(app, global);
  add_view_command(app, global);

  // The first word that is not an option names the command; CLI11 alone would only say that "a
  // subcommand is required" for a misspelt one.
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (!word.empty() && word[0] == '-') continue;
    bool known = false;
    std::string names;
    for (const CLI::App* sub : app.get_subcommands({})) {
      known = known || sub->get_name() == word;
      names += (names.empty() ? "" : ", ") + sub->get_name();
    }
    if (!known) {
      std::fprintf(stderr, "tvz: error: unknown command \"%s\"; the commands are %s (tvz --help)\n", word.c_str(), names.c_str());
      return 1;
    }
    break;
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version are "errors" with exit code 0 in CLI11.
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 1;
  } catch (const Interrupted& e) {
    std::fprintf(stderr, "tvz: %s\n", e.what());
    return e.exit_code;
  } catch (const InputError& e) {
    std::fprintf(stderr, "tvz: error: %s\n", e.what());
    return 1;
  } catch (const InternalError& e) {
    std::fprintf(stderr, "tvz: internal error: %s\n(a defect in tvz, not in the input: please report it with the command line)\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "tvz: internal error: %s\n", e.what());
    return 2;
  }
  return 0;
}
