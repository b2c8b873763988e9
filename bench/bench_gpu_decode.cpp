// GLSL block decode throughput (gpu/block_decoder.hpp) next to the CPU reference decoder on one
// thread, on 512 blocks of 16³ (a 128³ field) coded at q = 7, for a smooth and a turbulent-like
// synthetic field, at the full level and at level 8.
//   BM_GpuDecodeToBuffer  the whole call: upload, dispatch, glFinish, read back status + samples
//   BM_GpuDecodeToAtlas   upload, dispatch into an R16 atlas texture, glFinish, read back status
//   BM_CpuDecode          codec::decode_block for every block, one thread
//   BM_GpuDecodeToAtlasWide, BM_CpuDecodeWide  the same field quantized to 24-bit samples
//                         (codec/README.md, "Sample width") at the same physical bound
//                         (q = 1919: (q + ½)·Δ24 ≤ 7.5·Δ16), into the same R16 atlas (narrowed)
//                         and into 32-bit words: what wide samples cost the decoder
// MB/s counts the 16-bit output (level³ × 2 bytes per block); blocks/s is items_per_second.
// The decode_ms counter is the dispatch-to-glFinish part alone, per call; upload_ms packing and
// uploading payload + descriptors until glFinish. Argument `persistent`: 0 uploads with
// glNamedBufferSubData, 1 packs into the persistent mapped ring (BlockDecoderOptions::
// persistent_upload; falls back to 0 where buffer storage is missing). Real time throughout
// (GL work runs on llvmpipe's threads, not this one). Run:
//   ninja -C build-glsl bench_gpu_decode && build-glsl/bench/bench_gpu_decode
#include <benchmark/benchmark.h>
#include <epoxy/gl.h>

#include <cmath>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "codec/decoder.hpp"
#include "codec/encoder.hpp"
#include "gpu/block_decoder.hpp"
#include "gpu/context.hpp"
#include "gpu/shader.hpp"

