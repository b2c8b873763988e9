#include "eval/peers.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <mutex>

#ifdef TVZ_HAVE_ZFP
#include <zfp.h>
#endif

namespace tvz::eval {

#ifdef TVZ_HAVE_SZ3
// eval/peer_sz3.cpp, compiled apart (third-party templates, built without our warnings and
// sanitizers).
Result<uint64_t> sz3_compress(const float* values, const std::array<int64_t, 3>& dims, double bound, std::vector<char>& out);
Status sz3_decompress(const std::vector<char>& in, const std::array<int64_t, 3>& dims, double bound, float* out);
std::string sz3_version();
#endif

namespace {
double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

#ifdef TVZ_HAVE_ZFP
// One zfp stream over `buffer` in fixed-accuracy (bound ≥ 0) or reversible (bound < 0) mode.
struct ZfpStream {
  zfp_stream* zs = nullptr;
  bitstream* bs = nullptr;
  zfp_field* field = nullptr;
  ZfpStream(float* data, const std::array<int64_t, 3>& d, double bound, std::vector<uint8_t>& buffer, bool size_buffer) {
    field = zfp_field_3d(data, zfp_type_float, static_cast<size_t>(d[0]), static_cast<size_t>(d[1]), static_cast<size_t>(d[2]));
    zs = zfp_stream_open(nullptr);
    if (bound < 0) zfp_stream_set_reversible(zs);
    else zfp_stream_set_accuracy(zs, bound);
    if (size_buffer) buffer.resize(zfp_stream_maximum_size(zs, field));
    bs = stream_open(buffer.data(), buffer.size());
    zfp_stream_set_bit_stream(zs, bs);
    zfp_stream_rewind(zs);
  }
  ~ZfpStream() {
    zfp_field_free(field);
    zfp_stream_close(zs);
    stream_close(bs);
  }
  ZfpStream(const ZfpStream&) = delete;
  ZfpStream& operator=(const ZfpStream&) = delete;
};
#endif
}  // namespace

const char* peer_name(Peer p) { return p == Peer::zfp ? "zfp" : "sz3"; }

bool peer_available(Peer p, std::string* why_not) {
  (void)why_not;  // unused when both peers are built
  if (p == Peer::zfp) {
#ifdef TVZ_HAVE_ZFP
    return true;
#else
    if (why_not) *why_not = "zfp: this build has no zfp (install libzfp-dev and reconfigure)";
    return false;
#endif
  }
#ifdef TVZ_HAVE_SZ3
  return true;
#else
  if (why_not) *why_not = "sz3: this build has no SZ3 (it is built from ../shared/peers/SZ3-*.tar.gz when that folder is present at configure time)";
  return false;
#endif
}

std::string peer_version(Peer p) {
  if (p == Peer::zfp) {
#ifdef TVZ_HAVE_ZFP
    return std::string("zfp ") + ZFP_VERSION_STRING;
#else
    return "zfp (absent)";
#endif
  }
#ifdef TVZ_HAVE_SZ3
  return "SZ3 " + sz3_version();
#else
  return "SZ3 (absent)";
#endif
}

Result<PeerRun> run_peer(Peer p, const std::vector<float>& values, const std::array<int64_t, 3>& dims, double bound, int repeat) {
  if (dims[0] <= 0 || dims[1] <= 0 || dims[2] <= 0 || static_cast<uint64_t>(dims[0] * dims[1] * dims[2]) != values.size())
    return Error{ErrorCode::bad_argument, std::string(peer_name(p)) + ": dims do not match the number of values"};
  if (!std::isfinite(bound) || bound == 0)
    return Error{ErrorCode::bad_argument, std::string(peer_name(p)) + ": the error bound must be finite and non-zero (negative: lossless)"};
  std::string why;
  if (!peer_available(p, &why)) return Error{ErrorCode::unsupported, why};
  repeat = std::max(1, repeat);
  PeerRun run;
  run.decoded.assign(values.size(), 0.0f);
  run.encode_ms = run.decode_ms = INFINITY;
  if (p == Peer::zfp) {
#ifdef TVZ_HAVE_ZFP
    std::vector<float> input = values;  // zfp takes a non-const pointer
    std::vector<uint8_t> buffer;
    for (int r = 0; r < repeat; ++r) {
      ZfpStream s(input.data(), dims, bound, buffer, true);
      const auto t0 = std::chrono::steady_clock::now();
      const size_t n = zfp_compress(s.zs, s.field);
      run.encode_ms = std::min(run.encode_ms, ms_since(t0));
      if (n == 0) return Error{ErrorCode::internal, "zfp: compression failed"};
      run.bytes = n;
    }
    for (int r = 0; r < repeat; ++r) {
      ZfpStream s(run.decoded.data(), dims, bound, buffer, false);
      const auto t0 = std::chrono::steady_clock::now();
      const size_t n = zfp_decompress(s.zs, s.field);
      run.decode_ms = std::min(run.decode_ms, ms_since(t0));
      if (n == 0) return Error{ErrorCode::internal, "zfp: decompression failed"};
    }
    return run;
#endif
  }
#ifdef TVZ_HAVE_SZ3
  if (bound < 0) return Error{ErrorCode::unsupported, "sz3: no lossless mode for floats"};
  std::vector<char> stream;
  for (int r = 0; r < repeat; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    auto n = sz3_compress(values.data(), dims, bound, stream);
    run.encode_ms = std::min(run.encode_ms, ms_since(t0));
    if (!n) return n.error();
    run.bytes = *n;
  }
  for (int r = 0; r < repeat; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    if (auto st = sz3_decompress(stream, dims, bound, run.decoded.data()); !st.ok()) return st.error();
    run.decode_ms = std::min(run.decode_ms, ms_since(t0));
  }
  return run;
#else
  return Error{ErrorCode::unsupported, why};
#endif
}

namespace {
std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// Runs `command` through the shell; its stdout and stderr, and whether it exited 0.
bool run_command(const std::string& command, std::string& output) {
  output.clear();
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return false;
  char buf[4096];
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, p)) > 0;) output.append(buf, n);
  return ::pclose(p) == 0;
}

