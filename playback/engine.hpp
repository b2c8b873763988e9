#pragma once
// The streaming playback engine (issue "playback engine"): a loader thread prepares the steps
// ahead of the playhead (playback::prepare_frame: plan, one gathered read of every byte they
// need into the archive reader's cache, on the CPU backend the decode too) as deep as a RAM
// budget allows, and the render thread shows them (playback::FrameRenderer::show: upload and
// GLSL decode of the missing bricks, ray casting). The render thread never waits for the file:
// a step that is not ready yet is shown from what is resident (the previous frame's bricks with
// the new camera) and counted as a stall, unless the engine is told to wait (tvz render, where
// every frame must be its own step).
//
// Usage (the render thread owns the engine; for the GPU backend its GL context is current):
//   auto engine = playback::Engine::create(reader, info, Backend::gpu, GpuContextSource::adopt_current, {});
//   (*engine)->set_settings(settings);          // TFs, budget, τ, camera
//   (*engine)->set_playhead(step, +1, loop);    // where playback goes next: the loader reads ahead
//   auto image = (*engine)->render(step, &report);
// Threads: the loader only reads the archive (whose reader is thread-safe) and plans; GL is
// touched on the render thread only.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <thread>

#include "archive/archive.hpp"
#include "archive/info.hpp"
#include "core/status.hpp"
#include "formats/image.hpp"
#include "playback/frame.hpp"

namespace tvz::playback {

struct EngineOptions {
  // RAM for the steps read ahead: the compressed bytes they need (also the reader's payload
  // cache budget while the engine runs; on the CPU backend decoded volumes count too).
  uint64_t read_ahead_bytes = uint64_t{256} << 20;
  // At most this many steps ahead of the playhead (0: no loader thread; every step is prepared
  // when it is rendered, as FrameRenderer::render does).
  int read_ahead_steps = 8;
  // true: render(step) waits until `step` is prepared, so every frame shows its own step (tvz
  // render). false: a step not ready is shown from the resident bricks and counted as a stall
  // (tvz view); the very first frame always waits (nothing is resident yet).
  bool wait_for_data = false;
};

// Totals since the engine was made.
struct EngineCounters {
  int64_t frames = 0;
  int64_t stalls = 0;             // frames shown from the resident set because their step was not ready
  int64_t prepared = 0;           // steps prepared by the loader thread
  int64_t discarded = 0;          // prepared steps dropped unseen (settings changed, playhead jumped)
  uint64_t bytes_read = 0;        // bytes read from the archive file for shown frames
};

class Engine {
 public:
  // Errors: bad_argument for read-ahead options out of range (read_ahead_steps < 0).
  static Result<std::unique_ptr<Engine>> create(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, Backend backend,
                                                GpuContextSource source, const EngineOptions& options);
  ~Engine();  // stops and joins the loader
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  // The scene of the coming frames. Anything but the camera changes what a step loads, so the
  // steps read ahead are dropped and read again with the new settings.
  void set_settings(const FrameSettings& settings);
  // Only the camera changes: the steps read ahead stay valid (LOD selection does not depend on
  // the view).
  void set_camera(const render::Camera& camera);
  // Where playback goes: the loader prepares `step`, step + direction, ... (direction +1 or −1,
  // 0: only `step`), wrapping around the series when `loop`, up to read_ahead_steps ahead.
  void set_playhead(size_t step, int direction, bool loop);

  // Shows `step` with the current settings. Errors: bad_argument for a step outside the series,
  // and whatever preparing or showing it reports (plan_frame, reading, decoding).
  Result<formats::ImageRGBA> render(size_t step, FrameReport* report);

  // GPU: frames not read back, shown from gpu_image_texture() (FrameRenderer::set_gpu_read_back;
  // render thread only).
  void set_gpu_read_back(bool on) { renderer_.set_gpu_read_back(on); }
  unsigned gpu_image_texture() const { return renderer_.gpu_image_texture(); }

  EngineCounters counters() const;
  // Steps prepared and waiting now.
  int64_t steps_ready() const;
  // Whether render(step) would not stall: `step` is prepared with the current settings, or its
  // preparation failed (render reports that error).
  bool is_ready(size_t step) const;

 private:
  Engine(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, Backend backend, GpuContextSource source,
         const EngineOptions& options);
  void loader_main();
  void set_playhead_locked(size_t step, int direction, bool loop);  // caller holds mutex_
  // The next step the loader should prepare, or SIZE_MAX (caller holds mutex_).
  size_t next_wanted() const;
  uint64_t ready_bytes() const;  // caller holds mutex_

  archive::ArchiveReader& reader_;
  const archive::ArchiveInfo& info_;
  Backend backend_;
  EngineOptions options_;
  FrameRenderer renderer_;

  mutable std::mutex mutex_;
  std::condition_variable wake_loader_, step_ready_;
  std::shared_ptr<const FrameSettings> settings_;
  render::Camera camera_;
  uint64_t generation_ = 0;       // bumped by set_settings
  size_t playhead_ = 0;
  int direction_ = 1;
  bool loop_ = false;
  bool stop_ = false;
  size_t loading_ = SIZE_MAX;     // step the loader prepares now
  uint64_t loading_generation_ = 0;
  size_t preparing_here_ = SIZE_MAX;  // step the render thread prepares itself now
  std::deque<PreparedFrame> ready_;  // prepared with generation_, in preparation order
  Error loader_error_{ErrorCode::ok, ""};
  size_t loader_error_step_ = SIZE_MAX;
  EngineCounters counters_;
  size_t resident_step_ = SIZE_MAX;  // the step the renderer holds, prepared with resident_generation_
  uint64_t resident_generation_ = 0;
  std::thread loader_;
};

}  // namespace tvz::playback
