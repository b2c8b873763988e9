#include "viewer/presenter.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "gpu/context.hpp"

namespace tvz::viewer {

namespace {

constexpr const char* kVertexShader = R"(#version 450 core
// One triangle covering the viewport: (-1,-1), (3,-1), (-1,3).
void main() {
  vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
  gl_Position = vec4(p, 0.0, 1.0);
}
)";

// The compositing and encoding of cli::write_frame (PNG): c = rgb + (1 - clamp(a)) * background,
// then the exact piecewise sRGB curve of formats::srgb_encode; the unorm8 conversion of the
// framebuffer rounds to nearest like write_png's lround(v * 255).
constexpr const char* kFragmentShader = R"(#version 450 core
layout(binding = 0) uniform sampler2D frame;
layout(binding = 1) uniform sampler2D overlay;  // premultiplied, composited over the frame
uniform bool has_overlay;
uniform vec3 background;  // linear RGB
uniform vec4 viewport;    // x, y, width, height in framebuffer pixels
out vec4 color;
float encode(float x) {
  if (!(x > 0.0)) return 0.0;
  if (x >= 1.0) return 1.0;
  return x <= 0.0031308 ? 12.92 * x : 1.055 * pow(x, 1.0 / 2.4) - 0.055;
}
void main() {
  vec2 uv = (gl_FragCoord.xy - viewport.xy) / viewport.zw;
  uv.y = 1.0 - uv.y;  // the image's row 0 is its top row
  vec4 p = texture(frame, uv);
  vec3 c = p.rgb + (1.0 - clamp(p.a, 0.0, 1.0)) * background;
  if (has_overlay) {
    vec4 o = texture(overlay, uv);
    c = o.rgb + (1.0 - clamp(o.a, 0.0, 1.0)) * c;
  }
  color = vec4(encode(c.r), encode(c.g), encode(c.b), 1.0);
}
)";

Result<GLuint> compile(GLenum type, const char* source) {
  const GLuint s = glCreateShader(type);
  glShaderSource(s, 1, &source, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    GLint len = 0;
    glGetShaderiv(s, GL_INFO_LOG_LENGTH, &len);
    std::string log(static_cast<size_t>(std::clamp(len, 1, 1 << 16)), '\0');
    glGetShaderInfoLog(s, static_cast<GLsizei>(log.size()), nullptr, log.data());
    glDeleteShader(s);
    return Error{ErrorCode::syntax, std::string("viewer presenter shader does not compile: ") + log.c_str()};
  }
  return s;
}

float srgb_encode_float(float x) { return formats::srgb_encode(x); }

}  // namespace

std::array<int, 4> letterbox(int iw, int ih, int fw, int fh) {
  if (iw <= 0 || ih <= 0 || fw <= 0 || fh <= 0) return {0, 0, 0, 0};
  if (iw == fw && ih == fh) return {0, 0, fw, fh};
  const double scale = std::min(static_cast<double>(fw) / iw, static_cast<double>(fh) / ih);
  const int w = std::clamp(static_cast<int>(std::lround(iw * scale)), 1, fw);
  const int h = std::clamp(static_cast<int>(std::lround(ih * scale)), 1, fh);
  return {(fw - w) / 2, (fh - h) / 2, w, h};
}

std::array<int, 2> fit_render_size(int width, int height, int max_w, int max_h) {
  width = std::max(width, 1);
  height = std::max(height, 1);
  max_w = std::max(max_w, 1);
  max_h = std::max(max_h, 1);
  if (width <= max_w && height <= max_h) return {width, height};
  const double scale = std::min(static_cast<double>(max_w) / width, static_cast<double>(max_h) / height);
  return {std::clamp(static_cast<int>(std::floor(width * scale)), 1, max_w), std::clamp(static_cast<int>(std::floor(height * scale)), 1, max_h)};
}

formats::ImageRGBA image_from_rgb8_bottom_up(const std::vector<uint8_t>& rgb, int width, int height) {
  formats::ImageRGBA img;
  if (width <= 0 || height <= 0 || rgb.size() != static_cast<size_t>(width) * static_cast<size_t>(height) * 3) return img;
  img.width = width;
  img.height = height;
  img.pixels.resize(static_cast<size_t>(width) * static_cast<size_t>(height) * 4);
  float decode[256];
  for (int v = 0; v < 256; ++v) decode[v] = formats::srgb_decode(static_cast<float>(v) / 255.0f);
  for (int y = 0; y < height; ++y) {
    const uint8_t* src = rgb.data() + static_cast<size_t>(height - 1 - y) * static_cast<size_t>(width) * 3;
    float* dst = img.pixels.data() + static_cast<size_t>(y) * static_cast<size_t>(width) * 4;
    for (int x = 0; x < width; ++x) {
      for (int c = 0; c < 3; ++c) dst[4 * x + c] = decode[src[3 * x + c]];
      dst[4 * x + 3] = 1.0f;
    }
  }
  return img;
}

