// GL context and shader module (gpu/context.hpp, gpu/shader.hpp) on a real OpenGL 4.5 driver
// (Mesa llvmpipe in CI). Skips when no headless context can be created, unless the environment
// has TVZ_REQUIRE_GL=1, which turns that into a failure (CI machines that must run GL tests).
#include <epoxy/egl.h>
#include <epoxy/gl.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "gpu/context.hpp"
#include "gpu/shader.hpp"

namespace tvz::gpu {
namespace {

bool gl_required() {
  const char* env = std::getenv("TVZ_REQUIRE_GL");
  return env && std::string(env) == "1";
}

class GlContext : public ::testing::Test {
 protected:
  void SetUp() override {
    auto r = Context::create_headless(options());
    if (!r) {
      if (gl_required()) FAIL() << "TVZ_REQUIRE_GL=1 but: " << r.error().message;
      GTEST_SKIP() << "no headless OpenGL 4.5 context on this machine: " << r.error().message;
    }
    ctx_ = std::move(r).value();
  }
  void TearDown() override {
    cache_.reset();  // programs go before their context
    ctx_.reset();
  }
  virtual ContextOptions options() const { return {}; }
  ShaderCache& cache() {
    if (!cache_) cache_ = std::make_unique<ShaderCache>();
    return *cache_;
  }

  std::unique_ptr<Context> ctx_;
  std::unique_ptr<ShaderCache> cache_;
};

// Runs `program` over a buffer of n uints (initialised to 0xFFFFFFFF) and returns its contents.
std::vector<uint32_t> run_fill(GLuint program, size_t n) {
  GLuint buf = 0;
  glCreateBuffers(1, &buf);
  std::vector<uint32_t> data(n, 0xFFFFFFFFu);
  glNamedBufferStorage(buf, static_cast<GLsizeiptr>(n * 4), data.data(), 0);
  glUseProgram(program);
  glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 0, buf);
  glDispatchCompute(static_cast<GLuint>((n + 63) / 64), 1, 1);
  glMemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT);
  glGetNamedBufferSubData(buf, 0, static_cast<GLsizeiptr>(n * 4), data.data());
  glDeleteBuffers(1, &buf);
  return data;
}

VariantKey key(const char* text) { return VariantKey::parse(text).value(); }

TEST_F(GlContext, HeadlessContextIsOpenGL45CoreWithComputeLimits) {
  const ContextInfo& info = ctx_->info();
  EXPECT_GE(info.major * 10 + info.minor, 45) << info.version;
  EXPECT_TRUE(info.core_profile) << info.version;
  EXPECT_TRUE(info.platform == "egl-surfaceless" || info.platform == "egl-device") << info.platform;
  EXPECT_FALSE(info.renderer.empty());
  EXPECT_EQ(info.glsl_version.rfind("4.", 0), 0u) << info.glsl_version;
  // GL 4.5 minimums (spec table 23.75 ff.); llvmpipe reports exactly these for the first four.
  const ContextLimits& l = info.limits;
  EXPECT_GE(l.max_compute_work_group_invocations, 1024);
  EXPECT_GE(l.max_compute_shared_memory_bytes, 32768);
  EXPECT_GE(l.max_3d_texture_size, 2048);
  EXPECT_GE(l.max_shader_storage_block_bytes, int64_t{1} << 27);
  EXPECT_GE(l.max_shader_storage_buffer_bindings, 8);
  EXPECT_GE(l.max_image_units, 8);
  for (int a = 0; a < 3; ++a) EXPECT_GE(l.max_compute_work_group_count[a], 65535) << "axis " << a;
  EXPECT_GE(l.max_compute_work_group_size[0], 1024);
  EXPECT_GE(l.max_compute_work_group_size[2], 64);
}

