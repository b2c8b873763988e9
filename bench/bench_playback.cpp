// Playback of a compressed series, frame after frame, by the paths a viewer can take (issue 11,
// item 7), side by side in one run on the same series, camera and GL context kind:
//
//  (a) sync:  today's synchronous pipeline, playback::FrameRenderer with the GPU backend (what
//             `tvz render` and `tvz view` run): per frame plan_frame (LOD from the block
//             statistics, no budget: full resolution wherever the TFs show something), read the
//             block prefixes in one gathered pass, upload them, decode in GLSL (TSP residual
//             blocks against their parent's brick, "same" blocks show the coded ancestor's
//             brick), ray cast, read the image back. All on the render thread: every frame that
//             has to load something waits for it (a stall).
//  (b) raw:   the uncompressed alternative. Before playing, every step is decoded once (full
//             resolution, archive::reconstruct_block) to one raw 16-bit file per step and field
//             in the temporary folder. Per frame both files are read (pread, page cache) and
//             uploaded whole into one GL_R16 3D texture per field (glTextureSubImage3D from
//             client memory, until glFinish). Measured: read + upload. No ray caster for a plain
//             3D texture exists in tvz, so the render column of (b) is NOT measured on that
//             texture: it is (a)'s measured ray-casting time of the same step (full-resolution
//             bricks resident in the atlas, only visible blocks sampled), added to (b)'s frame
//             time. A ray caster of the raw texture would sample the invisible blocks too, so
//             (b)'s frame time is a lower bound.
//  (c) engine: the streaming engine (playback::Engine, playback/engine.hpp; play_engine below):
//             a loader thread reads ahead, the render thread shows a step when it is ready and
//             the resident bricks otherwise (a stall); bytes read and stalls as the engine's
//             FrameReport counts them.
//
// Per path: frames per second (1000 / mean frame ms), stalls ((a), (b): frames in which the
// render thread waited for reading, decoding or uploading; (c): the engine's), per frame MB read
// from the files, MB the frame's bricks need (compressed, TSP parents included:
// FrameReport::loaded_bytes), MB of 16-bit samples and the bricks the frame decodes (TSP parents
// decoded for a residual included), MB uploaded, and ms per stage. The
// first frame (GL context, shader compilation, texture allocation) is reported apart and left
// out of the means. Bytes read by (a) and (c): FrameReport::read_bytes, the archive reader's own
// count (every pread, gaps included), each path with a fresh reader so that no payload cache
// carries over; (a) is checked against /proc/self/io rchar deltas around each frame (every
// read() of the process, page cache hits included). (b): the bytes its preads return. All read
// through a warm page cache unless --cold (posix_fadvise DONTNEED on the archive and the raw
// files before each frame).
//
// The series is made with the tvz binary (beside bench/, or $TVZ_BIN) in a temporary folder:
// `tvz synth boundary-layer --dims W,H,D --steps N` and `tvz convert --fields lambda2,udist
// --error 1e-3r` (the TSP layout convert chooses). Scene as `tvz render --tf lambda2=vortex
// --tf udist=disturbance` places it (presets from playback::archive_field_statistics), weight
// 0.5, lit, interblock sampling, tvz render's default view (diagonal), fixed or slowly orbiting.
//
// Run (defaults finish in minutes on llvmpipe):
//   ninja -C build tvz bench_playback && build/bench/bench_playback
//   build/bench/bench_playback --seed-size          # 512x128x128, 48 steps, 1024x576
//   build/bench/bench_playback --dims 512,128,128 --steps 48 --size 1024x576,1024x1024 --orbit 0.5
// --image last_%s.png writes (a)'s last frame of each size (to see what is measured).
// Environment: TVZ_BENCH_DIMS, TVZ_BENCH_STEPS, TVZ_BENCH_SIZE (as the options), TVZ_BIN,
// TVZ_BENCH_DIR (where the temporary folder goes; about 16 bytes per voxel and step at the
// peak, while convert runs beside the velocity steps: about 7 GB at the seed size).
#include <epoxy/gl.h>
#include <fcntl.h>
#include <unistd.h>
#include <glm/glm.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <unordered_set>
#include <vector>

#include "archive/archive.hpp"
#include "archive/info.hpp"
#include "archive/tsp.hpp"
#include "formats/image.hpp"
#include "gpu/context.hpp"
#include "playback/engine.hpp"
#include "playback/frame.hpp"
#include "render/brick_cache.hpp"
#include "render/transfer_function.hpp"

namespace {

namespace fs = std::filesystem;
using namespace tvz;
using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

struct Size {
  int width = 0, height = 0;
};

struct Options {
  std::array<int64_t, 3> dims{256, 96, 64};
  int steps = 16;
  std::vector<Size> sizes{{512, 288}};
  double orbit_degrees = 0;  // camera turn per frame about the vertical axis
  int loops = 1;             // times the series is played (later loops: what stays resident)
  bool cold = false;         // drop the files' pages before each frame
  bool per_frame = false;    // print every frame
  bool keep = false;         // keep the temporary folder
  std::string image;         // write (a)'s last frame of each size here (PNG; "%s" replaced by WxH)
};

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr,
               "bench_playback: %s\n"
               "usage: bench_playback [--dims W,H,D] [--steps N] [--size WxH[,WxH...]] [--seed-size] [--orbit DEG]\n"
               "                      [--loops L] [--cold] [--per-frame] [--keep] [--image FILE.png]\n",
               why.c_str());
  std::exit(2);
}

