// The layouts shared by C++ and GLSL (gpu/layout.hpp, gpu/shaders/common_layout.glsl) agree on
// the GPU: every member sits at the offset the C++ struct says, padding is where both think it
// is, and sizeof equals the std430 array stride. Both directions are checked, GPU writes read by
// C++ and C++ writes read by the GPU, with the member lists expanded from the same X-macros as
// the structs, so a member added to a struct is checked without touching this test.
// Skips without a headless OpenGL 4.5 context unless TVZ_REQUIRE_GL=1.
#include <epoxy/gl.h>
#include <gtest/gtest.h>

#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "gpu/context.hpp"
#include "gpu/layout.hpp"
#include "gpu/shader.hpp"
#include "tests/support/support.hpp"

namespace tvz::gpu {
namespace {

// The pattern of test_layout.comp: component k of the members in order holds seed + k as uint,
// -(seed + k) as int, seed + k + 0.5 as float. One overload per member type the layouts allow,
// used or not yet.
[[maybe_unused]] void pattern(glsl::type_uint& v, uint32_t& s) { v = s++; }
[[maybe_unused]] void pattern(glsl::type_int& v, uint32_t& s) { v = -static_cast<int32_t>(s++); }
[[maybe_unused]] void pattern(glsl::type_float& v, uint32_t& s) { v = static_cast<float>(s++) + 0.5f; }
template <class V>
void pattern2(V& v, uint32_t& s) {
  pattern(v.x, s);
  pattern(v.y, s);
}
template <class V>
void pattern4(V& v, uint32_t& s) {
  pattern(v.x, s);
  pattern(v.y, s);
  pattern(v.z, s);
  pattern(v.w, s);
}
[[maybe_unused]] void pattern(glsl::vec2& v, uint32_t& s) { pattern2(v, s); }
[[maybe_unused]] void pattern(glsl::uvec2& v, uint32_t& s) { pattern2(v, s); }
[[maybe_unused]] void pattern(glsl::ivec2& v, uint32_t& s) { pattern2(v, s); }
[[maybe_unused]] void pattern(glsl::vec4& v, uint32_t& s) { pattern4(v, s); }
[[maybe_unused]] void pattern(glsl::uvec4& v, uint32_t& s) { pattern4(v, s); }
[[maybe_unused]] void pattern(glsl::ivec4& v, uint32_t& s) { pattern4(v, s); }

uint32_t params_seed(uint32_t i) { return 1000u * (i + 1u); }
uint32_t block_seed(uint32_t i) { return 500000u + 1000u * (i + 1u); }

// Fills element i of each array with the pattern, through the C++ members.
void fill(DecodeParams& p, uint32_t i) {
  uint32_t seed = params_seed(i);
#define TVZ_TEST_FILL(type, name) pattern(p.name, seed);
  TVZ_DECODE_PARAMS_MEMBERS(TVZ_TEST_FILL)
#undef TVZ_TEST_FILL
}
void fill(BlockDescriptor& b, uint32_t i) {
  uint32_t seed = block_seed(i);
#define TVZ_TEST_FILL(type, name) pattern(b.name, seed);
  TVZ_BLOCK_DESCRIPTOR_MEMBERS(TVZ_TEST_FILL)
#undef TVZ_TEST_FILL
}

// Bytes of a struct that belong to some member (the rest is padding).
template <class S>
std::vector<bool> member_bytes();
template <>
std::vector<bool> member_bytes<DecodeParams>() {
  std::vector<bool> used(sizeof(DecodeParams), false);
#define TVZ_TEST_MARK(type, name) \
  for (size_t k = 0; k < sizeof(glsl::type_##type); ++k) used[offsetof(DecodeParams, name) + k] = true;
  TVZ_DECODE_PARAMS_MEMBERS(TVZ_TEST_MARK)
#undef TVZ_TEST_MARK
  return used;
}
template <>
std::vector<bool> member_bytes<BlockDescriptor>() {
  std::vector<bool> used(sizeof(BlockDescriptor), false);
#define TVZ_TEST_MARK(type, name) \
  for (size_t k = 0; k < sizeof(glsl::type_##type); ++k) used[offsetof(BlockDescriptor, name) + k] = true;
  TVZ_BLOCK_DESCRIPTOR_MEMBERS(TVZ_TEST_MARK)
#undef TVZ_TEST_MARK
  return used;
}

constexpr uint8_t kSentinel = 0xA5;
constexpr uint32_t kParamsCount = 3;
constexpr uint32_t kBlockCount = 5;

class GlLayout : public ::testing::Test {
 protected:
  void SetUp() override {
    auto r = Context::create_headless();
    TVZ_SKIP_OR_FAIL_WITHOUT_GL(r);
    ctx_ = std::move(r).value();
    cache_ = std::make_unique<ShaderCache>();
  }
  void TearDown() override {
    for (GLuint b : buffers_) glDeleteBuffers(1, &b);
    cache_.reset();
    ctx_.reset();
  }

  GLuint buffer(const void* data, size_t bytes, GLuint binding) {
    GLuint b = 0;
    glCreateBuffers(1, &b);
    glNamedBufferStorage(b, static_cast<GLsizeiptr>(bytes), data, GL_DYNAMIC_STORAGE_BIT);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, binding, b);
    buffers_.push_back(b);
    return b;
  }
  static std::vector<uint8_t> read(GLuint b, size_t bytes) {
    std::vector<uint8_t> out(bytes);
    glGetNamedBufferSubData(b, 0, static_cast<GLsizeiptr>(bytes), out.data());
    return out;
  }
  Status dispatch(const char* variant) {
    auto p = cache_->program("test_layout.comp", VariantKey::parse(variant).value());
    if (!p) return p.error();
    glUseProgram(*p);
    glDispatchCompute(std::max(kParamsCount, kBlockCount), 1, 1);
    glMemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT);
    return {};
  }

  std::unique_ptr<Context> ctx_;
  std::unique_ptr<ShaderCache> cache_;
  std::vector<GLuint> buffers_;
};

template <class S>
void expect_matches_pattern(const std::vector<uint8_t>& bytes, uint32_t count, const char* what) {
  ASSERT_EQ(bytes.size(), count * sizeof(S));
  const std::vector<bool> used = member_bytes<S>();
  for (uint32_t i = 0; i < count; ++i) {
    S got;
    std::memcpy(&got, bytes.data() + i * sizeof(S), sizeof(S));
    S want;
    std::memset(&want, 0, sizeof(S));
    fill(want, i);
    // Member by member, so that a failure names the member that moved.
#define TVZ_TEST_CMP(type, name)                                                               \
  EXPECT_EQ(std::memcmp(&got.name, &want.name, sizeof(glsl::type_##type)), 0)                 \
      << what << "[" << i << "]." #name " is not at C++ offset " << offsetof(S, name) << " in the GLSL layout";
    if constexpr (std::is_same_v<S, DecodeParams>) {
      TVZ_DECODE_PARAMS_MEMBERS(TVZ_TEST_CMP)
    } else {
      TVZ_BLOCK_DESCRIPTOR_MEMBERS(TVZ_TEST_CMP)
    }
#undef TVZ_TEST_CMP
    for (size_t k = 0; k < sizeof(S); ++k) {
      if (used[k]) continue;
      EXPECT_EQ(bytes[i * sizeof(S) + k], kSentinel) << what << "[" << i << "] padding byte " << k << " was written by GLSL";
    }
  }
}

TEST_F(GlLayout, GpuWritesLandWhereTheCppStructsSayAndPaddingStaysUntouched) {
  const std::vector<uint8_t> params_init(kParamsCount * sizeof(DecodeParams), kSentinel);
  const std::vector<uint8_t> blocks_init(kBlockCount * sizeof(BlockDescriptor), kSentinel);
  const std::vector<uint32_t> report_init(2 + 2 * kBlockCount, 0xFFFFFFFFu);
  const GLuint params = buffer(params_init.data(), params_init.size(), 0);
  const GLuint blocks = buffer(blocks_init.data(), blocks_init.size(), 1);
  const GLuint report = buffer(report_init.data(), report_init.size() * 4, 2);
  const Status s = dispatch("");
  ASSERT_TRUE(s.ok()) << s.message();
  // GLSL sizes an unsized array by buffer size / its stride: equal counts mean stride == sizeof.
  const std::vector<uint8_t> r = read(report, 8);
  uint32_t lengths[2];
  std::memcpy(lengths, r.data(), 8);
  EXPECT_EQ(lengths[0], kParamsCount) << "DecodeParams: GLSL array stride differs from sizeof " << sizeof(DecodeParams);
  EXPECT_EQ(lengths[1], kBlockCount) << "BlockDescriptor: GLSL stride differs from sizeof " << sizeof(BlockDescriptor);
  expect_matches_pattern<DecodeParams>(read(params, params_init.size()), kParamsCount, "DecodeParams");
  expect_matches_pattern<BlockDescriptor>(read(blocks, blocks_init.size()), kBlockCount, "BlockDescriptor");
}

TEST_F(GlLayout, CppWritesAreFoundWhereGlslLooks) {
  std::vector<DecodeParams> p(kParamsCount);
  std::vector<BlockDescriptor> b(kBlockCount);
  for (uint32_t i = 0; i < kParamsCount; ++i) fill(p[i], i);
  for (uint32_t i = 0; i < kBlockCount; ++i) fill(b[i], i);
  const std::vector<uint32_t> report_init(2 + 2 * kBlockCount, 0xFFFFFFFFu);
  buffer(p.data(), p.size() * sizeof(DecodeParams), 0);
  buffer(b.data(), b.size() * sizeof(BlockDescriptor), 1);
  const GLuint report = buffer(report_init.data(), report_init.size() * 4, 2);
  const Status s = dispatch("READ_CHECK");
  ASSERT_TRUE(s.ok()) << s.message();
  std::vector<uint32_t> r(report_init.size());
  const std::vector<uint8_t> bytes = read(report, r.size() * 4);
  std::memcpy(r.data(), bytes.data(), bytes.size());
  EXPECT_EQ(r[0], kParamsCount);
  EXPECT_EQ(r[1], kBlockCount);
  // Bit m set: member m (in declaration order) did not hold the pattern where GLSL reads it.
  for (uint32_t i = 0; i < kParamsCount; ++i) EXPECT_EQ(r[2 + 2 * i], 0u) << "DecodeParams[" << i << "] member mask";
  for (uint32_t i = 0; i < kBlockCount; ++i) EXPECT_EQ(r[3 + 2 * i], 0u) << "BlockDescriptor[" << i << "] member mask";
}

}  // namespace
}  // namespace tvz::gpu