namespace {

constexpr int kEdge = 128;
constexpr int kB = 16;
constexpr uint32_t kQ = 7;

// Sum of separable modes: smooth = a few long waves; turbulent = many, amplitude ∝ k^(-5/6)
// (a −5/3 energy spectrum), random phases.
std::vector<uint16_t> make_field(bool turbulent) {
  std::mt19937 rng(turbulent ? 2 : 1);
  std::uniform_real_distribution<double> phase(0, 6.283185307179586);
  const int modes = turbulent ? 48 : 4;
  std::vector<std::vector<double>> tx(modes), ty(modes), tz(modes);
  std::vector<double> amp(modes);
  for (int m = 0; m < modes; ++m) {
    const double k = turbulent ? 1.0 + m : 1.0 + 0.5 * m;
    amp[m] = std::pow(k, -5.0 / 6.0);
    const double w = 2 * 3.141592653589793 * k / kEdge;
    const double px = phase(rng), py = phase(rng), pz = phase(rng);
    for (int i = 0; i < kEdge; ++i) {
      tx[m].push_back(std::sin(w * i * (0.7 + 0.3 * (m % 3)) + px));
      ty[m].push_back(std::sin(w * i * (0.6 + 0.2 * (m % 4)) + py));
      tz[m].push_back(std::sin(w * i + pz));
    }
  }
  std::vector<double> f(static_cast<size_t>(kEdge) * kEdge * kEdge);
  double lo = 1e300, hi = -1e300;
  for (int z = 0; z < kEdge; ++z)
    for (int y = 0; y < kEdge; ++y)
      for (int x = 0; x < kEdge; ++x) {
        double v = 0;
        for (int m = 0; m < modes; ++m) v += amp[m] * tx[m][x] * ty[m][y] * tz[m][z];
        f[(static_cast<size_t>(z) * kEdge + y) * kEdge + x] = v;
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
  std::vector<uint16_t> q(f.size());
  for (size_t i = 0; i < f.size(); ++i) q[i] = static_cast<uint16_t>(std::lround((f[i] - lo) / (hi - lo) * 65535));
  return q;
}

// The same field on the 24-bit grid (sample_levels(24) = 65535·256 codes over [lo, hi]).
std::vector<uint32_t> make_field_wide(bool turbulent) {
  const std::vector<uint16_t> q16 = make_field(turbulent);
  // Refine the 16-bit codes by 256 and add the sub-step detail a smooth field has: a
  // deterministic low-amplitude ramp, so the 24-bit samples are not just shifted 16-bit ones.
  std::vector<uint32_t> q(q16.size());
  for (size_t i = 0; i < q.size(); ++i) q[i] = (uint32_t{q16[i]} << 8) | static_cast<uint32_t>((i * 37) & 0xff);
  return q;
}

constexpr uint32_t kQWide = 1919;

struct Corpus {
  std::vector<std::vector<uint8_t>> blocks;
  size_t compressed = 0;
};

// The field cut into kB³ blocks, each coded at tolerance q (16-bit or wide samples by T).
template <typename T>
void code_blocks(const std::vector<T>& f, uint32_t q, const tvz::codec::EncodeOptions& opt, Corpus& k) {
  std::vector<T> block(static_cast<size_t>(kB) * kB * kB);
  for (int bz = 0; bz < kEdge; bz += kB)
    for (int by = 0; by < kEdge; by += kB)
      for (int bx = 0; bx < kEdge; bx += kB) {
        for (int z = 0; z < kB; ++z)
          for (int y = 0; y < kB; ++y)
            for (int x = 0; x < kB; ++x)
              block[(static_cast<size_t>(z) * kB + y) * kB + x] =
                  f[(static_cast<size_t>(bz + z) * kEdge + by + y) * kEdge + bx + x];
        k.blocks.emplace_back();
        if (!tvz::codec::encode_block(block.data(), kB, q, opt, k.blocks.back()).ok()) std::abort();
        k.compressed += k.blocks.back().size();
      }
}

const Corpus& corpus(bool turbulent) {
  static Corpus c[2];
  Corpus& k = c[turbulent ? 1 : 0];
  if (k.blocks.empty()) code_blocks(make_field(turbulent), kQ, tvz::codec::EncodeOptions{}, k);
  return k;
}

// 24-bit corpus of the same blocks (make_field_wide), coded at kQWide.
const Corpus& corpus_wide(bool turbulent) {
  static Corpus c[2];
  Corpus& k = c[turbulent ? 1 : 0];
  tvz::codec::EncodeOptions opt;
  opt.sample_bits = 24;
  if (k.blocks.empty()) code_blocks(make_field_wide(turbulent), kQWide, opt, k);
  return k;
}

struct Gl {
  std::unique_ptr<tvz::gpu::Context> ctx;
  std::unique_ptr<tvz::gpu::ShaderCache> cache;
  std::unique_ptr<tvz::gpu::GpuBlockDecoder> decoders[2];  // [persistent_upload]
  std::string error;
};

Gl& gl() {
  static Gl g = [] {
    Gl r;
    auto c = tvz::gpu::Context::create_headless();
    if (!c) {
      r.error = c.error().message;
      return r;
    }
    r.ctx = std::move(c).value();
    r.cache = std::make_unique<tvz::gpu::ShaderCache>();
    for (int p = 0; p < 2; ++p) {
      tvz::gpu::BlockDecoderOptions o;
      o.persistent_upload = p == 1;
      auto d = tvz::gpu::GpuBlockDecoder::create(*r.cache, o);
      if (!d) {
        r.error = d.error().message;
        return r;
      }
      r.decoders[p] = std::move(d).value();
    }
    return r;
  }();
  return g;
}

std::vector<tvz::gpu::BlockRequest> requests(const Corpus& c, int level, int sample_bits = 16) {
  std::vector<tvz::gpu::BlockRequest> r;
  uint32_t slot = 0;
  for (const auto& b : c.blocks) {
    r.push_back({b.data(), b.size(), kB, level, slot++});
    r.back().sample_bits = sample_bits;
  }
  return r;
}

void set_counters(benchmark::State& state, const Corpus& c, int level, double decode_ms, double upload_ms = 0) {
  if (upload_ms > 0) state.counters["upload_ms"] = upload_ms / static_cast<double>(state.iterations());
  const double out_bytes = static_cast<double>(c.blocks.size()) * level * level * level * 2;
  state.SetBytesProcessed(static_cast<int64_t>(out_bytes * static_cast<double>(state.iterations())));
  state.SetItemsProcessed(static_cast<int64_t>(c.blocks.size() * state.iterations()));
  state.counters["bits_per_voxel"] = 8.0 * static_cast<double>(c.compressed) / (static_cast<double>(c.blocks.size()) * kB * kB * kB);
  if (decode_ms > 0) {
    state.counters["decode_ms"] = decode_ms / static_cast<double>(state.iterations());
    state.counters["decode_only_MB/s"] = out_bytes * static_cast<double>(state.iterations()) / (decode_ms * 1e3);
  }
}

void BM_GpuDecodeToBuffer(benchmark::State& state) {
  Gl& g = gl();
  if (!g.decoders[0]) return state.SkipWithError(("no GL: " + g.error).c_str());
  tvz::gpu::GpuBlockDecoder* decoder = g.decoders[state.range(2)].get();
  const Corpus& c = corpus(state.range(0) != 0);
  const int level = static_cast<int>(state.range(1));
  const auto req = requests(c, level);
  if (!decoder->decode_to_buffer(req).ok()) return state.SkipWithError("decode failed");  // compiles the variant
  double decode_ms = 0, upload_ms = 0;
  for (auto _ : state) {
    auto r = decoder->decode_to_buffer(req);
    if (!r || r->times.output_samples != req.size() * static_cast<size_t>(level * level * level))
      return state.SkipWithError("GPU decode reported errors");
    decode_ms += r->times.decode_ms;
    upload_ms += r->times.upload_ms;
    benchmark::DoNotOptimize(r->samples.data());
  }
  set_counters(state, c, level, decode_ms, upload_ms);
}

void atlas_bench(benchmark::State& state, int sample_bits) {
  Gl& g = gl();
  if (!g.decoders[0]) return state.SkipWithError(("no GL: " + g.error).c_str());
  tvz::gpu::GpuBlockDecoder* decoder = g.decoders[state.range(2)].get();
  const Corpus& c = sample_bits > 16 ? corpus_wide(state.range(0) != 0) : corpus(state.range(0) != 0);
  const int level = static_cast<int>(state.range(1));
  const auto req = requests(c, level, sample_bits);
  constexpr int kSlots = kEdge / kB;  // 8 × 8 × 8 slots
  GLuint tex = 0;
  glCreateTextures(GL_TEXTURE_3D, 1, &tex);
  glTextureStorage3D(tex, 1, GL_R16, kEdge, kEdge, kEdge);
  tvz::gpu::AtlasTarget t;
  t.texture = tex;
  t.format = tvz::gpu::AtlasFormat::unorm16;
  t.slots[0] = t.slots[1] = t.slots[2] = kSlots;
  if (!decoder->decode_to_atlas(req, t).ok()) return state.SkipWithError("decode failed");
  double decode_ms = 0, upload_ms = 0;
  for (auto _ : state) {
    auto r = decoder->decode_to_atlas(req, t);
    if (!r || r->times.output_samples != req.size() * static_cast<size_t>(level * level * level))
      return state.SkipWithError("GPU decode reported errors");
    decode_ms += r->times.decode_ms;
    upload_ms += r->times.upload_ms;
  }
  glDeleteTextures(1, &tex);
  set_counters(state, c, level, decode_ms, upload_ms);
}

void BM_GpuDecodeToAtlas(benchmark::State& state) { atlas_bench(state, 16); }
void BM_GpuDecodeToAtlasWide(benchmark::State& state) { atlas_bench(state, 24); }

void BM_CpuDecodeWide(benchmark::State& state) {
  const Corpus& c = corpus_wide(state.range(0) != 0);
  const int level = static_cast<int>(state.range(1));
  std::vector<uint32_t> out(static_cast<size_t>(level) * level * level);
  for (auto _ : state) {
    for (const auto& b : c.blocks)
      if (!tvz::codec::decode_block(b.data(), b.size(), kB, level, out.data(), 24).ok())
        return state.SkipWithError("CPU decode failed");
    benchmark::DoNotOptimize(out.data());
  }
  set_counters(state, c, level, 0);
}

void BM_CpuDecode(benchmark::State& state) {
  const Corpus& c = corpus(state.range(0) != 0);
  const int level = static_cast<int>(state.range(1));
  std::vector<uint16_t> out(static_cast<size_t>(level) * level * level);
  for (auto _ : state) {
    for (const auto& b : c.blocks)
      if (!tvz::codec::decode_block(b.data(), b.size(), kB, level, out.data()).ok())
        return state.SkipWithError("CPU decode failed");
    benchmark::DoNotOptimize(out.data());
  }
  set_counters(state, c, level, 0);
}

// Args: {turbulent (0 smooth, 1 turbulent), level[, persistent]}.
void args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"turbulent", "level"});
  for (int t : {0, 1})
    for (int level : {16, 8}) b->Args({t, level});
  b->UseRealTime()->Unit(benchmark::kMillisecond);
}
void gpu_args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"turbulent", "level", "persistent"});
  for (int t : {0, 1})
    for (int level : {16, 8})
      for (int p : {0, 1}) b->Args({t, level, p});
  b->UseRealTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK(BM_GpuDecodeToBuffer)->Apply(gpu_args);
BENCHMARK(BM_GpuDecodeToAtlas)->Apply(gpu_args);
BENCHMARK(BM_CpuDecode)->Apply(args);
BENCHMARK(BM_GpuDecodeToAtlasWide)->Apply(gpu_args);
BENCHMARK(BM_CpuDecodeWide)->Apply(args);

}  // namespace

BENCHMARK_MAIN();
