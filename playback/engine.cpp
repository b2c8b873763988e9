#include "playback/engine.hpp"

#include <algorithm>

namespace tvz::playback {

namespace {
// RAM a prepared frame holds: its compressed bytes (in the reader's cache) and, on the CPU
// backend, its decoded bricks (level³ 16-bit samples per loaded field and block).
uint64_t frame_ram(const PreparedFrame& f) {
  uint64_t ram = f.needed_bytes;
  if (f.volume) {
    const auto& sel = f.plan.load_sel;
    for (int level : sel.level) ram += static_cast<uint64_t>(level) * level * level * 2 * f.plan.load_fields.size();
  }
  return ram;
}
}  // namespace

Result<std::unique_ptr<Engine>> Engine::create(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, Backend backend,
                                               GpuContextSource source, const EngineOptions& options) {
  if (options.read_ahead_steps < 0)
    return Error{ErrorCode::bad_argument, "Engine: read_ahead_steps must be >= 0, got " + std::to_string(options.read_ahead_steps)};
  if (info.times.empty()) return Error{ErrorCode::bad_argument, "Engine: the archive has no steps"};
  return std::unique_ptr<Engine>(new Engine(reader, info, backend, source, options));
}

Engine::Engine(archive::ArchiveReader& reader, const archive::ArchiveInfo& info, Backend backend, GpuContextSource source,
               const EngineOptions& options)
    : reader_(reader), info_(info), backend_(backend), options_(options), renderer_(backend, source) {
  // The steps read ahead live in the reader's payload cache until they are shown: it must hold
  // them and the frame on screen.
  const uint64_t want = options_.read_ahead_bytes > UINT64_MAX / 2 ? UINT64_MAX : 2 * options_.read_ahead_bytes;
  if (reader_.cache_budget() < want) reader_.set_cache_budget(want);
  if (options_.read_ahead_steps > 0) loader_ = std::thread([this] { loader_main(); });
}

Engine::~Engine() {
  {
    std::lock_guard<std::mutex> lk(mutex_);
    stop_ = true;
  }
  wake_loader_.notify_all();
  if (loader_.joinable()) loader_.join();
}

void Engine::set_settings(const FrameSettings& settings) {
  {
    std::lock_guard<std::mutex> lk(mutex_);
    settings_ = std::make_shared<const FrameSettings>(settings);
    camera_ = settings.camera;
    ++generation_;
    counters_.discarded += static_cast<int64_t>(ready_.size());
    ready_.clear();
    loader_error_ = Error{ErrorCode::ok, ""};
    loader_error_step_ = SIZE_MAX;
  }
  wake_loader_.notify_all();
}

void Engine::set_camera(const render::Camera& camera) {
  std::lock_guard<std::mutex> lk(mutex_);
  camera_ = camera;
}

void Engine::set_playhead(size_t step, int direction, bool loop) {
  {
    std::lock_guard<std::mutex> lk(mutex_);
    set_playhead_locked(step, direction, loop);
  }
  wake_loader_.notify_all();
}

void Engine::set_playhead_locked(size_t step, int direction, bool loop) {
  {
    playhead_ = std::min(step, info_.times.size() - 1);
    direction_ = direction > 0 ? 1 : direction < 0 ? -1 : 0;
    loop_ = loop;
    // Drop what the new window no longer reaches.
    const size_t n = info_.times.size();
    const size_t depth = direction_ == 0 ? 0 : static_cast<size_t>(options_.read_ahead_steps);
    auto in_window = [&](size_t t) {
      for (size_t k = 0; k <= depth; ++k) {
        int64_t s = static_cast<int64_t>(playhead_) + direction_ * static_cast<int64_t>(k);
        if (loop_) s = ((s % static_cast<int64_t>(n)) + static_cast<int64_t>(n)) % static_cast<int64_t>(n);
        else if (s < 0 || s >= static_cast<int64_t>(n)) break;
        if (static_cast<size_t>(s) == t) return true;
      }
      return false;
    };
    const size_t before = ready_.size();
    std::erase_if(ready_, [&](const PreparedFrame& f) { return !in_window(f.step); });
    counters_.discarded += static_cast<int64_t>(before - ready_.size());
  }
}

uint64_t Engine::ready_bytes() const {
  uint64_t total = 0;
  for (const auto& f : ready_) total += frame_ram(f);
  return total;
}

size_t Engine::next_wanted() const {
  if (!settings_) return SIZE_MAX;
  const size_t n = info_.times.size();
  const size_t depth = direction_ == 0 ? 0 : static_cast<size_t>(options_.read_ahead_steps);
  const uint64_t held = ready_bytes();
  for (size_t k = 0; k <= depth && k < n; ++k) {
    int64_t s = static_cast<int64_t>(playhead_) + direction_ * static_cast<int64_t>(k);
    if (loop_) s = ((s % static_cast<int64_t>(n)) + static_cast<int64_t>(n)) % static_cast<int64_t>(n);
    else if (s < 0 || s >= static_cast<int64_t>(n)) break;
    const size_t t = static_cast<size_t>(s);
    if (t == loader_error_step_ || t == preparing_here_ || (t == loading_ && loading_generation_ == generation_)) continue;
    if (std::any_of(ready_.begin(), ready_.end(), [&](const PreparedFrame& f) { return f.step == t; })) continue;
    // The playhead's own step is always wanted; the ones after it while the RAM budget holds.
    if (k > 0 && held >= options_.read_ahead_bytes) return SIZE_MAX;
    return t;
  }
  return SIZE_MAX;
}

void Engine::loader_main() {
  std::unique_lock<std::mutex> lk(mutex_);
  for (;;) {
    wake_loader_.wait(lk, [&] { return stop_ || next_wanted() != SIZE_MAX; });
    if (stop_) return;
    const size_t t = next_wanted();
    const auto settings = settings_;
    const uint64_t generation = generation_;
    loading_ = t;
    loading_generation_ = generation;
    lk.unlock();
    auto frame = prepare_frame(reader_, info_, t, settings, backend_ == Backend::cpu);
    lk.lock();
    loading_ = SIZE_MAX;
    if (generation != generation_) {
      ++counters_.discarded;
    } else if (!frame) {
      loader_error_ = frame.error();
      loader_error_step_ = t;
    } else {
      ready_.push_back(std::move(frame).value());
      ++counters_.prepared;
    }
    step_ready_.notify_all();
  }
}

Result<formats::ImageRGBA> Engine::render(size_t step, FrameReport* report) {
  if (step >= info_.times.size())
    return Error{ErrorCode::bad_argument, "Engine::render: step " + std::to_string(step) + " of a series of " +
                                              std::to_string(info_.times.size())};
  std::unique_lock<std::mutex> lk(mutex_);
  if (!settings_) return Error{ErrorCode::bad_argument, "Engine::render: set_settings was never called"};
  // The playhead follows the frame shown, under the same lock as the lookup below, so whether
  // the step is ready is decided by what the loader had finished before this call.
  if (playhead_ != step) set_playhead_locked(step, direction_, loop_);
  auto take = [&]() -> std::optional<PreparedFrame> {
    auto it = std::find_if(ready_.begin(), ready_.end(), [&](const PreparedFrame& f) { return f.step == step; });
    if (it == ready_.end()) return std::nullopt;
    PreparedFrame f = std::move(*it);
    ready_.erase(it);
    return f;
  };
  std::optional<PreparedFrame> frame = take();
  uint64_t frame_generation = generation_;  // ready_ holds frames of the current settings only
  const render::Camera camera = camera_;
  ++counters_.frames;
  if (!frame) {
    if (loader_error_step_ == step) {
      Error e = loader_error_;
      loader_error_ = Error{ErrorCode::ok, ""};
      loader_error_step_ = SIZE_MAX;
      return e;
    }
    if (renderer_.has_resident() && resident_step_ == step && resident_generation_ == generation_) {
      // The step on screen seen from another camera: nothing to load, not a stall.
      lk.unlock();
      return renderer_.show_resident(camera, false, report);
    }
    // Without a loader nothing else would ever prepare the step: this thread does.
    const bool must_wait = options_.wait_for_data || !renderer_.has_resident() || options_.read_ahead_steps == 0;
    if (!must_wait) {
      ++counters_.stalls;
      const int64_t ready = static_cast<int64_t>(ready_.size());
      lk.unlock();
      wake_loader_.notify_all();
      auto img = renderer_.show_resident(camera, true, report);
      if (report) report->steps_ready = ready;
      return img;
    }
    if (loading_ == step && loading_generation_ == generation_) {
      // The loader is on it: wait for it rather than read the same bytes twice.
      step_ready_.wait(lk, [&] { return loading_ != step || stop_; });
      frame = take();
      if (!frame && loader_error_step_ == step) {
        Error e = loader_error_;
        loader_error_ = Error{ErrorCode::ok, ""};
        loader_error_step_ = SIZE_MAX;
        return e;
      }
    }
    if (!frame) {
      const auto settings = settings_;
      frame_generation = generation_;
      preparing_here_ = step;  // the loader leaves it to this thread
      lk.unlock();
      auto prepared = prepare_frame(reader_, info_, step, settings, backend_ == Backend::cpu);
      lk.lock();
      preparing_here_ = SIZE_MAX;
      if (!prepared) return prepared.error();
      frame = std::move(prepared).value();
    }
  }
  const int64_t ready = static_cast<int64_t>(ready_.size());
  lk.unlock();
  wake_loader_.notify_all();
  FrameReport rep;
  auto img = renderer_.show(reader_, std::move(*frame), camera, &rep);
  if (!img) return img.error();
  rep.steps_ready = ready;
  {
    std::lock_guard<std::mutex> g(mutex_);
    counters_.bytes_read += rep.read_bytes;
    resident_step_ = step;
    resident_generation_ = frame_generation;
  }
  if (report) *report = std::move(rep);
  return img;
}

EngineCounters Engine::counters() const {
  std::lock_guard<std::mutex> lk(mutex_);
  return counters_;
}

bool Engine::is_ready(size_t step) const {
  std::lock_guard<std::mutex> lk(mutex_);
  if (loader_error_step_ == step) return true;  // render(step) reports the error at once
  return std::any_of(ready_.begin(), ready_.end(), [&](const PreparedFrame& f) { return f.step == step; });
}

int64_t Engine::steps_ready() const {
  std::lock_guard<std::mutex> lk(mutex_);
  return static_cast<int64_t>(ready_.size());
}

}  // namespace tvz::playback
