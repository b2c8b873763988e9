#pragma once
// Shared by the subcommands: how failures become exit codes, and output helpers.
//   exit 0  success
//   exit 1  bad input or usage (message names the file, field or offset, and what was expected)
//   exit 2  internal error
//   exit 130/143  stopped by SIGINT/SIGTERM (tvz convert; the message says what was kept)
#include <CLI/CLI.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::cli {

// Bad input or usage: exit code 1.
struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct GlobalOptions {
  bool quiet = false;
};

// A broken guarantee of tvz itself (ErrorCode::internal, or an invariant a command checks after
// doing its work): exit code 2, with a request to report it.
struct InternalError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// A run stopped on request (SIGINT/SIGTERM) at a durable point: main prints the message and
// exits with `exit_code` (128 + the signal: 130 for SIGINT, 143 for SIGTERM).
struct Interrupted : std::runtime_error {
  Interrupted(const std::string& message, int code) : std::runtime_error(message), exit_code(code) {}
  int exit_code;
};

// Throws InputError carrying the error's message (suffixed with the error code name), or
// InternalError for ErrorCode::internal.
[[noreturn]] void throw_error(const Error& e);
inline void check(const Status& s) {
  if (!s.ok()) throw_error(s.error());
}
template <class T>
T unwrap(Result<T> r) {
  if (!r.ok()) throw_error(r.error());
  return std::move(r).value();
}

// Opens an input dataset (formats::open_dataset), throwing as unwrap does, and prints the
// reader's notices (what it assumed where the file left a choice open) on stderr, with or
// without --quiet: they say how the data was read, not how far the work is.
formats::DatasetPtr open_input(const std::string& path);

// The steps a step selection stands for, out of `count` steps of `source`: "all", one index
// "T" (0-based, as `tvz info` numbers them), or an inclusive range "A:B". Throws InputError
// naming `option`, the text and the valid range.
std::vector<size_t> parse_step_list(const std::string& text, size_t count, const std::string& source, const std::string& option);

// Human-readable byte count ("12.3 MB") and number with SI suffix.
std::string format_bytes(double bytes);
std::string format_double(double v, int significant = 6);

// Registration of each subcommand (cmd_<name>.cpp).
void add_info_command(CLI::App& app, GlobalOptions& g);
void add_synth_command(CLI::App& app, GlobalOptions& g);
void add_demo_command(CLI::App& app, GlobalOptions& g);
void add_render_command(CLI::App& app, GlobalOptions& g);
void add_view_command(CLI::App& app, GlobalOptions& g);
void add_convert_command(CLI::App& app, GlobalOptions& g);
void add_decode_command(CLI::App& app, GlobalOptions& g);
void add_verify_command(CLI::App& app, GlobalOptions& g);
void add_features_command(CLI::App& app, GlobalOptions& g);
void add_eval_command(CLI::App& app, GlobalOptions& g);

}  // namespace tvz::cli