std::array<int64_t, 3> parse_dims(const std::string& s) {
  std::array<int64_t, 3> d{};
  long long x = 0, y = 0, z = 0;
  char tail = 0;
  if (std::sscanf(s.c_str(), "%lld,%lld,%lld%c", &x, &y, &z, &tail) != 3 || x < 8 || y < 8 || z < 8)
    usage("--dims " + s + ": expected W,H,D, each at least 8");
  d = {x, y, z};
  return d;
}

std::vector<Size> parse_sizes(const std::string& s) {
  std::vector<Size> out;
  size_t at = 0;
  while (at <= s.size()) {
    const size_t end = std::min(s.find(',', at), s.size());
    const std::string one = s.substr(at, end - at);
    int w = 0, h = 0;
    char tail = 0;
    if (std::sscanf(one.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w < 1 || h < 1 || w > 16384 || h > 16384)
      usage("--size " + s + ": expected WxH[,WxH...], e.g. 1024x576");
    out.push_back({w, h});
    at = end + 1;
  }
  return out;
}

int parse_int(const std::string& s, const char* what, int lo) {
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (end == s.c_str() || *end || v < lo || v > 100000)
    usage(std::string(what) + " " + s + ": expected an integer >= " + std::to_string(lo));
  return static_cast<int>(v);
}

Options parse_options(int argc, char** argv) {
  Options o;
  if (const char* e = std::getenv("TVZ_BENCH_DIMS")) o.dims = parse_dims(e);
  if (const char* e = std::getenv("TVZ_BENCH_STEPS")) o.steps = parse_int(e, "TVZ_BENCH_STEPS", 2);
  if (const char* e = std::getenv("TVZ_BENCH_SIZE")) o.sizes = parse_sizes(e);
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(a + " needs a value");
      return argv[++i];
    };
    if (a == "--dims")
      o.dims = parse_dims(value());
    else if (a == "--steps")
      o.steps = parse_int(value(), "--steps", 2);
    else if (a == "--size")
      o.sizes = parse_sizes(value());
    else if (a == "--seed-size") {
      o.dims = {512, 128, 128};
      o.steps = 48;
      o.sizes = {{1024, 576}};
    } else if (a == "--orbit") {
      const std::string v = value();
      char* end = nullptr;
      o.orbit_degrees = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end || !std::isfinite(o.orbit_degrees))
        usage("--orbit " + v + ": expected degrees per frame");
    } else if (a == "--loops")
      o.loops = parse_int(value(), "--loops", 1);
    else if (a == "--cold")
      o.cold = true;
    else if (a == "--per-frame")
      o.per_frame = true;
    else if (a == "--keep")
      o.keep = true;
    else if (a == "--image")
      o.image = value();
    else
      usage("unknown argument " + a);
  }
  return o;
}

// ---------------------------------------------------------------------------------------------
// Bytes read by this process: /proc/self/io rchar (read(), pread() and friends, any file, page
// cache hits included), less the bytes of reading /proc/self/io itself.

struct IoSample {
  uint64_t rchar = 0;
  uint64_t own_bytes = 0;  // what reading /proc/self/io added (counted at the next sample)
};
IoSample io_sample() {
  IoSample s;
  const int fd = ::open("/proc/self/io", O_RDONLY | O_CLOEXEC);
  if (fd < 0) return s;
  char buf[1024];
  const ssize_t n = ::read(fd, buf, sizeof buf - 1);
  ::close(fd);
  if (n <= 0) return s;
  buf[n] = 0;
  s.own_bytes = static_cast<uint64_t>(n);
  if (const char* p = std::strstr(buf, "rchar:")) s.rchar = std::strtoull(p + 6, nullptr, 10);
  return s;
}
uint64_t io_delta(const IoSample& before, const IoSample& after) {
  const uint64_t d = after.rchar - before.rchar;
  return d > before.own_bytes ? d - before.own_bytes : 0;
}

void drop_pages(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  ::posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED);
  ::close(fd);
}

// ---------------------------------------------------------------------------------------------
// The series

struct Series {
  fs::path dir;
  std::string archive_path;
  std::unique_ptr<archive::ArchiveReader> reader;
  archive::ArchiveInfo info;
  playback::FrameSettings settings;             // camera filled per frame
  std::array<double, 3> lo{}, hi{};             // world box
  std::vector<std::array<std::string, 2>> raw;  // per step: lambda2, udist raw 16-bit files
  uint64_t archive_bytes = 0;
  size_t nodes = 0;
  double make_s = 0, raw_s = 0;
};

std::string tvz_binary() {
  if (const char* e = std::getenv("TVZ_BIN")) return e;
  std::error_code ec;
  const fs::path self = fs::canonical("/proc/self/exe", ec);
  return (self.parent_path().parent_path() / "tvz").string();
}

std::string quote(const std::string& s) {
  return "'" + s + "'";
}

void run_or_die(const std::string& cmd, const std::string& log) {
  const int rc = std::system((cmd + " > " + quote(log) + " 2>&1").c_str());
  if (rc != 0) {
    std::fprintf(stderr, "bench_playback: failed (%d): %s\n(output in %s)\n", rc, cmd.c_str(), log.c_str());
    std::exit(1);
  }
}