TEST(GlPlatforms, EachHeadlessPlatformGivesA45CoreContextOrATypedError) {
  int worked = 0;
  for (auto [platform, name] : {std::pair{HeadlessPlatform::surfaceless, "egl-surfaceless"},
                                std::pair{HeadlessPlatform::device, "egl-device"}}) {
    ContextOptions o;
    o.platform = platform;
    auto r = Context::create_headless(o);
    if (!r) {
      EXPECT_EQ(r.code(), ErrorCode::unsupported) << r.error().message;
      EXPECT_NE(r.error().message.find(platform == HeadlessPlatform::device ? "device" : "surfaceless"),
                std::string::npos)
          << r.error().message;
      continue;
    }
    ++worked;
    EXPECT_EQ(r.value()->info().platform, name);
    EXPECT_GE(r.value()->info().major * 10 + r.value()->info().minor, 45);
    EXPECT_TRUE(r.value()->info().core_profile);
  }
  if (worked == 0 && !gl_required()) GTEST_SKIP() << "no headless platform works on this machine";
  EXPECT_GE(worked, 1);
}

TEST(GlPlatforms, TwoContextsCanLiveAtOnceAndEachBeMadeCurrent) {
  auto a = Context::create_headless();
  if (!a) GTEST_SKIP() << a.error().message;
  auto b = Context::create_headless();
  ASSERT_TRUE(b.ok()) << b.error().message;
  // Destroying b must not end a (they share the EGL display).
  b.value().reset();
  ASSERT_TRUE(a.value()->make_current().ok());
  ShaderCache cache;
  auto p = cache.program("test_fill.comp");
  ASSERT_TRUE(p.ok()) << p.error().message;
  EXPECT_EQ(run_fill(*p, 3), (std::vector<uint32_t>{0, 1, 2}));
}

TEST_F(GlContext, ComputeShaderWritesExactValuesIntoSsbo) {
  auto p = cache().program("test_fill.comp");
  ASSERT_TRUE(p.ok()) << p.error().message;
  // 1000 is not a multiple of the work-group size: the shader must stop at values.length().
  const std::vector<uint32_t> v = run_fill(*p, 1000);
  for (uint32_t i = 0; i < 1000; ++i) ASSERT_EQ(v[i], i) << "element " << i;
}

TEST_F(GlContext, VariantDefinesProduceDifferentPrograms) {
  auto plain = cache().program("test_fill.comp");
  auto scaled = cache().program("test_fill.comp", key("SCALE=3"));
  auto biased = cache().program("test_fill.comp", key("SCALE=3 BIAS"));
  ASSERT_TRUE(plain.ok() && scaled.ok() && biased.ok());
  EXPECT_NE(*plain, *scaled);
  EXPECT_NE(*scaled, *biased);
  const std::vector<uint32_t> s = run_fill(*scaled, 130);
  const std::vector<uint32_t> b = run_fill(*biased, 130);
  for (uint32_t i = 0; i < 130; ++i) {
    ASSERT_EQ(s[i], 3 * i) << "element " << i;
    ASSERT_EQ(b[i], 3 * i + 1000) << "element " << i;
  }
  EXPECT_EQ(cache().size(), 3u);
}

TEST_F(GlContext, CacheReturnsTheSameProgramForTheSameKeyWithoutRecompiling) {
  auto first = cache().program("test_fill.comp", key("BIAS SCALE=3"));
  ASSERT_TRUE(first.ok()) << first.error().message;
  const size_t compiles = cache().compile_count();
  VariantKey other_order;
  ASSERT_TRUE(other_order.define("SCALE", 3).ok());
  ASSERT_TRUE(other_order.define("BIAS").ok());
  auto second = cache().program("test_fill.comp", other_order);
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(*first, *second);
  EXPECT_EQ(cache().compile_count(), compiles);
  auto different = cache().program("test_fill.comp", key("BIAS SCALE=4"));
  ASSERT_TRUE(different.ok());
  EXPECT_NE(*different, *first);
  EXPECT_EQ(cache().compile_count(), compiles + 1);
}

// A shader that compiles except under the variant BREAK, whose error sits on line 9 of the
// file, after an #include that pastes a whole file before it.
constexpr const char* kBrokenShader =
    "// line 1\n"
    "#include \"common_layout.glsl\"\n"
    "layout(local_size_x = 1) in;\n"
    "layout(std430, binding = 0) buffer Out { uint values[]; };\n"
    "void main() {\n"
    "  uint v = uint(N);\n"
    "  values[0] = v;\n"
    "#ifdef BREAK\n"
    "  values[1] = undefined_variable_here;\n"
    "#endif\n"
    "}\n";

