// lsan_probe: the child process of tests/sanitizer/lsan_test.sh. Modes:
//   clean                  the GL work a `tvz render --backend gpu` does (headless context, shader
//                          compilation for the decoder and the ray caster, compressed uploads,
//                          GLSL decoding into an atlas texture), then the context is torn down
//   leak                   the same, then one allocation of kLeakBytes leaked from tvz code
//   driver-leak MODULE     MODULE (tests/sanitizer/probe_dri.c, named like a DRI driver) keeps an
//                          allocation, the GL work runs (the Context pins driver modules), and
//                          MODULE is dlclose'd before exit, as eglTerminate unloads Mesa's driver
//   driver-leak-unpinned MODULE   the same without a Context: nothing pins MODULE
// Under LeakSanitizer the test expects clean and driver-leak to exit 0 (driver allocations are
// suppressed, gpu/driver_sanitizer.hpp), leak to fail with a report of exactly its allocation,
// and driver-leak-unpinned to fail with a frame of an unknown module: the failure that the
// pinning exists for. Exit codes: 0 done, 1 usage, 3 GL or dlopen failure, 77 this build has no
// LeakSanitizer (the test skips).
#include <dlfcn.h>

#include <cstdio>
#include <cstring>
#include <string_view>
#include <vector>

#include "codec/encoder.hpp"
#include "gpu/block_decoder.hpp"
#include "gpu/context.hpp"
#include "gpu/driver_sanitizer.hpp"
#include "gpu/shader.hpp"

namespace {

constexpr size_t kLeakBytes = 4242;  // a size the test looks for in the report

// noinline, so the report's stack names this function.
[[gnu::noinline]] void tvz_probe_deliberate_leak() {
  char* volatile p = new char[kLeakBytes];
  std::memset(p, 7, kLeakBytes);
  p = nullptr;  // the only pointer is gone: a direct leak
}

int gl_work() {
  using namespace tvz;
  auto ctx = gpu::Context::create_headless();
  if (!ctx) {
    std::fprintf(stderr, "lsan_probe: %s\n", ctx.error().message.c_str());
    return 3;
  }
  gpu::ShaderCache cache;
  for (const char* key : {"", "INTERBLOCK", "INTERBLOCK LIGHTING TWO_FIELDS"}) {
    auto k = gpu::VariantKey::parse(key);
    auto prog = k ? cache.program("raycast.comp", *k) : Result<GLuint>(k.error());
    if (!prog) {
      std::fprintf(stderr, "lsan_probe: raycast.comp [%s]: %s\n", key, prog.error().message.c_str());
      return 3;
    }
  }
  constexpr int B = 16, kBlocks = 8;
  std::vector<std::vector<uint8_t>> streams(kBlocks);
  std::vector<uint16_t> samples(B * B * B);
  for (int b = 0; b < kBlocks; ++b) {
    for (size_t i = 0; i < samples.size(); ++i) samples[i] = static_cast<uint16_t>((i * 2654435761u + b * 97u) >> 7);
    if (!codec::encode_block(samples.data(), B, static_cast<uint32_t>(b), streams[b]).ok()) return 3;
  }
  auto decoder = gpu::GpuBlockDecoder::create(cache);
  if (!decoder) {
    std::fprintf(stderr, "lsan_probe: %s\n", decoder.error().message.c_str());
    return 3;
  }
  std::vector<gpu::BlockRequest> requests;
  for (int b = 0; b < kBlocks; ++b)
    requests.push_back({streams[b].data(), streams[b].size(), B, B, static_cast<uint32_t>(b)});
  GLuint tex = 0;
  glGenTextures(1, &tex);
  glBindTexture(GL_TEXTURE_3D, tex);
  glTexStorage3D(GL_TEXTURE_3D, 1, GL_R16, B * kBlocks, B, B);
  gpu::AtlasTarget atlas{tex, gpu::AtlasFormat::unorm16, {kBlocks, 1, 1}};
  auto decoded = (*decoder)->decode_to_atlas(requests, atlas);
  auto back = (*decoder)->decode_to_buffer(requests);
  glDeleteTextures(1, &tex);
  if (!decoded || !back) return 3;
  for (ErrorCode e : back->status)
    if (e != ErrorCode::ok) return 3;
  return 0;
}

int driver_leak(const char* module, bool with_context) {
  void* h = dlopen(module, RTLD_NOW | RTLD_LOCAL);
  if (!h) {
    std::fprintf(stderr, "lsan_probe: %s\n", dlerror());
    return 3;
  }
  using Fn = void (*)();
  auto keep_memory = reinterpret_cast<Fn>(dlsym(h, "tvz_probe_driver_keeps_memory"));
  if (!keep_memory) return 3;
  keep_memory();
  const int rc = with_context ? gl_work() : 0;
  dlclose(h);
  return rc;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string_view mode = argc >= 2 ? argv[1] : "";
  const bool driver_mode = mode == "driver-leak" || mode == "driver-leak-unpinned";
  if (!((mode == "clean" || mode == "leak") && argc == 2) && !(driver_mode && argc == 3)) {
    std::fprintf(stderr, "usage: lsan_probe clean|leak|driver-leak MODULE|driver-leak-unpinned MODULE\n");
    return 1;
  }
  if (!tvz::gpu::detail::leak_sanitizer_active()) {
    std::fprintf(stderr, "lsan_probe: this build has no LeakSanitizer\n");
    return 77;
  }
  if (driver_mode) return driver_leak(argv[2], mode == "driver-leak");
  if (const int rc = gl_work(); rc != 0) return rc;
  if (mode == "leak") tvz_probe_deliberate_leak();
  return 0;
}
