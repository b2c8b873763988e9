// Version-1 (corner-sampled) volumes render bit for bit as they did before cell-centred
// (bitstream version 2) reconstruction was added to render/raycast.cpp: hashes of sample()
// values and of ray-cast images over mixed levels (unloaded, level-1 and fine blocks), in both
// modes, lit and unlit, adaptive and fixed step, skipping on and off, recorded with the code
// before the change. A change to the v1 path (the edge weights, the neighbourhood, the fast
// sampler's paths) changes a hash.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <random>

#include "render/raycast.hpp"

using namespace tvz;
using namespace tvz::render;

namespace {

uint64_t fnv(uint64_t h, const void* p, size_t n) {
  const auto* b = static_cast<const unsigned char*>(p);
  for (size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  return h;
}

MultiresVolume pin_volume(int fields) {
  const std::array<int64_t, 3> dims{37, 30, 26};  // partial last blocks along every axis
  std::vector<FieldMapping> maps(static_cast<size_t>(fields), FieldMapping{-1.5, 2.5, 16});
  auto v = MultiresVolume::make(dims, {0.1, -0.2, 0.3}, {1.0, 0.9, 1.1}, 8, maps);
  EXPECT_TRUE(v.ok());
  std::vector<std::vector<uint16_t>> full(static_cast<size_t>(fields), std::vector<uint16_t>(static_cast<size_t>(dims[0] * dims[1] * dims[2])));
  for (int f = 0; f < fields; ++f)
    for (int64_t z = 0; z < dims[2]; ++z)
      for (int64_t y = 0; y < dims[1]; ++y)
        for (int64_t x = 0; x < dims[0]; ++x) {
          const double d = std::hypot(static_cast<double>(x) - 15 - 4 * f, static_cast<double>(y) - 13, static_cast<double>(z) - 11);
          const double c = 30000 + 28000 * std::cos(0.35 * d) * std::exp(-0.01 * d * d) + 900.0 * std::sin(0.9 * static_cast<double>(x + 2 * y));
          full[static_cast<size_t>(f)][static_cast<size_t>(x + dims[0] * (y + dims[1] * z))] = static_cast<uint16_t>(std::clamp(std::lround(c), 0L, 65535L));
        }
  std::vector<const uint16_t*> ptr;
  for (auto& f : full) ptr.push_back(f.data());
  static const int kLevels[] = {8, 4, 8, 2, 1, 8, 0, 4, 8, 8, 2, 4, 1, 8, 4, 0, 8, 2, 1, 4, 8};
  for (int64_t b = 0; b < v->block_count(); ++b) EXPECT_TRUE(v->set_block_from_full(b, kLevels[b % 21], ptr).ok());
  return std::move(v).value();
}

uint64_t sample_hash(const MultiresVolume& vol, SampleMode mode) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ux(-0.5, 37.0), uy(-0.5, 27.0), uz(-0.5, 29.0);
  uint64_t h = 1469598103934665603ull;
  for (int i = 0; i < 20000; ++i) {
    const FieldSample s = vol.sample({ux(rng), uy(rng), uz(rng)}, mode);
    h = fnv(h, &s.valid, 1);
    if (s.valid) h = fnv(h, s.value.data(), sizeof(double) * s.value.size());
  }
  return h;
}

uint64_t image_hash(const MultiresVolume& vol, SampleMode mode, bool lit, bool adaptive, bool skip) {
  const auto tf0 = TransferFunction::make({{-1.5, {0, 0, 0, 0}}, {0.2, {0.2f, 0.7f, 0.3f, 0.05f}}, {1.8, {0.9f, 0.6f, 0.1f, 0.6f}}}).value();
  const auto tf1 = TransferFunction::make({{-0.4, {0.1f, 0.2f, 0.9f, 0}}, {0.3, {0.1f, 0.3f, 0.9f, 0.4f}}, {1.0, {0.1f, 0.2f, 0.9f, 0}}}).value();
  Camera cam;
  cam.eye = {-12, 38, 50};
  cam.target = {18, 13, 14};
  cam.fov_y_degrees = 40;
  cam.width = 45;
  cam.height = 33;
  RenderScene scene;
  scene.tf[0] = &tf0;
  if (vol.field_count() == 2) scene.tf[1] = &tf1;
  scene.weight = 0.4;
  scene.lighting.enabled = lit;
  scene.lighting.specular = lit ? 0.3 : 0;
  RenderOptions opt;
  opt.mode = mode;
  opt.adaptive_step = adaptive;
  opt.skip_empty = skip;
  auto img = raycast(vol, cam, scene, opt);
  EXPECT_TRUE(img.ok());
  return fnv(1469598103934665603ull, img->pixels.data(), img->pixels.size() * sizeof(float));
}

}  // namespace

TEST(RaycastV1Pin, CornerSampledVolumesSampleAndRenderBitIdenticallyToBeforeCellCentring) {
  const MultiresVolume one = pin_volume(1), two = pin_volume(2);
  uint64_t h = 1469598103934665603ull;
  for (const MultiresVolume* v : {&one, &two})
    for (SampleMode mode : {SampleMode::interblock, SampleMode::nearest_block}) {
      const uint64_t s = sample_hash(*v, mode);
      h = fnv(h, &s, sizeof s);
      for (bool lit : {false, true})
        for (bool adaptive : {false, true})
          for (bool skip : {false, true}) {
            const uint64_t i = image_hash(*v, mode, lit, adaptive, skip);
            h = fnv(h, &i, sizeof i);
          }
    }
  std::printf("[ v1 pin   ] hash %016llx\n", static_cast<unsigned long long>(h));
  EXPECT_EQ(h, 0xe012c68b2515536aull) << "version-1 sample values or images changed";
}