TEST_F(GlContext, CompileErrorNamesShaderVariantAndOriginalLine) {
  ShaderSources sources = ShaderSources::embedded();
  sources.add("broken.comp", kBrokenShader);
  ShaderCache cache(sources);
  auto good = cache.program("broken.comp", key("N=2"));
  ASSERT_TRUE(good.ok()) << good.error().message;
  auto bad = cache.program("broken.comp", key("N=2 BREAK"));
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.code(), ErrorCode::syntax);
  const std::string& m = bad.error().message;
  EXPECT_NE(m.find("'broken.comp'"), std::string::npos) << m;
  EXPECT_NE(m.find("{BREAK, N=2}"), std::string::npos) << m;
  EXPECT_NE(m.find("broken.comp:9"), std::string::npos) << m;
  EXPECT_NE(m.find("undefined_variable_here"), std::string::npos) << m;
  EXPECT_EQ(m.find("broken.comp:8:"), std::string::npos) << m;
  // Failures are not cached: asking again compiles again and fails the same way.
  const size_t compiles = cache.compile_count();
  EXPECT_FALSE(cache.program("broken.comp", key("N=2 BREAK")).ok());
  EXPECT_EQ(cache.compile_count(), compiles + 1);
  EXPECT_EQ(cache.size(), 1u);
}

TEST_F(GlContext, CompileErrorInIncludedFileNamesThatFileAndLine) {
  ShaderSources sources;
  sources.add("common_bad.glsl", "// ok\nfloat helper() {\n  return 1.0 +;\n}\n");
  sources.add("uses_bad.comp",
              "layout(local_size_x = 1) in;\n#include \"common_bad.glsl\"\nvoid main() { helper(); }\n");
  ShaderCache cache(sources);
  auto r = cache.program("uses_bad.comp");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.code(), ErrorCode::syntax);
  EXPECT_NE(r.error().message.find("common_bad.glsl:3"), std::string::npos) << r.error().message;
  EXPECT_NE(r.error().message.find("{}"), std::string::npos) << r.error().message;
}

TEST_F(GlContext, UnknownShaderIsBadArgument) {
  auto r = cache().program("no_such_shader.comp");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.code(), ErrorCode::bad_argument);
  EXPECT_NE(r.error().message.find("no_such_shader.comp"), std::string::npos);
}

TEST_F(GlContext, AdoptCurrentWrapsTheCurrentContextAndLeavesItAlive) {
  const EGLContext before = eglGetCurrentContext();
  ASSERT_NE(before, EGL_NO_CONTEXT);
  {
    auto adopted = Context::adopt_current();
    ASSERT_TRUE(adopted.ok()) << adopted.error().message;
    EXPECT_EQ(adopted.value()->info().platform, "adopted");
    EXPECT_EQ(adopted.value()->info().renderer, ctx_->info().renderer);
    EXPECT_EQ(adopted.value()->info().limits.max_3d_texture_size, ctx_->info().limits.max_3d_texture_size);
    EXPECT_TRUE(adopted.value()->make_current().ok());
  }
  EXPECT_EQ(eglGetCurrentContext(), before);
  auto p = cache().program("test_fill.comp");
  ASSERT_TRUE(p.ok()) << p.error().message;
  EXPECT_EQ(run_fill(*p, 2), (std::vector<uint32_t>{0, 1}));
}

TEST_F(GlContext, AdoptCurrentOnThreadWithoutContextIsUnsupported) {
  ErrorCode code = ErrorCode::ok;
  std::string message;
  std::thread t([&] {
    auto r = Context::adopt_current();
    code = r.code();
    if (!r.ok()) message = r.error().message;
  });
  t.join();
  EXPECT_EQ(code, ErrorCode::unsupported);
  EXPECT_NE(message.find("no EGL or GLX context is current"), std::string::npos) << message;
}

