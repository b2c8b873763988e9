#pragma once
// The compressors tvz eval measures beside tvz, on the same float volumes at the same absolute
// error bound: zfp (the library, fixed-accuracy mode; reversible mode for lossless) and SZ3
// (Argonne's error-bounded compressor, header-only, built from ../shared/peers when that folder
// is present at configure time). Either may be absent from a build; peer_available says so and
// why, and the callers skip it, saying so.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::eval {

enum class Peer { zfp, sz3 };

const char* peer_name(Peer p);
// Whether this build has the peer; `why_not` says what is missing when not.
bool peer_available(Peer p, std::string* why_not = nullptr);
// "zfp 1.0.0", "SZ3 3.3.2".
std::string peer_version(Peer p);

struct PeerRun {
  uint64_t bytes = 0;         // compressed size, the stream's own header included
  double encode_ms = 0, decode_ms = 0;  // fastest of `repeat` runs, single thread
  std::vector<float> decoded;
};

// Compresses the float volume `values` (dims x fastest) with absolute error bound `bound`
// (lossless: bound < 0; zfp reversible, SZ3 unsupported) and decompresses it, `repeat` times
// each (≥ 1), keeping the fastest. Errors: unsupported (peer not built, or no lossless mode),
// bad_argument (dims not matching values, bound 0 or not finite), internal (the peer failed).
Result<PeerRun> run_peer(Peer p, const std::vector<float>& values, const std::array<int64_t, 3>& dims, double bound, int repeat);

}  // namespace tvz::eval