// Every step's two fields at full resolution, decoded once with the CPU reference
// (archive::reconstruct_block along the TSP chains), written as raw little-endian uint16,
// x fastest, the archive's quantized codes (what the GPU atlas holds too). One reader per thread.
std::string write_raw_volumes(Series& s) {
  const auto& layout = s.reader->layout();
  const int B = layout.block_size;
  const auto grid = layout.block_grid();
  const auto d = layout.dims;
  const size_t steps = s.info.times.size();
  s.raw.resize(steps);
  const unsigned threads =
      std::max(1u, std::min<unsigned>(std::thread::hardware_concurrency(), static_cast<unsigned>(steps)));
  std::vector<std::string> errors(threads);
  std::vector<std::thread> pool;
  for (unsigned t = 0; t < threads; ++t)
    pool.emplace_back([&, t] {
      auto r = archive::ArchiveReader::open(s.archive_path);
      if (!r) {
        errors[t] = r.error().message;
        return;
      }
      archive::ArchiveReader& reader = **r;
      std::vector<uint16_t> vol(static_cast<size_t>(d[0] * d[1] * d[2]));
      for (size_t step = t; step < steps; step += threads) {
        auto node = archive::node_for_step(reader, step);
        if (!node) {
          errors[t] = node.error().message;
          return;
        }
        for (int f = 0; f < 2; ++f) {
          for (int64_t b = 0; b < layout.block_count(); ++b) {
            auto samples = archive::reconstruct_block(reader, *node, f, b, B);
            if (!samples) {
              errors[t] = "step " + std::to_string(step) + " field " + std::to_string(f) + " block " +
                          std::to_string(b) + ": " + samples.error().message;
              return;
            }
            const int64_t bx = b % grid[0], by = (b / grid[0]) % grid[1], bz = b / (grid[0] * grid[1]);
            for (int64_t z = 0; z < B && bz * B + z < d[2]; ++z)
              for (int64_t y = 0; y < B && by * B + y < d[1]; ++y) {
                const int64_t nx = std::min<int64_t>(B, d[0] - bx * B);
                std::memcpy(&vol[static_cast<size_t>(bx * B + d[0] * (by * B + y + d[1] * (bz * B + z)))],
                            &(*samples)[static_cast<size_t>(B * (y + B * z))],
                            static_cast<size_t>(nx) * sizeof(uint16_t));
              }
          }
          const std::string path =
              (s.dir / ("step" + std::to_string(step) + "_" + s.info.fields[static_cast<size_t>(f)].name + ".u16"))
                  .string();
          FILE* out = std::fopen(path.c_str(), "wb");
          const bool written = out && std::fwrite(vol.data(), sizeof(uint16_t), vol.size(), out) == vol.size();
          if (out && std::fclose(out) != 0) out = nullptr;
          if (!written || !out) {
            errors[t] = "cannot write " + path;
            return;
          }
          s.raw[step][static_cast<size_t>(f)] = path;
        }
      }
    });
  for (auto& th : pool) th.join();
  for (const auto& e : errors)
    if (!e.empty()) return e;
  return {};
}

Series make_series(const Options& o) {
  Series s;
  const auto t0 = Clock::now();
  const fs::path base =
      std::getenv("TVZ_BENCH_DIR") ? fs::path(std::getenv("TVZ_BENCH_DIR")) : fs::temp_directory_path();
  s.dir = base / ("tvz_bench_playback_" + std::to_string(::getpid()));
  fs::create_directories(s.dir);
  const std::string tvz = tvz_binary();
  const std::string json = (s.dir / "bl.json").string();
  s.archive_path = (s.dir / "bl.tvz").string();
  const std::string dims =
      std::to_string(o.dims[0]) + "," + std::to_string(o.dims[1]) + "," + std::to_string(o.dims[2]);
  run_or_die(quote(tvz) + " synth boundary-layer --dims " + dims + " --steps " + std::to_string(o.steps) + " -o " +
                 quote(json),
             (s.dir / "synth.log").string());
  run_or_die(
      quote(tvz) + " convert " + quote(json) + " -o " + quote(s.archive_path) + " --fields lambda2,udist --error 1e-3r",
      (s.dir / "convert.log").string());
  // The source steps (float velocity) are not needed any more and are the largest files.
  for (const auto& e : fs::directory_iterator(s.dir))
    if (e.path() != s.archive_path && e.path().extension() != ".log") fs::remove_all(e.path());
  s.make_s = ms_since(t0) / 1e3;
  auto r = archive::ArchiveReader::open(s.archive_path);
  if (!r) {
    std::fprintf(stderr, "bench_playback: %s: %s\n", s.archive_path.c_str(), r.error().message.c_str());
    std::exit(1);
  }
  s.reader = std::move(r).value();
  auto info = archive::read_info(*s.reader, s.archive_path);
  if (!info) {
    std::fprintf(stderr, "bench_playback: %s: %s\n", s.archive_path.c_str(), info.error().message.c_str());
    std::exit(1);
  }
  s.info = std::move(info).value();
  s.archive_bytes = fs::file_size(s.archive_path);
  s.nodes = s.reader->nodes().size();
  if (s.info.fields.size() != 2 || s.info.fields[0].name != "lambda2" || s.info.fields[1].name != "udist") {
    std::fprintf(stderr, "bench_playback: %s: expected the fields lambda2, udist\n", s.archive_path.c_str());
    std::exit(1);
  }
  // The scene of `tvz render --tf lambda2=vortex --tf udist=disturbance`.
  const char* presets[2] = {"vortex", "disturbance"};
  for (int f = 0; f < 2; ++f) {
    const auto& af = s.info.fields[static_cast<size_t>(f)];
    const auto stats = playback::archive_field_statistics(*s.reader, s.info, f);
    auto placed = render::place_preset(presets[f], render::field_kind(af.source, af.name), stats, af.name);
    if (!placed) {
      std::fprintf(stderr, "bench_playback: preset %s on %s: %s\n", presets[f], af.name.c_str(),
                   placed.error().message.c_str());
      std::exit(1);
    }
    s.settings.fields.push_back({f, af.name, presets[f], std::move(placed->tf)});
  }
  s.settings.weight = 0.5;
  s.settings.light = true;
  s.settings.mode = render::SampleMode::interblock;
  for (size_t a = 0; a < 3; ++a) {
    s.lo[a] = s.info.grid.origin[a];
    s.hi[a] = s.lo[a] + static_cast<double>(s.reader->layout().dims[a] - 1) * s.info.grid.spacing[a];
  }
  const auto t1 = Clock::now();
  if (const std::string e = write_raw_volumes(s); !e.empty()) {
    std::fprintf(stderr, "bench_playback: decoding the raw volumes of %s: %s\n", s.archive_path.c_str(), e.c_str());
    std::exit(1);
  }
  s.raw_s = ms_since(t1) / 1e3;
  return s;
}