TEST(GlLifetime, ShaderCacheOutlivingItsContextIsDestroyedWithoutGlCalls) {
  auto ctx = Context::create_headless();
  if (!ctx) GTEST_SKIP() << ctx.error().message;
  auto cache = std::make_unique<ShaderCache>();
  ASSERT_TRUE(cache->program("test_fill.comp").ok());
  ctx.value().reset();
  EXPECT_FALSE(context_is_current());
  cache.reset();  // a GL call here, with no current context, would make libepoxy abort
  SUCCEED();
}

class GlDebugContext : public GlContext {
  ContextOptions options() const override {
    ContextOptions o;
    o.debug = DebugOutput::on;
    return o;
  }
};

TEST_F(GlDebugContext, DebugOutputCollectsInsertedMessagesAndGlErrors) {
  ASSERT_TRUE(ctx_->debug_output());
  EXPECT_TRUE(ctx_->info().debug_context);
  ctx_->take_debug_messages();
  glDebugMessageInsert(GL_DEBUG_SOURCE_APPLICATION, GL_DEBUG_TYPE_MARKER, 4242, GL_DEBUG_SEVERITY_NOTIFICATION, -1,
                       "tvz marker");
  glBindBuffer(0x1234, 0);  // not a buffer target: GL_INVALID_ENUM
  EXPECT_EQ(glGetError(), static_cast<GLenum>(GL_INVALID_ENUM));
  const std::vector<DebugMessage> messages = ctx_->take_debug_messages();
  bool marker = false, error = false;
  for (const DebugMessage& m : messages) {
    marker |= m.id == 4242 && m.text == "tvz marker" && m.source == GL_DEBUG_SOURCE_APPLICATION;
    error |= m.type == GL_DEBUG_TYPE_ERROR;
  }
  EXPECT_TRUE(marker);
  EXPECT_TRUE(error);
  EXPECT_TRUE(ctx_->take_debug_messages().empty());
}

class GlQuietContext : public GlContext {
  ContextOptions options() const override {
    ContextOptions o;
    o.debug = DebugOutput::off;
    return o;
  }
};

TEST_F(GlQuietContext, DebugOutputOffCollectsNothing) {
  EXPECT_FALSE(ctx_->debug_output());
  glBindBuffer(0x1234, 0);
  EXPECT_EQ(glGetError(), static_cast<GLenum>(GL_INVALID_ENUM));
  EXPECT_TRUE(ctx_->take_debug_messages().empty());
}

constexpr int kChildPassed = 42;

// Child half of the test below: only does something when started by it.
TEST(GlNoEgl, ChildProcessWithoutEglVendor) {
  if (!std::getenv("TVZ_GL_TEST_NO_EGL_CHILD")) GTEST_SKIP() << "runs only as the child of WithoutEglVendor...";
  auto r = Context::create_headless();
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.code(), ErrorCode::unsupported);
  EXPECT_NE(r.error().message.find("EGL"), std::string::npos) << r.error().message;
  // A distinct exit status proves to the parent that this test ran and passed (a wrong filter
  // would run nothing and exit 0).
  if (!HasFailure()) std::_Exit(kChildPassed);
}

TEST(GlNoEgl, WithoutEglVendorCreateHeadlessFailsWithTypedErrorInsteadOfAborting) {
  char self[4096] = {};
  const ssize_t n = readlink("/proc/self/exe", self, sizeof(self) - 1);
  ASSERT_GT(n, 0);
  // libglvnd reads its vendor list from this variable; a missing file means no vendor at all.
  const std::string cmd = std::string("__EGL_VENDOR_LIBRARY_FILENAMES=/nonexistent/tvz_no_vendor.json ") +
                          "TVZ_GL_TEST_NO_EGL_CHILD=1 '" + self +
                          "' --gtest_filter=GlNoEgl.ChildProcessWithoutEglVendor > /dev/null 2>&1";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status)) << "child crashed or aborted: " << cmd;
  EXPECT_EQ(WEXITSTATUS(status), kChildPassed) << "child failed: " << cmd;
}

}  // namespace
}  // namespace tvz::gpu