std::string vtk_script() {
#ifdef TVZ_PEERS_DIR
  const std::string path = std::string(TVZ_PEERS_DIR) + "/vtk_render.py";
  if (std::filesystem::exists(path)) return path;
#endif
  return "";
}

// Debian's python3 (where python3-vtk9 installs vtk), not whichever python3 is first on PATH.
std::string python() { return std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3"; }

// "xvfb-run -a -s ... " when there is no display (the script's off-screen window still needs an
// X server on Debian's VTK 9.1), "" with one.
std::string display_prefix() {
  const char* d = std::getenv("DISPLAY");
  return d != nullptr && *d != 0 ? "" : "xvfb-run -a -s '-screen 0 1280x1024x24' ";
}
}  // namespace

const char* vtk_mapper_name(VtkMapper m) { return m == VtkMapper::cpu ? "vtk-cpu" : "vtk-gpu"; }

bool vtk_available(std::string* why_not) {
  static std::once_flag once;
  static std::string why;
  std::call_once(once, [] {
    if (vtk_script().empty()) {
      why = "vtk: no vtk_render.py in the peers folder this build was configured with";
      return;
    }
    std::string out;
    if (!run_command(python() + " -c 'import vtk'", out)) {
      why = "vtk: python3 cannot import vtk (install python3-vtk9)";
      return;
    }
    if (!display_prefix().empty() && !run_command("command -v xvfb-run", out)) why = "vtk: no $DISPLAY and no xvfb-run (install xvfb)";
  });
  if (why_not) *why_not = why;
  return why.empty();
}

Result<double> run_vtk_frames(const std::string& vti, const std::string& array, int size, VtkMapper mapper, bool light, int frames) {
  std::string why;
  if (!vtk_available(&why)) return Error{ErrorCode::unsupported, why};
  const std::string cmd = display_prefix() + python() + " " + shell_quote(vtk_script()) + " " + shell_quote(vti) + " " + shell_quote(array) + " " +
                          std::to_string(size) + " " + (mapper == VtkMapper::cpu ? "cpu" : "gpu") + " " + std::to_string(std::max(1, frames)) +
                          " - " + (light ? "on" : "off");
  std::string out;
  const bool ok = run_command(cmd, out);
  // The script's last line: "vtk cpu 512x512 light on: 123.4 ms/frame".
  const size_t at = out.rfind(" ms/frame");
  const size_t colon = at == std::string::npos ? std::string::npos : out.rfind(": ", at);
  if (!ok || colon == std::string::npos)
    return Error{ErrorCode::internal, std::string(vtk_mapper_name(mapper)) + ": " + cmd + " failed: " + out.substr(0, 400)};
  return std::strtod(out.c_str() + colon + 2, nullptr);
}

}  // namespace tvz::eval