// The view `tvz render` frames by default (--view diagonal, perspective, fov 30: direction
// (0.6, -0.7, -1) fitted so that the box's eight corners lie inside the image with a 6 % margin,
// as cli's fit_camera does; cli is not linked here), the direction turned by `degrees` about the
// vertical axis (y).
render::Camera camera(const Series& s, Size size, double degrees) {
  constexpr double kMargin = 1.06, kFov = 30;
  const glm::dvec3 lo(s.lo[0], s.lo[1], s.lo[2]), hi(s.hi[0], s.hi[1], s.hi[2]), c = 0.5 * (lo + hi);
  const double t = glm::radians(degrees);
  const glm::dvec3 d0(0.6, -0.7, -1.0);
  const glm::dvec3 f = glm::normalize(
      glm::dvec3(d0.x * std::cos(t) + d0.z * std::sin(t), d0.y, -d0.x * std::sin(t) + d0.z * std::cos(t)));
  const glm::dvec3 r = glm::normalize(glm::cross(f, glm::dvec3(0, 1, 0))), u = glm::cross(r, f);
  const double aspect = static_cast<double>(size.width) / size.height, tn = std::tan(glm::radians(kFov) / 2);
  double distance = 0, radius = 0;
  for (int i = 0; i < 8; ++i) {
    const glm::dvec3 p = glm::dvec3(i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z) - c;
    const double x = std::abs(glm::dot(p, r)), y = std::abs(glm::dot(p, u)), z = glm::dot(p, f);
    radius = std::max(radius, glm::length(p));
    distance = std::max(distance, kMargin * std::max(y / tn, x / (tn * aspect)) - z);
  }
  distance = std::max(distance, 1.5 * radius);
  const glm::dvec3 eye = c - distance * f;
  render::Camera cam;
  cam.eye = {eye.x, eye.y, eye.z};
  cam.target = {c.x, c.y, c.z};
  cam.up = {u.x, u.y, u.z};
  cam.fov_y_degrees = kFov;
  cam.width = size.width;
  cam.height = size.height;
  return cam;
}

// ---------------------------------------------------------------------------------------------
// Frames and their summary

struct Frame {
  size_t step = 0;
  bool stall = false;
  uint64_t read = 0, needed = 0, decoded = 0, upload = 0;
  uint64_t rchar = 0;  // (a): /proc/self/io rchar delta around the frame, to check `read` against
  int64_t bricks = 0;  // bricks decoded (parents included)
  int64_t own = 0, residual = 0, same = 0, mean = 0;  // bricks shown, by kind (FrameReport)
  double plan_ms = 0, read_ms = 0, upload_ms = 0, decode_ms = 0, render_ms = 0, frame_ms = 0;
};

struct PathRun {
  std::string name;
  std::vector<Frame> frames;  // in play order; [0] is the first frame
  std::string note;           // why there are no frames
  bool exact_decoded = true;  // decoded/bricks are exact (see attribute)
  // (a): what the images show, so that a table of an empty scene is not mistaken for a result:
  // pixels with opacity > 0.01 in the last image, and ray samples per frame (mean).
  double covered = 0, samples = 0;
};

void print_frame(const char* path, const Frame& f) {
  std::printf(
      "  %-6s step %3zu %s read %8.3f MB needed %7.3f decoded %7.3f bricks %5lld upload %8.3f | plan %6.2f read %7.2f "
      "upload %7.2f "
      "decode %7.2f render %8.2f frame %8.2f ms\n",
      path, f.step, f.stall ? "stall" : "     ", f.read / 1e6, f.needed / 1e6, f.decoded / 1e6,
      static_cast<long long>(f.bricks), f.upload / 1e6, f.plan_ms, f.read_ms, f.upload_ms, f.decode_ms, f.render_ms,
      f.frame_ms);
  std::fflush(stdout);  // a run cut by a timeout keeps its frames
}