Result<std::unique_ptr<Presenter>> Presenter::create() {
  if (!gpu::context_is_current()) return Error{ErrorCode::unsupported, "viewer presenter: no OpenGL context is current"};
  auto vs = compile(GL_VERTEX_SHADER, kVertexShader);
  if (!vs) return vs.error();
  auto fs = compile(GL_FRAGMENT_SHADER, kFragmentShader);
  if (!fs) {
    glDeleteShader(*vs);
    return fs.error();
  }
  auto p = std::unique_ptr<Presenter>(new Presenter());
  p->program_ = glCreateProgram();
  glAttachShader(p->program_, *vs);
  glAttachShader(p->program_, *fs);
  glLinkProgram(p->program_);
  glDeleteShader(*vs);
  glDeleteShader(*fs);
  GLint ok = 0;
  glGetProgramiv(p->program_, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[4096] = {0};
    glGetProgramInfoLog(p->program_, sizeof log - 1, nullptr, log);
    return Error{ErrorCode::syntax, std::string("viewer presenter program does not link: ") + log};
  }
  p->background_loc_ = glGetUniformLocation(p->program_, "background");
  p->viewport_loc_ = glGetUniformLocation(p->program_, "viewport");
  p->overlay_loc_ = glGetUniformLocation(p->program_, "has_overlay");
  glCreateVertexArrays(1, &p->vao_);
  // One sampler for the frame and the overlay: a renderer's texture keeps its own state.
  glCreateSamplers(1, &p->sampler_);
  glSamplerParameteri(p->sampler_, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
  glSamplerParameteri(p->sampler_, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  glSamplerParameteri(p->sampler_, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glSamplerParameteri(p->sampler_, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
  return p;
}

Presenter::~Presenter() {
  if (!gpu::context_is_current()) return;  // the context went first: its objects went with it
  if (texture_) glDeleteTextures(1, &texture_);
  if (overlay_) glDeleteTextures(1, &overlay_);
  if (sampler_) glDeleteSamplers(1, &sampler_);
  if (vao_) glDeleteVertexArrays(1, &vao_);
  if (program_) glDeleteProgram(program_);
}

Status Presenter::present(const formats::ImageRGBA& image, int fw, int fh, const std::array<float, 3>& bg) {
  GLint max_tex = 0;
  glGetIntegerv(GL_MAX_TEXTURE_SIZE, &max_tex);
  if (image.width < 1 || image.height < 1 || image.width > max_tex || image.height > max_tex ||
      image.pixels.size() != static_cast<size_t>(image.width) * static_cast<size_t>(image.height) * 4)
    return Error{ErrorCode::bad_argument, "viewer presenter: image of " + std::to_string(image.width) + "x" + std::to_string(image.height) +
                                              " pixels with " + std::to_string(image.pixels.size()) + " floats cannot be shown"};
  if (fw < 1 || fh < 1) return Error{ErrorCode::bad_argument, "viewer presenter: empty framebuffer"};
  if (image.width != texture_w_ || image.height != texture_h_) {
    if (texture_) glDeleteTextures(1, &texture_);
    glCreateTextures(GL_TEXTURE_2D, 1, &texture_);
    glTextureStorage2D(texture_, 1, GL_RGBA32F, image.width, image.height);
    glTextureParameteri(texture_, GL_TEXTURE_MIN_FILTER, GL_LINEAR);
    glTextureParameteri(texture_, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    glTextureParameteri(texture_, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    glTextureParameteri(texture_, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    texture_w_ = image.width;
    texture_h_ = image.height;
  }
  // The volume renderer shares this context: leave no unpack buffer or row length of its in the
  // way of a client-memory upload.
  glBindBuffer(GL_PIXEL_UNPACK_BUFFER, 0);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, 0);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 4);
  glTextureSubImage2D(texture_, 0, 0, 0, image.width, image.height, GL_RGBA, GL_FLOAT, image.pixels.data());
  bytes_uploaded_ += image.pixels.size() * sizeof(float);
  shown_ = texture_;
  shown_w_ = image.width;
  shown_h_ = image.height;
  return redraw(fw, fh, bg);
}

Status Presenter::present_texture(GLuint texture, int iw, int ih, int fw, int fh, const std::array<float, 3>& bg) {
  GLint max_tex = 0;
  glGetIntegerv(GL_MAX_TEXTURE_SIZE, &max_tex);
  if (texture == 0 || iw < 1 || ih < 1 || iw > max_tex || ih > max_tex)
    return Error{ErrorCode::bad_argument, "viewer presenter: texture " + std::to_string(texture) + " of " + std::to_string(iw) + "x" +
                                              std::to_string(ih) + " pixels cannot be shown"};
  if (fw < 1 || fh < 1) return Error{ErrorCode::bad_argument, "viewer presenter: empty framebuffer"};
  shown_ = texture;
  shown_w_ = iw;
  shown_h_ = ih;
  // The renderer wrote it with imageStore: make those writes visible to texture fetches.
  glMemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT);
  return redraw(fw, fh, bg);
}

Status Presenter::set_overlay(const formats::ImageRGBA* layer) {
  if (!layer) {
    overlay_on_ = false;
    return {};
  }
  GLint max_tex = 0;
  glGetIntegerv(GL_MAX_TEXTURE_SIZE, &max_tex);
  if (layer->width < 1 || layer->height < 1 || layer->width > max_tex || layer->height > max_tex ||
      layer->pixels.size() != static_cast<size_t>(layer->width) * static_cast<size_t>(layer->height) * 4)
    return Error{ErrorCode::bad_argument, "viewer presenter: overlay of " + std::to_string(layer->width) + "x" +
                                              std::to_string(layer->height) + " pixels cannot be shown"};
  if (layer->width != overlay_w_ || layer->height != overlay_h_) {
    if (overlay_) glDeleteTextures(1, &overlay_);
    glCreateTextures(GL_TEXTURE_2D, 1, &overlay_);
    glTextureStorage2D(overlay_, 1, GL_RGBA32F, layer->width, layer->height);
    overlay_w_ = layer->width;
    overlay_h_ = layer->height;
  }
  glBindBuffer(GL_PIXEL_UNPACK_BUFFER, 0);
  glPixelStorei(GL_UNPACK_ROW_LENGTH, 0);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 4);
  glTextureSubImage2D(overlay_, 0, 0, 0, layer->width, layer->height, GL_RGBA, GL_FLOAT, layer->pixels.data());
  bytes_uploaded_ += layer->pixels.size() * sizeof(float);
  overlay_on_ = true;
  return {};
}

Status Presenter::redraw(int fw, int fh, const std::array<float, 3>& bg) {
  if (!shown_) return Error{ErrorCode::bad_argument, "viewer presenter: no image has been presented"};
  if (fw < 1 || fh < 1) return Error{ErrorCode::bad_argument, "viewer presenter: empty framebuffer"};
  glBindFramebuffer(GL_FRAMEBUFFER, 0);
  glDisable(GL_FRAMEBUFFER_SRGB);
  glDisable(GL_BLEND);
  glDisable(GL_DEPTH_TEST);
  glDisable(GL_SCISSOR_TEST);
  glDisable(GL_CULL_FACE);
  glColorMask(GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
  glViewport(0, 0, fw, fh);
  glClearColor(srgb_encode_float(bg[0]), srgb_encode_float(bg[1]), srgb_encode_float(bg[2]), 1.0f);
  glClear(GL_COLOR_BUFFER_BIT);
  const auto vp = letterbox(shown_w_, shown_h_, fw, fh);
  glViewport(vp[0], vp[1], vp[2], vp[3]);
  glUseProgram(program_);
  glUniform3f(background_loc_, bg[0], bg[1], bg[2]);
  glUniform4f(viewport_loc_, static_cast<float>(vp[0]), static_cast<float>(vp[1]), static_cast<float>(vp[2]), static_cast<float>(vp[3]));
  glUniform1i(overlay_loc_, overlay_on_ ? 1 : 0);
  glBindTextureUnit(0, shown_);
  glBindSampler(0, sampler_);
  if (overlay_on_) {
    glBindTextureUnit(1, overlay_);
    glBindSampler(1, sampler_);
  }
  glBindVertexArray(vao_);
  glDrawArrays(GL_TRIANGLES, 0, 3);
  glBindSampler(0, 0);
  glBindSampler(1, 0);
  glBindVertexArray(0);
  glUseProgram(0);
  return {};
}

void Presenter::finish() const { glFinish(); }

Result<formats::ImageRGBA> Presenter::read_back(int fw, int fh) const {
  if (fw < 1 || fh < 1) return Error{ErrorCode::bad_argument, "viewer presenter: empty framebuffer"};
  std::vector<uint8_t> rgb(static_cast<size_t>(fw) * static_cast<size_t>(fh) * 3);
  glBindFramebuffer(GL_READ_FRAMEBUFFER, 0);
  glReadBuffer(GL_BACK);
  glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
  glPixelStorei(GL_PACK_ROW_LENGTH, 0);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, fw, fh, GL_RGB, GL_UNSIGNED_BYTE, rgb.data());
  glPixelStorei(GL_PACK_ALIGNMENT, 4);
  return image_from_rgb8_bottom_up(rgb, fw, fh);
}

}  // namespace tvz::viewer
