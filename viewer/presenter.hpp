#pragma once
// Puts a rendered frame on the window: the linear, premultiplied RGBA image that
// gpu::VolumeRenderer::render returns (formats::ImageRGBA, row 0 at the top) is uploaded to a
// texture and drawn with a full-screen triangle whose fragment shader composites it over the
// background and sRGB-encodes it with the piecewise IEC 61966-2-1 curve, exactly what
// cli::write_frame does for PNG, so a screenshot of the window equals `tvz render`'s PNG of the
// same image up to the 8-bit rounding (tested by tests/cli/view_test.sh).
//
// Two ways in: present_texture() shows the texture gpu::VolumeRenderer rendered into, in the same
// context (tvz view: no readback and no upload per frame; the frame stays on the GPU), and
// present() uploads a CPU image (tests, and `tvz view --present readback`, the old path kept to
// measure against). The render overlay (legend, label, axes) comes as a second texture,
// set_overlay(): a premultiplied layer composited over the frame in the same fragment shader, so
// (overlay over frame) over background is what tvz render writes after drawing the overlay into
// its image (Porter-Duff over is associative; tested within 1/255 by tests/cli/view_test.sh).
// The layer is uploaded only when it changes (its step label, TFs, camera for the axes, size).
//
// Every call needs the window's GL 4.5 context current.
#include <epoxy/gl.h>

#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/status.hpp"
#include "formats/image.hpp"

namespace tvz::viewer {

// Viewport {x, y, width, height} (GL convention: y from the bottom) that shows an image of
// image_w × image_h pixels as large as fits in a framebuffer_w × framebuffer_h one, aspect kept,
// centred (letterbox or pillarbox bars). Equal sizes give the whole framebuffer. Sizes ≤ 0 give
// an empty viewport.
std::array<int, 4> letterbox(int image_w, int image_h, int framebuffer_w, int framebuffer_h);

// The largest size with the aspect of width × height that fits in max_w × max_h (each side at
// least 1); the size itself when it fits. What the viewer renders for a framebuffer larger than
// --max-size.
std::array<int, 2> fit_render_size(int width, int height, int max_w, int max_h);

// Bytes read back from the framebuffer (RGB8, sRGB-encoded, rows bottom-up as glReadPixels gives
// them) as a linear, opaque ImageRGBA with row 0 at the top: formats::write_png writes back the
// very same bytes. `rgb.size()` must be width·height·3 (else an empty image).
formats::ImageRGBA image_from_rgb8_bottom_up(const std::vector<uint8_t>& rgb, int width, int height);

class Presenter {
 public:
  // Compiles the presenting program. Errors: unsupported without a current context; syntax when
  // the shader does not compile or link (the driver's log in the message).
  static Result<std::unique_ptr<Presenter>> create();
  ~Presenter();
  Presenter(const Presenter&) = delete;
  Presenter& operator=(const Presenter&) = delete;

  // Draws `image` into the default framebuffer (framebuffer_w × framebuffer_h), letterboxed as
  // letterbox() says, composited over `background_linear` (linear RGB; the bars get it too) and
  // sRGB-encoded. Does not swap. Errors: bad_argument for an image whose pixel count does not
  // match its size, or sizes outside 1..GL_MAX_TEXTURE_SIZE.
  Status present(const formats::ImageRGBA& image, int framebuffer_w, int framebuffer_h, const std::array<float, 3>& background_linear);

  // As present(), from `texture` (a GL_RGBA32F 2D texture of image_w × image_h in this context,
  // linear premultiplied, texel row 0 the image's top row, e.g. gpu::VolumeRenderer::
  // image_texture()) without any copy: the presenter samples it through its own sampler object,
  // so the texture's sampling state does not matter. The texture must stay alive while redraw()
  // may draw it. Errors: bad_argument for texture 0 or sizes outside 1..GL_MAX_TEXTURE_SIZE.
  Status present_texture(GLuint texture, int image_w, int image_h, int framebuffer_w, int framebuffer_h,
                         const std::array<float, 3>& background_linear);

  // The overlay composited over every following present/redraw: a linear premultiplied layer of
  // the frame's size (transparent where nothing is drawn), uploaded once; nullptr removes it.
  // A layer of another size than the frame is stretched over it. Errors: bad_argument for an
  // image whose pixel count does not match its size or sizes outside 1..GL_MAX_TEXTURE_SIZE.
  Status set_overlay(const formats::ImageRGBA* layer);
  // Bytes uploaded since the presenter was made (present's images and overlay layers), so a test
  // can see that presenting a texture uploads nothing.
  uint64_t bytes_uploaded() const { return bytes_uploaded_; }

  // Draws the image of the last present() again, as present() drew it, without uploading it:
  // what the viewer does when only the panel changed (a mouse move over it), so input costs no
  // upload of the frame. Errors: bad_argument before any present() or for sizes < 1.
  Status redraw(int framebuffer_w, int framebuffer_h, const std::array<float, 3>& background_linear);

  // Waits until the GL commands issued so far have run (glFinish), for honest frame times.
  void finish() const;

  // Reads the back buffer as drawn by the last present() (call before swapping): the bytes the
  // window shows, as image_from_rgb8_bottom_up returns them. Errors: bad_argument for sizes < 1.
  Result<formats::ImageRGBA> read_back(int framebuffer_w, int framebuffer_h) const;

 private:
  Presenter() = default;
  GLuint program_ = 0, vao_ = 0, texture_ = 0, sampler_ = 0, overlay_ = 0;
  GLint background_loc_ = -1, viewport_loc_ = -1, overlay_loc_ = -1;
  int texture_w_ = 0, texture_h_ = 0;    // of texture_, the uploaded image
  GLuint shown_ = 0;                     // what redraw draws: texture_ or a present_texture's
  int shown_w_ = 0, shown_h_ = 0;
  int overlay_w_ = 0, overlay_h_ = 0;
  bool overlay_on_ = false;
  uint64_t bytes_uploaded_ = 0;
};

}  // namespace tvz::viewer