// A reader of its own for one path and size: the reader's payload cache would otherwise hand
// a later path the bytes an earlier one read, and its byte counter would mix them.
Result<std::unique_ptr<archive::ArchiveReader>> fresh_reader(const Series& s) {
  return archive::ArchiveReader::open(s.archive_path);
}

// What the frame decodes, brick by brick, as gpu::VolumeRenderer::update makes bricks: a
// level-1 brick is the block mean from the statistics (2 bytes up, nothing decoded); a brick of
// level >= 2 is the one of the first link of its coded chain (archive::coded_chain: a "same"
// block shows its coded ancestor's brick), decoded on the GPU from that link's prefix together
// with every link above it that is not resident (a residual needs its parent's brick). Bricks
// are keyed (node, field, block, level); those not seen before are the ones decoded while the
// cache has evicted nothing. Returns true when this model is what happened: the misses of the
// bricks shown are the renderer's and the bytes it uploaded are the model's (the prefixes packed,
// each batch of up to 32 MB padded to 4 bytes). Otherwise (evictions, or bricks made another
// way) decoded and bricks are printed as "?".
struct Attribution {
  std::unordered_set<render::BrickKey, render::BrickKeyHash> seen;
};
bool attribute(Attribution& at, const Series& s, const playback::FramePlan& plan, const playback::FrameReport& rep,
               Frame& f) {
  const int64_t nb = s.reader->layout().block_count();
  int64_t misses = 0;
  uint64_t payload = 0, means = 0;
  for (size_t i = 0; i < plan.load_fields.size(); ++i) {
    if (!plan.load_sel.field_needed.empty() && !plan.load_sel.field_needed[i]) continue;
    const int field = plan.load_fields[i];
    for (int64_t b = 0; b < nb; ++b) {
      const int level = plan.load_sel.level[static_cast<size_t>(b)];
      if (level == 0) continue;
      const size_t node =
          plan.block_nodes.empty() ? rep.node : plan.block_nodes[i * static_cast<size_t>(nb) + static_cast<size_t>(b)];
      const auto key = [&](size_t n) {
        return render::BrickKey{static_cast<uint32_t>(n), static_cast<uint32_t>(field), b,
                                static_cast<uint32_t>(level)};
      };
      if (level == 1) {
        if (at.seen.insert(key(node)).second) ++misses, ++means;
        continue;
      }
      auto chain = archive::coded_chain(*s.reader, node, field, b);
      if (!chain || chain->empty()) return false;
      for (size_t k = 0; k < chain->size(); ++k) {
        if (!at.seen.insert(key((*chain)[k])).second) break;  // resident: its parents are not needed
        if (k == 0) ++misses;
        auto bytes = s.reader->level_size((*chain)[k], field, b, level);
        if (!bytes) return false;
        payload += *bytes;
        f.decoded += static_cast<uint64_t>(level) * level * level * sizeof(uint16_t);
        ++f.bricks;
      }
    }
  }
  const uint64_t padding = 3 * (1 + payload / (uint64_t{32} << 20));
  const uint64_t upload = payload + 2 * means;
  return misses == rep.cache_misses && rep.evictions == 0 && rep.upload_bytes >= upload &&
         rep.upload_bytes <= upload + padding;
}

// (a) the synchronous pipeline of tvz render / tvz view.
PathRun play_sync(Series& s, const Options& o, Size size) {
  PathRun run{"(a) sync FrameRenderer", {}, {}, true};
  auto reader = fresh_reader(s);
  if (!reader) {
    run.note = reader.error().message;
    return run;
  }
  playback::FrameRenderer renderer(playback::Backend::gpu);
  playback::FrameSettings st = s.settings;
  Attribution at;
  const size_t steps = s.info.times.size();
  for (size_t i = 0; i < steps * static_cast<size_t>(o.loops); ++i) {
    const size_t step = i % steps;
    st.camera = camera(s, size, o.orbit_degrees * static_cast<double>(i));
    playback::FrameReport plan_rep;
    auto plan = playback::plan_frame(*s.reader, s.info, step, st, plan_rep);  // untimed: for the attribution only
    if (!plan) {
      run.note = "step " + std::to_string(step) + ": " + plan.error().message;
      run.frames.clear();
      return run;
    }
    if (o.cold) drop_pages(s.archive_path);
    playback::FrameReport rep;
    const IoSample io0 = io_sample();
    const auto t0 = Clock::now();
    auto img = renderer.render(**reader, s.info, step, st, &rep);
    const double frame_ms = ms_since(t0);
    const IoSample io1 = io_sample();
    if (!img) {
      run.note = "step " + std::to_string(step) + ": " + img.error().message;
      run.frames.clear();
      return run;
    }
    Frame f;
    f.step = step;
    f.stall = rep.cache_misses > 0;
    f.read = rep.read_bytes;  // the reader's own count (every pread, gaps included)
    f.rchar = io_delta(io0, io1);
    f.needed = rep.loaded_bytes;
    f.upload = rep.upload_bytes;
    f.own = rep.bricks_own;
    f.residual = rep.bricks_residual;
    f.same = rep.bricks_same;
    f.mean = rep.bricks_mean;
    f.plan_ms = rep.lod_ms;
    f.read_ms = rep.read_ms;
    f.upload_ms = rep.upload_ms;
    f.decode_ms = rep.gpu_decode_ms;
    f.render_ms = rep.render_ms;
    f.frame_ms = frame_ms;
    run.exact_decoded = attribute(at, s, *plan, rep, f) && run.exact_decoded;
    run.samples += static_cast<double>(rep.render.samples);
    if (i + 1 == steps * static_cast<size_t>(o.loops)) {
      int64_t covered = 0;
      for (size_t p = 3; p < img->pixels.size(); p += 4) covered += img->pixels[p] > 0.01f;
      run.covered =
          static_cast<double>(covered) / static_cast<double>(std::max<int64_t>(1, int64_t{size.width} * size.height));
      if (!o.image.empty()) {
        std::string path = o.image;
        if (const size_t at = path.find("%s"); at != std::string::npos)
          path.replace(at, 2, std::to_string(size.width) + "x" + std::to_string(size.height));
        if (const Status w = formats::write_png(path, *img); !w.ok())
          std::fprintf(stderr, "bench_playback: --image %s: %s\n", path.c_str(), w.message().c_str());
      }
    }
    run.frames.push_back(f);
    if (o.per_frame) print_frame("sync", f);
  }
  return run;
}

