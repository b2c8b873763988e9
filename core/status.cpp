#include "core/status.hpp"

namespace tvz {

const char* error_code_name(ErrorCode code) {
  switch (code) {
    case ErrorCode::ok: return "ok";
    case ErrorCode::io: return "io";
    case ErrorCode::bad_magic: return "bad_magic";
    case ErrorCode::bad_version: return "bad_version";
    case ErrorCode::syntax: return "syntax";
    case ErrorCode::unsupported: return "unsupported";
    case ErrorCode::bad_dtype: return "bad_dtype";
    case ErrorCode::bad_dims: return "bad_dims";
    case ErrorCode::truncated: return "truncated";
    case ErrorCode::out_of_range: return "out_of_range";
    case ErrorCode::corrupt: return "corrupt";
    case ErrorCode::non_monotone: return "non_monotone";
    case ErrorCode::not_finite: return "not_finite";
    case ErrorCode::trailing: return "trailing";
    case ErrorCode::bad_argument: return "bad_argument";
    case ErrorCode::too_large: return "too_large";
    case ErrorCode::internal: return "internal";
    case ErrorCode::interrupted: return "interrupted";
  }
  return "unknown";
}

}  // namespace tvz
