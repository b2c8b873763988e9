#pragma once
// Typed errors for every reader and decoder (zstd's zstd_errors.h habit): the numeric values of
// ErrorCode never change, so tests and tools may rely on them. Readers and codec cores return
// Status/Result and never throw; front ends (cli, viewer) may turn them into exceptions.
#include <cassert>
#include <string>
#include <utility>
#include <variant>

namespace tvz {

enum class ErrorCode : int {
  ok = 0,
  io = 1,            // the file could not be opened or read
  bad_magic = 2,     // not the format it claims to be
  bad_version = 3,   // a version this build does not read
  syntax = 4,        // header or descriptor text that does not parse
  unsupported = 5,   // valid in the format but not handled by tvz (named in the message)
  bad_dtype = 6,     // unknown or unusable element type
  bad_dims = 7,      // dimensions not positive, or their product overflows
  truncated = 8,     // fewer bytes than the header promises
  out_of_range = 9,  // an offset, size or index outside what exists
  corrupt = 10,      // checksum mismatch or inconsistent content
  non_monotone = 11, // coordinate array not strictly increasing
  not_finite = 12,   // NaN or Inf where a finite value is required
  trailing = 13,     // bytes left over after the data
  bad_argument = 14, // the caller asked for something that does not exist
  too_large = 15,    // exceeds a resource limit tvz enforces
  internal = 16,     // a guarantee of tvz itself was broken (a defect, not bad input)
  interrupted = 17,  // stopped on request (SIGINT/SIGTERM) at a durable point; the work so far is kept
};

// Stable short name of a code ("truncated", "non_monotone", ...); used in test expectations.
const char* error_code_name(ErrorCode code);

struct Error {
  ErrorCode code = ErrorCode::ok;
  std::string message;  // names the file, the field or offset, and what was expected
};

// Status: success or an Error.
class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(Error e) : error_(std::move(e)) {}  // NOLINT: implicit on purpose
  Status(ErrorCode code, std::string message) : error_{code, std::move(message)} {}
  bool ok() const { return error_.code == ErrorCode::ok; }
  explicit operator bool() const { return ok(); }
  ErrorCode code() const { return error_.code; }
  const std::string& message() const { return error_.message; }
  const Error& error() const { return error_; }

 private:
  Error error_;
};

// Result<T>: a T or an Error. Access to value() on an error is a programming error (asserted).
template <class T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}  // NOLINT
  Result(Error e) : v_(std::move(e)) { assert(std::get<Error>(v_).code != ErrorCode::ok); }  // NOLINT
  Result(Status s) : v_(s.error()) { assert(!s.ok()); }  // NOLINT
  Result(ErrorCode code, std::string message) : v_(Error{code, std::move(message)}) {}
  bool ok() const { return std::holds_alternative<T>(v_); }
  explicit operator bool() const { return ok(); }
  T& value() & { assert(ok()); return std::get<T>(v_); }
  const T& value() const& { assert(ok()); return std::get<T>(v_); }
  T&& value() && { assert(ok()); return std::get<T>(std::move(v_)); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const Error& error() const { assert(!ok()); return std::get<Error>(v_); }
  ErrorCode code() const { return ok() ? ErrorCode::ok : error().code; }
  Status status() const { return ok() ? Status() : Status(error()); }

 private:
  std::variant<T, Error> v_;
};

}  // namespace tvz

// Propagate a failing Status/Result from the current function.
#define TVZ_TRY(expr)                                   \
  do {                                                  \
    auto tvz_try_status_ = (expr);                      \
    if (!tvz_try_status_.ok()) return tvz_try_status_.error(); \
  } while (0)