// (b) raw 16-bit volumes: read both fields' files and upload them whole, per frame; the ray
// casting time is (a)'s for the same step (see the top of the file).
PathRun play_raw(const Series& s, const Options& o, const PathRun& sync) {
  PathRun run{"(b) raw 16-bit + (a)'s render", {}, {}, true};
  if (sync.frames.empty()) {
    run.note = "needs (a)'s ray-casting times, and (a) failed";
    return run;
  }
  auto ctx = gpu::Context::create_headless();
  if (!ctx) {
    run.note = "no GL: " + ctx.error().message;
    return run;
  }
  const auto d = s.reader->layout().dims;
  const size_t voxels = static_cast<size_t>(d[0] * d[1] * d[2]);
  std::vector<uint16_t> host(voxels);
  GLuint tex[2] = {0, 0};
  const auto t_alloc = Clock::now();
  glCreateTextures(GL_TEXTURE_3D, 2, tex);
  for (GLuint t : tex)
    glTextureStorage3D(t, 1, GL_R16, static_cast<GLsizei>(d[0]), static_cast<GLsizei>(d[1]),
                       static_cast<GLsizei>(d[2]));
  glFinish();
  const double alloc_ms = ms_since(t_alloc);
  if (glGetError() != GL_NO_ERROR) {
    glDeleteTextures(2, tex);
    run.note = "cannot allocate two GL_R16 textures of " + std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" +
               std::to_string(d[2]);
    return run;
  }
  glPixelStorei(GL_UNPACK_ALIGNMENT, 2);
  const size_t steps = s.info.times.size();
  for (size_t i = 0; i < sync.frames.size(); ++i) {
    const size_t step = i % steps;
    Frame f;
    f.step = step;
    f.stall = true;  // read and upload on the render thread, every frame
    for (int field = 0; field < 2; ++field) {
      const std::string& path = s.raw[step][static_cast<size_t>(field)];
      if (o.cold) drop_pages(path);
      const auto t_read = Clock::now();
      const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
      uint64_t got = 0;
      const uint64_t want = voxels * sizeof(uint16_t);
      auto* dst = reinterpret_cast<uint8_t*>(host.data());
      while (fd >= 0 && got < want) {
        const ssize_t n = ::pread(fd, dst + got, want - got, static_cast<off_t>(got));
        if (n <= 0) break;
        got += static_cast<uint64_t>(n);
      }
      if (fd >= 0) ::close(fd);
      f.read_ms += ms_since(t_read);
      if (got != want) {
        glDeleteTextures(2, tex);
        run.note = path + ": read " + std::to_string(got) + " of " + std::to_string(want) + " bytes";
        run.frames.clear();
        return run;
      }
      f.read += got;
      const auto t_up = Clock::now();
      glTextureSubImage3D(tex[field], 0, 0, 0, 0, static_cast<GLsizei>(d[0]), static_cast<GLsizei>(d[1]),
                          static_cast<GLsizei>(d[2]), GL_RED, GL_UNSIGNED_SHORT, host.data());
      glFinish();
      f.upload_ms += ms_since(t_up);
      f.upload += want;
    }
    f.needed = f.read;
    f.render_ms = sync.frames[i].render_ms;
    f.frame_ms = f.read_ms + f.upload_ms + f.render_ms;
    if (i == 0) f.frame_ms += alloc_ms;
    run.frames.push_back(f);
    if (o.per_frame) print_frame("raw", f);
  }
  glDeleteTextures(2, tex);
  return run;
}

