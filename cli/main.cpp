// tvz: compressed multiresolution time-varying volumes. One binary, one subcommand per job.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "cli/common.hpp"
#include "archive/archive.hpp"
#include "tvz/version.hpp"

// --version reports the build's format version; it must be the one the archive writer writes.
static_assert(tvz::kFormatVersion == tvz::archive::kArchiveFormatVersion);

// Edit distance with adjacent transpositions (optimal string alignment): "feilds" is one edit
// from "fields".
static size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::vector<size_t>> d(a.size() + 1, std::vector<size_t>(b.size() + 1));
  for (size_t i = 0; i <= a.size(); ++i) d[i][0] = i;
  for (size_t j = 0; j <= b.size(); ++j) d[0][j] = j;
  for (size_t i = 1; i <= a.size(); ++i)
    for (size_t j = 1; j <= b.size(); ++j) {
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1)});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  return d[a.size()][b.size()];
}

// For an option the command does not know ("--feilds"), the nearest of its long options within
// a few edits ("--fields"), or "" when none is near. Options of the main app (--quiet) count too.
static std::string unknown_option_hint(const CLI::App& app, const CLI::App& cmd, int argc, char** argv) {
  for (int i = 1; i < argc; ++i) {
    std::string word = argv[i];
    if (word.rfind("--", 0) != 0 || word == "--") continue;
    word = word.substr(0, word.find('='));
    if (cmd.get_option_no_throw(word) || app.get_option_no_throw(word)) continue;
    std::string best;
    size_t best_d = SIZE_MAX;
    for (const CLI::App* owner : {&cmd, &app})
      for (const CLI::Option* opt : owner->get_options())
        for (const auto& name : opt->get_lnames()) {
          const size_t dist = edit_distance(word.substr(2), name);
          if (dist < best_d) {
            best_d = dist;
            best = "--" + name;
          }
        }
    const std::string cmd_name = "tvz " + cmd.get_name();
    if (!best.empty() && best_d <= std::max<size_t>(2, (word.size() - 2) / 3))
      return "unknown option " + word + " for " + cmd_name + "; did you mean " + best + "? (" + cmd_name + " --help)";
    return "unknown option " + word + " for " + cmd_name + " (" + cmd_name + " --help lists them)";
  }
  return "";
}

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
  add_eval_command(app, global);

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
    // CLI11 only says that an unknown option "was not expected": name the command's nearest one.
    if (dynamic_cast<const CLI::ExtrasError*>(&e))
      for (const CLI::App* sub : app.get_subcommands({}))
        if (sub->parsed())
          if (const std::string hint = unknown_option_hint(app, *sub, argc, argv); !hint.empty()) {
            std::fprintf(stderr, "tvz: error: %s\n", hint.c_str());
            return 1;
          }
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
