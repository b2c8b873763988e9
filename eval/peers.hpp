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

// VTK's volume mappers as a frame-time peer: the developers' script vtk_render.py (in the peers
// folder at configure time) run with python3-vtk9, under xvfb-run when there is no display.
// It renders the .vti's scalar array `array` at size × size with the `vortex` transfer function
// over the array's 0.5–99.5 percentiles and tvz's default sample distance (half the smallest
// spacing), lit or not, from its own camera: its frame time is comparable, its image is not.
enum class VtkMapper { cpu, gpu };  // vtkFixedPointVolumeRayCastMapper, vtkOpenGLGPUVolumeRayCastMapper
const char* vtk_mapper_name(VtkMapper m);
// Whether the script, python3 with vtk and (without $DISPLAY) xvfb-run are there; `why_not`
// says what is missing. Runs python3 once (cached).
bool vtk_available(std::string* why_not = nullptr);
// Mean ms per frame over `frames` frames after a warm-up frame, as the script measures it.
// Errors: unsupported (not available), internal (the script failed; its output in the message).
Result<double> run_vtk_frames(const std::string& vti, const std::string& array, int size, VtkMapper mapper, bool light, int frames);

}  // namespace tvz::eval