// (c) THE STREAMING ENGINE (issue 11, items 2-4): the same series, options and size through
// playback::Engine (playback/engine.hpp): the loader thread reads ahead of the playhead, the
// render thread shows each step when it is ready and otherwise the resident bricks (a stall).
// The playhead moves one step per frame, as fast as frames render; the engine's options are its
// defaults (EngineOptions: read-ahead depth and RAM budget, never wait).
PathRun play_engine(Series& s, const Options& o, Size size) {
  PathRun run{"(c) streaming engine", {}, {}, true};
  auto reader = fresh_reader(s);
  if (!reader) {
    run.note = reader.error().message;
    return run;
  }
  auto engine =
      playback::Engine::create(**reader, s.info, playback::Backend::gpu, playback::GpuContextSource::headless, {});
  if (!engine) {
    run.note = engine.error().message;
    return run;
  }
  playback::FrameSettings st = s.settings;
  st.camera = camera(s, size, 0);
  (*engine)->set_settings(st);
  const bool loop = o.loops > 1;
  (*engine)->set_playhead(0, +1, loop);
  Attribution at;
  const size_t steps = s.info.times.size();
  for (size_t i = 0; i < steps * static_cast<size_t>(o.loops); ++i) {
    const size_t step = i % steps;
    st.camera = camera(s, size, o.orbit_degrees * static_cast<double>(i));
    (*engine)->set_camera(st.camera);
    (*engine)->set_playhead(step, +1, loop);
    playback::FrameReport plan_rep;
    auto plan = playback::plan_frame(*s.reader, s.info, step, st, plan_rep);  // untimed: for the attribution only
    if (!plan) {
      run.note = "step " + std::to_string(step) + ": " + plan.error().message;
      run.frames.clear();
      return run;
    }
    playback::FrameReport rep;
    const auto t0 = Clock::now();
    auto img = (*engine)->render(step, &rep);
    const double frame_ms = ms_since(t0);
    if (!img) {
      run.note = "step " + std::to_string(step) + ": " + img.error().message;
      run.frames.clear();
      return run;
    }
    Frame f;
    f.step = step;
    f.stall = rep.stalls > 0;
    f.read = rep.read_bytes;  // counted by the reader: the loader's reads for this step included
    f.needed = rep.loaded_bytes;
    f.upload = rep.upload_bytes;
    f.own = rep.bricks_own;
    f.residual = rep.bricks_residual;
    f.same = rep.bricks_same;
    f.mean = rep.bricks_mean;
    f.plan_ms = rep.lod_ms;
    f.read_ms = rep.read_ms;
    f.upload_ms = rep.upload_ms;
    f.decode_ms = rep.gpu_decode_ms;
    f.render_ms = rep.render_ms;
    f.frame_ms = frame_ms;
    // A stalled frame loads nothing; its step's bricks are counted when a later frame shows it.
    if (!f.stall) run.exact_decoded = attribute(at, s, *plan, rep, f) && run.exact_decoded;
    run.frames.push_back(f);
    if (o.per_frame) print_frame("engine", f);
  }
  return run;
}

// ---------------------------------------------------------------------------------------------

struct Mean {
  double fps = 0;
  int64_t stalls = 0, frames = 0;
  Frame m;  // means over the frames after the first
};
Mean summarize(const PathRun& run) {
  Mean r;
  const size_t n = run.frames.size();
  if (n < 2) return r;
  r.frames = static_cast<int64_t>(n - 1);
  double read = 0, needed = 0, decoded = 0, upload = 0, bricks = 0, rchar = 0, own = 0, residual = 0, same = 0,
         mean = 0;
  for (size_t i = 1; i < n; ++i) {
    const Frame& f = run.frames[i];
    r.stalls += f.stall;
    read += static_cast<double>(f.read);
    needed += static_cast<double>(f.needed);
    decoded += static_cast<double>(f.decoded);
    upload += static_cast<double>(f.upload);
    bricks += static_cast<double>(f.bricks);
    own += static_cast<double>(f.own);
    residual += static_cast<double>(f.residual);
    same += static_cast<double>(f.same);
    mean += static_cast<double>(f.mean);
    rchar += static_cast<double>(f.rchar);
    r.m.plan_ms += f.plan_ms;
    r.m.read_ms += f.read_ms;
    r.m.upload_ms += f.upload_ms;
    r.m.decode_ms += f.decode_ms;
    r.m.render_ms += f.render_ms;
    r.m.frame_ms += f.frame_ms;
  }
  const double k = static_cast<double>(n - 1);
  r.m.read = static_cast<uint64_t>(read / k);
  r.m.needed = static_cast<uint64_t>(needed / k);
  r.m.decoded = static_cast<uint64_t>(decoded / k);
  r.m.upload = static_cast<uint64_t>(upload / k);
  r.m.bricks = std::lround(bricks / k);
  r.m.own = std::lround(own / k);
  r.m.residual = std::lround(residual / k);
  r.m.same = std::lround(same / k);
  r.m.mean = std::lround(mean / k);
  r.m.rchar = static_cast<uint64_t>(rchar / k);
  for (double* v : {&r.m.plan_ms, &r.m.read_ms, &r.m.upload_ms, &r.m.decode_ms, &r.m.render_ms, &r.m.frame_ms}) *v /= k;
  r.fps = r.m.frame_ms > 0 ? 1000.0 / r.m.frame_ms : 0;
  return r;
}

void print_table(const std::vector<PathRun>& runs, Size size) {
  std::printf("\n%dx%d  (means per frame over frames 2..N; MB = 10^6 bytes)\n", size.width, size.height);
  std::printf("%-30s %7s %8s %9s %9s %9s %8s %9s %7s %7s %7s %7s %8s %8s %9s\n", "path", "fps", "stalls", "read MB",
              "needed MB", "decoded MB", "bricks", "upload MB", "plan", "read", "upload", "decode", "render",
              "frame ms", "1st frame");
  for (const auto& run : runs) {
    if (run.frames.size() < 2) {
      std::printf("%-30s %s\n", run.name.c_str(), run.note.empty() ? "fewer than two frames" : run.note.c_str());
      continue;
    }
    const Mean r = summarize(run);
    char decoded[32], bricks[32];
    std::snprintf(decoded, sizeof decoded, run.exact_decoded ? "%.3f" : "?", r.m.decoded / 1e6);
    std::snprintf(bricks, sizeof bricks, run.exact_decoded ? "%lld" : "?", static_cast<long long>(r.m.bricks));
    std::printf("%-30s %7.2f %4lld/%-3lld %9.3f %9.3f %9s %8s %9.3f %7.2f %7.2f %7.2f %7.2f %8.2f %8.2f %9.1f\n",
                run.name.c_str(), r.fps, static_cast<long long>(r.stalls), static_cast<long long>(r.frames),
                r.m.read / 1e6, r.m.needed / 1e6, decoded, bricks, r.m.upload / 1e6, r.m.plan_ms, r.m.read_ms,
                r.m.upload_ms, r.m.decode_ms, r.m.render_ms, r.m.frame_ms, run.frames[0].frame_ms);
  }
}

}  // namespace

int main(int argc, char** argv) {
  const Options o = parse_options(argc, argv);
  char cam[64] = "fixed";
  if (o.orbit_degrees != 0) std::snprintf(cam, sizeof cam, "orbiting %g deg/frame", o.orbit_degrees);
  std::printf(
      "bench_playback: built-in boundary layer %lldx%lldx%lld, %d steps, fields lambda2 (vortex) + udist "
      "(disturbance), "
      "weight 0.5, lit, interblock, no budget, camera %s\n",
      static_cast<long long>(o.dims[0]), static_cast<long long>(o.dims[1]), static_cast<long long>(o.dims[2]), o.steps,
      cam);
  std::fflush(stdout);
  Series s = make_series(o);
  const auto& layout = s.reader->layout();
  const double raw_mb = static_cast<double>(layout.dims[0] * layout.dims[1] * layout.dims[2]) * 2 * 2 / 1e6;
  std::printf(
      "archive: %.2f MB, B=%d, %zu time nodes (%s), made in %.1f s; raw 16-bit: %.2f MB per step (2 fields), decoded "
      "in %.1f s; "
      "%s page cache%s\n",
      static_cast<double>(s.archive_bytes) / 1e6, layout.block_size, s.nodes,
      s.nodes > s.info.times.size() ? "TSP tree" : "per step", s.make_s, raw_mb, s.raw_s, o.cold ? "cold" : "warm",
      o.loops > 1 ? (", " + std::to_string(o.loops) + " loops").c_str() : "");
  {
    auto probe = gpu::Context::create_headless();
    if (probe)
      std::printf("GL: %s, %s; %u hardware threads\n", (*probe)->info().renderer.c_str(),
                  (*probe)->info().version.c_str(), std::thread::hardware_concurrency());
    else
      std::printf("GL: none (%s)\n", probe.error().message.c_str());
  }
  for (const Size size : o.sizes) {
    std::vector<PathRun> runs;
    runs.push_back(play_sync(s, o, size));
    runs.push_back(play_raw(s, o, runs[0]));
    runs.push_back(play_engine(s, o, size));
    print_table(runs, size);
    if (!runs[0].frames.empty())
      std::printf(
          "(a) images: %.1f %% of the pixels have opacity > 0.01 (last frame); %.2f M ray samples per frame; "
          "/proc/self/io rchar %.3f MB per frame (the reader counted %.3f); bricks shown per frame: own %lld, "
          "residual %lld, same %lld, mean %lld\n",
          100 * runs[0].covered, runs[0].samples / static_cast<double>(runs[0].frames.size()) / 1e6,
          summarize(runs[0]).m.rchar / 1e6, summarize(runs[0]).m.read / 1e6,
          static_cast<long long>(summarize(runs[0]).m.own), static_cast<long long>(summarize(runs[0]).m.residual),
          static_cast<long long>(summarize(runs[0]).m.same), static_cast<long long>(summarize(runs[0]).m.mean));
    std::fflush(stdout);
  }
  std::printf(
      "\nread: (a), (c) bytes the archive reader read from the file for the frame (FrameReport::read_bytes, page cache "
      "included); (b) its preads.\n"
      "needed: (a) compressed bytes of the frame's bricks, TSP parents included (FrameReport::loaded_bytes); (b) = "
      "read.\n"
      "decoded: 16-bit samples of the bricks the frame decodes on the GPU; bricks: how many (TSP parents a residual "
      "needs included;\n"
      "level-1 bricks are block means, not decoded). upload: bytes sent to the GPU (compressed prefixes, 2 per block "
      "mean).\n"
      "?: the renderer did not make its bricks as the bench models them (evictions, or another rule): see "
      "attribute().\n"
      "stalls: (a), (b) frames in which the render thread waited for reading, decoding or uploading; (c) frames "
      "shown from the\n"
      "resident bricks because their step was not ready (FrameReport::stalls). (c): plan and the file reads run on "
      "the loader\n"
      "thread ahead of the frame (their ms are still shown); frame ms is the render thread's.\n"
      "(b) render = (a)'s measured ray cast of the same step with its bricks resident (not a ray cast of the raw "
      "texture);\n"
      "(b) frame = read + upload + that render time. 1st frame: (a) includes creating the GL context and compiling "
      "shaders (and\n"
      "its rchar the driver's reads), (b) allocating its two textures and (a)'s first ray cast, (c) waits for its "
      "first step.\n");
  if (!o.keep) {
    s.reader.reset();
    std::error_code ec;
    fs::remove_all(s.dir, ec);
  } else {
    std::printf("kept %s\n", s.dir.string().c_str());
  }
  return 0;
}
