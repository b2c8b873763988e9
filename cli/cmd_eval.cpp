// tvz eval INPUT|ARCHIVE.tvz -o DIR: what accuracy costs, in bytes and milliseconds, for every
// knob. Each knob is swept over its settings with the others at their defaults; every figure is
// measured (sizes from the files written, errors from decoding every voxel and comparing with the
// float features recomputed from the input, ΔE from rendered images against a reference render,
// times as the fastest of --repeat runs), never computed from a formula. zfp and SZ3 run on the
// same float volumes at the same absolute bound where this build has them. Writes DIR/eval.json,
// DIR/eval.csv, SVG plots and DIR/index.html, and prints the table.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <thread>

#include "archive/tsp.hpp"
#include "cli/archive_tools.hpp"
#include "cli/common.hpp"
#include "cli/convert.hpp"
#include "cli/progress.hpp"
#include "cli/render_setup.hpp"
#include "eval/metrics.hpp"
#include "eval/peers.hpp"
#include "eval/plot.hpp"
#include "eval/record.hpp"
#include "gpu/context.hpp"
#include "formats/writers.hpp"
#include "tvz/version.hpp"

namespace tvz::cli {

namespace {

namespace fs = std::filesystem;
using eval::Record;

const std::vector<std::string> kCodecKnobs = {"error", "bits", "block", "temporal", "bitstream"};
const std::vector<std::string> kRenderKnobs = {"tau-t", "tau-s", "budget", "step", "interp", "light", "backend"};

struct EvalArgs {
  std::string input, out, fields, steps = "all", knobs, size = "320x240", view = "diagonal", background = "black";
  std::vector<std::string> tf;
  int repeat = 3;
  bool quick = false;
};

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

bool is_archive(const std::string& path) {
  // The archive's magic (archive/FORMAT.md): 0x89 "TVZ" \r \n 0x1a \n, PNG-style.
  std::ifstream f(path, std::ios::binary);
  char magic[8] = {};
  f.read(magic, 8);
  return f && std::string(magic, 8) == std::string("\x89TVZ\r\n\x1a\n", 8);
}

std::vector<std::string> split_list(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

// The machine the figures were measured on.
nlohmann::json machine_json(bool probe_gl) {
  std::string cpu = "unknown";
  std::ifstream info("/proc/cpuinfo");
  for (std::string line; std::getline(info, line);)
    if (line.rfind("model name", 0) == 0) {
      cpu = line.substr(line.find(':') + 2);
      break;
    }
  nlohmann::json m{{"cpu", cpu}, {"threads", std::thread::hardware_concurrency()}, {"tvz", kVersion}};
  if (probe_gl) {
    auto ctx = gpu::Context::create_headless();
    if (ctx) m["gl_renderer"] = (*ctx)->info().renderer;
    else m["gl_renderer"] = nullptr, m["gl_note"] = ctx.error().message;
  }
  const std::time_t now = std::time(nullptr);
  char date[32];
  std::strftime(date, sizeof date, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  m["date"] = date;
  return m;
}

// One field's evaluation: its archives, reference features and images.
class FieldEval {
 public:
  FieldEval(const EvalArgs& a, const GlobalOptions& g, std::string field, bool input_is_archive, std::vector<size_t> steps, int width,
            int height)
      : a_(a), g_(g), field_(std::move(field)), archive_mode_(input_is_archive), steps_(std::move(steps)), width_(width), height_(height) {
    dir_ = fs::path(a.out) / "archives";
    fs::create_directories(dir_);
  }

  // Records of every knob in `knobs`.
  void run(const std::vector<std::string>& knobs, std::vector<Record>& out, std::vector<std::string>& notes) {
    notes_ = &notes;
    if (!archive_mode_) load_features();
    reference_images();
    for (const auto& k : knobs) {
      if (std::find(kCodecKnobs.begin(), kCodecKnobs.end(), k) != kCodecKnobs.end()) codec_knob(k, out);
      else render_knob(k, out);
    }
  }

 private:
  // --- conversions -------------------------------------------------------------------------
  struct Converted {
    std::string path;
    uint64_t bytes = 0;
    double encode_ms = 0;
    double bound = 0;  // the archive's absolute error bound (0: lossless)
    std::string layout;  // "tsp" or "per-step"
    std::string command;  // the tvz convert command line that writes the same archive
  };

  std::string input_steps() const {
    return steps_.size() == all_steps_ ? "all" : std::to_string(steps_.front()) + ":" + std::to_string(steps_.back());
  }

  // Converts the input with one codec setting (cached by setting), the fastest of --repeat runs.
  const Converted& convert(const std::string& error, int bits, int block, const std::string& temporal, int bitstream = 1) {
    const std::string key = error + "_b" + std::to_string(bits) + "_B" + std::to_string(block) + "_" + temporal +
                            (bitstream == 1 ? "" : "_v" + std::to_string(bitstream));
    if (auto it = converted_.find(key); it != converted_.end()) return it->second;
    ConvertOptions c;
    c.input = a_.input;
    c.output = (dir_ / (field_ + "_" + key + ".tvz")).string();
    c.fields = field_;
    c.bits = bits;
    c.block_size = block;
    c.temporal = temporal;
    c.bitstream = bitstream;
    c.steps = input_steps();
    c.force = true;
    c.lossless = error == "lossless";
    if (!c.lossless) c.errors = {error};
    // As tvz convert's own callback writes its command line (options in their registration
    // order, only those given), so the archive's provenance, and with it every byte, is what
    // the user gets from this command.
    c.command_line = "tvz convert " + a_.input + " --out " + c.output + " --fields " + field_ + (c.steps == "all" ? "" : " --steps " + c.steps) +
                     (bits == 16 ? "" : " --bits " + std::to_string(bits)) + (block == 16 ? "" : " --block " + std::to_string(block)) +
                     (c.lossless ? " --lossless" : " --error " + error) + (temporal == "auto" ? "" : " --temporal " + temporal) +
                     (bitstream == 1 ? "" : " --bitstream " + std::to_string(bitstream));
    GlobalOptions quiet = g_;
    quiet.quiet = true;
    Converted r;
    r.path = c.output;
    r.command = c.command_line;
    r.encode_ms = INFINITY;
    for (int i = 0; i < repeat(); ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      const ConvertSummary s = run_convert(c, quiet);
      r.encode_ms = std::min(r.encode_ms, ms_since(t0));
      r.bytes = s.archive_bytes;
      r.bound = c.lossless ? 0 : s.fields.at(0).error_bound;
      r.layout = s.temporal_tsp_written ? "tsp" : "per-step";
    }
    if (r.bytes != fs::file_size(r.path)) throw InternalError(r.path + ": convert's summary and the file disagree on the size");
    return converted_.emplace(key, r).first->second;
  }

  int repeat() const { return a_.quick ? 1 : std::max(1, a_.repeat); }

  // --- reference data ----------------------------------------------------------------------
  // The float features of the evaluated steps on the archive grid, computed once from the input
  // (what every setting's decoded voxels are compared with).
  void load_features() {
    auto ds = open_input(a_.input);
    all_steps_ = ds->step_count();
    auto in = slice_steps(series_input(*ds), steps_.front(), steps_.size());
    preprocess::PipelineOptions popt;
    popt.features = unwrap(preprocess::parse_feature_list(field_));
    grid_ = unwrap(preprocess::plan(in, popt));
    const uint64_t voxels = static_cast<uint64_t>(grid_.voxel_count());
    if (voxels * steps_.size() * 4 > (uint64_t{3} << 30))
      throw InputError(a_.input + ": " + std::to_string(steps_.size()) + " steps of " + field_ + " take more than 3 GB as floats; evaluate fewer with --steps");
    features_.assign(steps_.size(), {});
    Progress p("features of " + field_, static_cast<double>(steps_.size()), "steps", g_.quiet);
    check(preprocess::run_series(in, popt, {}, [&](const preprocess::StepFeature& sf) -> Status {
      features_[sf.step] = sf.values->values;
      p.update(static_cast<double>(sf.step + 1));
      return {};
    }));
    p.finish();
    lo_ = INFINITY, hi_ = -INFINITY;
    for (const auto& f : features_)
      for (float v : f) lo_ = std::min(lo_, static_cast<double>(v)), hi_ = std::max(hi_, static_cast<double>(v));
  }

  // Archive whose full-resolution default render is the reference: the input converted
  // losslessly (16-bit samples, the finest tvz stores), or the given archive itself.
  std::string reference_archive() {
    if (archive_mode_) return a_.input;
    return convert("lossless", 16, 16, "auto").path;
  }

  FrameSettings default_settings(archive::ArchiveReader& reader, const ArchiveInfo& info, const std::string& path) {
    SceneOptions so;
    so.view = a_.view;
    std::string spec = field_ + "=" + default_preset_for(field_);
    for (const auto& t : a_.tf)
      if (t.substr(0, t.find('=')) == field_) spec = t;
    so.tf = {spec};
    check_scene_options(so);
    FrameSettings s = make_frame_settings(so, info, path, reader, width_, height_);
    // Every setting is drawn with the reference's transfer function: a preset placed again with
    // a lossy archive's statistics would move a little, and dE would measure that, not the setting.
    if (reference_tf_) s.fields.at(0).tf = *reference_tf_;
    return s;
  }

  void reference_images() {
    const std::string path = reference_archive();
    auto reader = unwrap(archive::ArchiveReader::open(path));
    const auto info = read_archive_info(*reader, path);
    if (archive_mode_) {
      if (std::none_of(info.fields.begin(), info.fields.end(), [&](const ArchiveField& f) { return f.name == field_; }))
        throw InputError(path + ": has no field \"" + field_ + "\"");
    }
    const FrameSettings s = default_settings(*reader, info, path);
    reference_tf_ = s.fields.at(0).tf;
    FrameRenderer r(Backend::cpu);
    Progress p("reference frames of " + field_, static_cast<double>(frame_steps().size()), "frames", g_.quiet);
    for (size_t st : frame_steps()) {
      FrameReport rep;
      reference_.push_back(unwrap(r.render(*reader, info, st, s, &rep)));
      p.update(static_cast<double>(reference_.size()));
    }
    p.finish();
  }

  // The steps rendered for frame figures: every evaluated step, or with --quick the first
  // three (consecutive, so temporal reuse shows). Indices into the archive (0-based).
  std::vector<size_t> frame_steps() const {
    std::vector<size_t> s;
    const size_t n = a_.quick ? std::min<size_t>(3, steps_.size()) : steps_.size();
    for (size_t i = 0; i < n; ++i) s.push_back(archive_mode_ ? steps_[i] : i);
    return s;
  }

  // --- measurements ------------------------------------------------------------------------
  struct Frames {
    bool ok = false;
    std::string why_not;
    eval::ImageDeltaE de;
    double frame_ms = INFINITY, lod_ms = 0, load_ms = 0, render_ms = 0, gpu_decode_ms = 0;
    double bytes_read = 0, bytes_loaded = 0, bytes_uploaded = 0, reduction = 0;
  };

  // Renders the frame steps of `path` with `settings(step)`, --repeat times with a fresh reader
  // and renderer each (the first run's bytes read are from a cold cache), and compares the
  // first run's images with the reference.
  Frames render_frames(const std::string& path, Backend backend,
                       const std::function<FrameSettings(archive::ArchiveReader&, const ArchiveInfo&, size_t)>& settings) {
    Frames fr;
    fr.de = eval::ImageDeltaE(parse_background(a_.background).linear);
    const auto steps = frame_steps();
    for (int rep = 0; rep < repeat(); ++rep) {
      auto reader = unwrap(archive::ArchiveReader::open(path));
      const auto info = read_archive_info(*reader, path);
      FrameRenderer renderer(backend);
      double ms = 0, lod = 0, load = 0, ray = 0, gdec = 0, read = 0, loaded = 0, up = 0, red = 0;
      for (size_t i = 0; i < steps.size(); ++i) {
        const FrameSettings s = settings(*reader, info, steps[i]);
        FrameReport q;
        const auto t0 = std::chrono::steady_clock::now();
        auto img = renderer.render(*reader, info, steps[i], s, &q);
        const double t = ms_since(t0);
        if (!img) {
          if (img.error().code != ErrorCode::unsupported) throw_error(img.error());
          fr.why_not = img.error().message;
          return fr;
        }
        ms += t, lod += q.lod_ms, load += q.decode_ms, ray += q.render_ms, gdec += q.gpu_decode_ms;
        read += static_cast<double>(q.read_bytes), loaded += static_cast<double>(q.loaded_bytes);
        up += static_cast<double>(q.upload_bytes), red += q.reduction();
        if (rep == 0 && !fr.de.add(*img, reference_[i])) throw InternalError("eval: a frame and its reference differ in size");
      }
      const double n = static_cast<double>(steps.size());
      if (rep == 0) fr.bytes_read = read / n, fr.bytes_loaded = loaded / n, fr.bytes_uploaded = up / n, fr.reduction = red / n;
      if (ms / n < fr.frame_ms) fr.frame_ms = ms / n, fr.lod_ms = lod / n, fr.load_ms = load / n, fr.render_ms = ray / n, fr.gpu_decode_ms = gdec / n;
    }
    fr.ok = true;
    return fr;
  }

  static void put_frames(const Frames& f, Backend backend, Record& r) {
    r.delta_e_mean = f.de.mean();
    r.delta_e_p99 = f.de.quantile(0.99);
    r.frame_ms = f.frame_ms;
    r.lod_ms = f.lod_ms;
    r.load_ms = f.load_ms;
    r.render_ms = f.render_ms;
    r.bytes_read = f.bytes_read;
    r.bytes_loaded = f.bytes_loaded;
    if (backend == Backend::gpu) r.bytes_uploaded = f.bytes_uploaded, r.decode_gpu_ms = f.gpu_decode_ms;
    r.reduction = f.reduction;
  }

  // Decodes every evaluated step of the archive at full resolution on the CPU (all cores) and
  // compares it with the float features: the fastest of --repeat decodes.
  void put_voxel_errors(const std::string& path, Record& r) {
    auto reader = unwrap(archive::ArchiveReader::open(path));
    const auto info = read_archive_info(*reader, path);
    const int B = reader->layout().block_size;
    eval::VoxelError err;
    double best = INFINITY;
    for (int rep = 0; rep < repeat(); ++rep) {
      double ms = 0;
      for (size_t s = 0; s < steps_.size(); ++s) {
        const auto t0 = std::chrono::steady_clock::now();
        const auto dec = decode_volume(*reader, info, unwrap(archive::node_for_step(*reader, s)), 0, B);
        ms += ms_since(t0);
        if (dec.values.size() != features_[s].size()) throw InternalError(path + ": decoded volume and features differ in size");
        if (rep == 0) err.add(dec.values.data(), features_[s].data(), dec.values.size());
      }
      best = std::min(best, ms);
    }
    r.decode_ms = best;
    r.max_error = err.max_error();
    r.rmse = err.rmse();
    r.psnr = err.psnr(hi_ - lo_);
  }

  void put_size(uint64_t bytes, Record& r) const {
    const double voxels = static_cast<double>(grid_.voxel_count()) * static_cast<double>(steps_.size());
    r.bytes = static_cast<double>(bytes);
    r.bits_per_voxel = 8.0 * static_cast<double>(bytes) / voxels;
    r.ratio = 4.0 * voxels / static_cast<double>(bytes);
  }

  // --- knobs -------------------------------------------------------------------------------
  void codec_knob(const std::string& knob, std::vector<Record>& out) {
    if (archive_mode_) {
      notes_->push_back(knob + ": needs the input dataset (an archive's codec settings are fixed); skipped");
      return;
    }
    struct Setting {
      std::string label, error;
      int bits = 16, block = 16;
      std::string temporal = "auto";
      int bitstream = 1;
    };
    std::vector<Setting> settings;
    if (knob == "error") {
      for (const char* e : {"1e-2r", "1e-3r", "1e-4r", "1e-5r", "lossless"})
        if (!a_.quick || std::string(e) != "1e-5r") settings.push_back({e, e});
    } else if (knob == "bits") {
      for (int b : {12, 16}) settings.push_back({std::to_string(b), "1e-3r", b});
    } else if (knob == "block") {
      for (int b : {8, 16, 32})
        if (!a_.quick || b != 32) settings.push_back({std::to_string(b), "1e-3r", 16, b});
    } else if (knob == "temporal") {
      if (steps_.size() < 2) {
        notes_->push_back("temporal: one step evaluated, nothing to code along time; skipped");
        return;
      }
      for (const char* t : {"tsp", "none"}) settings.push_back({t, "1e-3r", 16, 16, t});
    } else if (knob == "bitstream") {
      for (int v : {1, 2}) settings.push_back({std::to_string(v), "1e-3r", 16, 16, "auto", v});
    }
    Progress p(field_ + ": " + knob, static_cast<double>(settings.size()), "settings", g_.quiet);
    for (size_t i = 0; i < settings.size(); ++i) {
      const auto& st = settings[i];
      const Converted& c = convert(st.error, st.bits, st.block, st.temporal, st.bitstream);
      Record r;
      r.knob = knob;
      r.setting = st.label;
      r.field = field_;
      put_size(c.bytes, r);
      r.encode_ms = c.encode_ms;
      put_voxel_errors(c.path, r);
      // The bitstream's coarse levels show only under a budget: its frames are at 4.4:1.
      const bool budgeted = knob == "bitstream";
      const Frames f = render_frames(c.path, Backend::cpu, [&](archive::ArchiveReader& rd, const ArchiveInfo& info, size_t step) {
        FrameSettings s = default_settings(rd, info, c.path);
        if (budgeted) apply_budget(rd, info, step, 4.4, s);
        return s;
      });
      put_frames(f, Backend::cpu, r);
      r.note = c.layout + (knob == "error" && st.error != "lossless" ? ", bound " + format_double(c.bound, 4) : "");
      r.command = c.command;
      if (budgeted) r.note += ", frames at budget full / 4.4";
      out.push_back(r);
      if (knob == "error") peers(st.error, c.bound, out);
      p.update(static_cast<double>(i + 1));
    }
    p.finish();
  }

  // zfp and SZ3 on the same float features at tvz's absolute bound (lossless: zfp reversible).
  void peers(const std::string& setting, double bound, std::vector<Record>& out) {
    for (eval::Peer peer : {eval::Peer::zfp, eval::Peer::sz3}) {
      std::string why;
      if (!eval::peer_available(peer, &why)) {
        if (std::find(notes_->begin(), notes_->end(), why + "; skipped") == notes_->end()) notes_->push_back(why + "; skipped");
        continue;
      }
      Record r;
      r.knob = "error";
      r.setting = setting;
      r.method = eval::peer_name(peer);
      r.field = field_;
      eval::VoxelError err;
      uint64_t bytes = 0;
      double enc = 0, dec = 0;
      bool ok = true;
      for (size_t s = 0; s < steps_.size() && ok; ++s) {
        auto run = eval::run_peer(peer, features_[s], grid_.dims, bound > 0 ? bound : -1.0, repeat());
        if (!run) {
          if (run.error().code != ErrorCode::unsupported) throw_error(run.error());
          r.note = run.error().message;
          ok = false;
          break;
        }
        bytes += run->bytes, enc += run->encode_ms, dec += run->decode_ms;
        err.add(run->decoded.data(), features_[s].data(), features_[s].size());
      }
      if (ok) {
        put_size(bytes, r);
        r.encode_ms = enc;
        r.decode_ms = dec;
        r.max_error = err.max_error();
        r.rmse = err.rmse();
        r.psnr = err.psnr(hi_ - lo_);
        r.note = eval::peer_version(peer) + ", single thread, float32 input";
      }
      out.push_back(r);
    }
  }

  // The archive rendering knobs are measured on: the given archive, or the input at the default
  // codec setting (tvz convert's defaults: 1e-3r, 16 bits, 16³ blocks, temporal auto).
  std::string render_archive() { return archive_mode_ ? a_.input : convert("1e-3r", 16, 16, "auto").path; }

  void render_knob(const std::string& knob, std::vector<Record>& out) {
    const std::string path = render_archive();
    struct Setting {
      std::string label, note;
      Backend backend = Backend::cpu;
      // full_bytes() plans the frame (every visible block at full resolution); only the budget
      // knob needs it, so it is computed on demand.
      std::function<void(FrameSettings&, const std::function<uint64_t()>& full_bytes)> apply;
    };
    std::vector<Setting> settings;
    const auto num = [](double v) { return format_double(v, 4); };
    if (knob == "tau-t" || knob == "tau-s") {
      const std::vector<double> taus = a_.quick ? std::vector<double>{0, 0.01} : std::vector<double>{0, 0.001, 0.01, 0.05};
      for (double t : taus)
        settings.push_back({num(t), "", Backend::cpu, [t, knob](FrameSettings& s, const auto&) { (knob == "tau-t" ? s.tau_t : s.tau_s) = t; }});
    } else if (knob == "budget") {
      const std::vector<double> ratios = a_.quick ? std::vector<double>{1, 2.2, 4.4} : std::vector<double>{1, 2.2, 4.4, 8, 16};
      for (double q : ratios)
        settings.push_back({q == 1 ? "none" : num(q), q == 1 ? "" : "budget = full / " + num(q), Backend::cpu, [q](FrameSettings& s, const auto& full) {
                              if (q > 1) s.budget_bytes = budget_for(full(), q);
                            }});
    } else if (knob == "step") {
      for (double m : a_.quick ? std::vector<double>{1, 2} : std::vector<double>{0.5, 1, 2, 4})
        settings.push_back({"", "x" + num(m) + " the default (half the smallest spacing)", Backend::cpu, [m](FrameSettings& s, const auto&) { s.step *= m; }});
      settings.push_back({"fixed", "--fixed-step (the default grows the step with the block's level)", Backend::cpu,
                          [](FrameSettings& s, const auto&) { s.adaptive_step = false; }});
    } else if (knob == "interp") {
      settings.push_back({"interblock", "", Backend::cpu, [](FrameSettings& s, const auto&) { s.mode = render::SampleMode::interblock; }});
      settings.push_back({"nearest", "", Backend::cpu, [](FrameSettings& s, const auto&) { s.mode = render::SampleMode::nearest_block; }});
    } else if (knob == "light") {
      settings.push_back({"on", "", Backend::cpu, [](FrameSettings& s, const auto&) { s.light = true; }});
      settings.push_back({"off", "", Backend::cpu, [](FrameSettings& s, const auto&) { s.light = false; }});
    } else if (knob == "backend") {
      settings.push_back({"cpu", "", Backend::cpu, [](FrameSettings&, const auto&) {}});
      settings.push_back({"gpu", "", Backend::gpu, [](FrameSettings&, const auto&) {}});
    }
    Progress p(field_ + ": " + knob, static_cast<double>(settings.size()), "settings", g_.quiet);
    for (size_t i = 0; i < settings.size(); ++i) {
      const auto& st = settings[i];
      std::string label = st.label;
      const Frames f = render_frames(path, st.backend, [&](archive::ArchiveReader& rd, const ArchiveInfo& info, size_t step) {
        FrameSettings s = default_settings(rd, info, path);
        if (knob == "step" && s.step == 0) s.step = default_step(info);
        st.apply(s, [&] { return full_bytes(rd, info, step, s); });
        if (label.empty()) label = num(s.step);  // the step knob: the world step, as --step takes it
        return s;
      });
      Record r;
      r.knob = knob;
      r.setting = label;
      r.field = field_;
      if (!f.ok) {
        r.note = std::string(st.backend == Backend::gpu ? "gpu" : "cpu") + " backend unavailable: " + f.why_not;
        notes_->push_back(knob + " " + label + ": " + r.note);
      } else {
        put_frames(f, st.backend, r);
        r.note = st.note;
      }
      if (archive_mode_) r.note += std::string(r.note.empty() ? "" : "; ") + "reference: this archive at full resolution";
      out.push_back(r);
      p.update(static_cast<double>(i + 1));
    }
    p.finish();
    if (knob == "backend") vtk_peers(path, out);
  }

  // VTK's CPU and GPU volume mappers on the same volume (the first frame step decoded at full
  // resolution, written as .vti), with as many pixels as tvz's frames: frame time only.
  void vtk_peers(const std::string& path, std::vector<Record>& out) {
    std::string why;
    if (!eval::vtk_available(&why)) {
      notes_->push_back(why + "; VTK frame times skipped");
      return;
    }
    auto reader = unwrap(archive::ArchiveReader::open(path));
    const auto info = read_archive_info(*reader, path);
    const size_t step = frame_steps().front();
    int field = 0;
    for (size_t f = 0; f < info.fields.size(); ++f)
      if (info.fields[f].name == field_) field = static_cast<int>(f);
    const auto vol = decode_volume(*reader, info, unwrap(archive::node_for_step(*reader, step)), field, reader->layout().block_size);
    formats::FieldData data;
    data.values = vol.values;
    const std::string vti = (dir_ / (field_ + "_step" + std::to_string(step) + ".vti")).string();
    check(formats::write_vtk_xml(vti, vol.grid, {{field_, &data}}));
    const int size = static_cast<int>(std::lround(std::sqrt(static_cast<double>(width_) * height_)));
    for (eval::VtkMapper m : {eval::VtkMapper::cpu, eval::VtkMapper::gpu}) {
      Record r;
      r.knob = "backend";
      r.setting = eval::vtk_mapper_name(m);
      r.method = "vtk";
      r.field = field_;
      double best = INFINITY;
      for (int rep = 0; rep < repeat(); ++rep) best = std::min(best, unwrap(eval::run_vtk_frames(vti, field_, size, m, true, a_.quick ? 3 : 10)));
      r.frame_ms = best;
      r.note = std::string(m == eval::VtkMapper::cpu ? "vtkFixedPointVolumeRayCastMapper" : "vtkOpenGLGPUVolumeRayCastMapper") + " (VTK 9, python3-vtk9), " + std::to_string(size) + "x" + std::to_string(size) +
               " px, its own camera, the vortex TF over the 0.5-99.5 percentiles, tvz's sample distance, lit";
      out.push_back(r);
    }
  }

  // The compressed-byte budget of a reduction q: every visible block at full resolution / q.
  static uint64_t budget_for(uint64_t full_bytes, double q) {
    return std::max<uint64_t>(1, static_cast<uint64_t>(static_cast<double>(full_bytes) / q));
  }
  // The compressed bytes of every block visible under `s` at full resolution (a planned frame).
  static uint64_t full_bytes(archive::ArchiveReader& rd, const ArchiveInfo& info, size_t step, const FrameSettings& s) {
    FrameReport plan_rep;
    (void)unwrap(playback::plan_frame(rd, info, step, s, plan_rep));
    return plan_rep.full_bytes;
  }
  static void apply_budget(archive::ArchiveReader& rd, const ArchiveInfo& info, size_t step, double q, FrameSettings& s) {
    s.budget_bytes = budget_for(full_bytes(rd, info, step, s), q);
  }

  // Half the smallest spacing: what FrameSettings::step = 0 means, made explicit so the step
  // knob can scale it.
  static double default_step(const ArchiveInfo& info) {
    return 0.5 * std::min({info.grid.spacing[0], info.grid.spacing[1], info.grid.spacing[2]});
  }

  const EvalArgs& a_;
  const GlobalOptions& g_;
  std::string field_;
  bool archive_mode_;
  std::vector<size_t> steps_;
  size_t all_steps_ = 0;
  int width_, height_;
  fs::path dir_;
  std::map<std::string, Converted> converted_;
  formats::Grid grid_;
  std::vector<std::vector<float>> features_;
  double lo_ = 0, hi_ = 0;
  std::vector<formats::ImageRGBA> reference_;
  std::optional<render::TransferFunction> reference_tf_;  // the reference frames' TF, used for every setting
  std::vector<std::string>* notes_ = nullptr;
};

// --- outputs ---------------------------------------------------------------------------------

std::vector<const Record*> select(const std::vector<Record>& rs, const std::string& knob, const std::string& field, const std::string& method) {
  std::vector<const Record*> out;
  for (const auto& r : rs)
    if (r.knob == knob && r.field == field && r.method == method) out.push_back(&r);
  return out;
}

struct PlotFile {
  std::string file, caption;
};

std::vector<PlotFile> write_plots(const std::vector<Record>& rs, const std::vector<std::string>& fields, const fs::path& dir) {
  std::vector<PlotFile> files;
  auto write = [&](const std::string& name, const eval::Plot& p, const std::string& caption) {
    std::ofstream(dir / name) << eval::plot_svg(p);
    files.push_back({name, caption});
  };
  for (const auto& field : fields) {
    // Rate against error: the error knob, tvz and the peers.
    eval::Plot rate{"Rate vs max error: " + field, "bits per voxel", "max |error| over every voxel", false, true, {}, {}};
    for (const char* m : {"tvz", "zfp", "sz3"}) {
      eval::PlotSeries s{m, {}, {}, true};
      for (const Record* r : select(rs, "error", field, m))
        if (r->bits_per_voxel && r->max_error) {
          s.points.push_back({*r->bits_per_voxel, *r->max_error});
          s.labels.push_back(std::string(m) == "tvz" ? r->setting : "");  // the peers' points sit at the same settings
        }
      if (!s.points.empty()) rate.series.push_back(s);
    }
    if (!rate.series.empty()) write("rate_error_" + field + ".svg", rate, "bits per voxel against the max error, tvz beside zfp and SZ3 at the same absolute bound");

    // Image error against frame time, every rendered point, Pareto front marked.
    eval::Plot cost{"Image error vs frame time: " + field, "frame ms (fastest of the runs)", "mean image dE*uv", true, false, {}, {}};
    std::vector<std::array<double, 2>> all;
    std::map<std::string, eval::PlotSeries> by_knob;
    for (const auto& r : rs)
      if (r.field == field && r.method == "tvz" && r.frame_ms && r.delta_e_mean) {
        auto& s = by_knob[r.knob];
        s.name = r.knob;
        s.line = false;
        s.points.push_back({*r.frame_ms, *r.delta_e_mean});
        s.labels.push_back(r.knob + " " + r.setting);
        all.push_back({*r.frame_ms, *r.delta_e_mean});
      }
    const auto front = eval::pareto_front(all);
    for (size_t i : front) cost.pareto.push_back(all[i]);
    // Only the front's points are labelled: the others crowd near the default setting.
    for (auto& [k, s] : by_knob) {
      for (size_t i = 0; i < s.points.size(); ++i)
        if (std::find(cost.pareto.begin(), cost.pareto.end(), s.points[i]) == cost.pareto.end()) s.labels[i].clear();
      cost.series.push_back(s);
    }
    if (!all.empty()) write("error_ms_" + field + ".svg", cost, "mean image dE against frame time for every rendered setting; rings: the Pareto front");

    // ΔE against the LOD budget.
    eval::Plot budget{"Image error vs LOD budget: " + field, "reduction (full-resolution bytes / loaded bytes)", "image dE*uv", false, false, {}, {}};
    eval::PlotSeries mean{"mean", {}, {}, true}, p99{"99th percentile", {}, {}, true};
    for (const Record* r : select(rs, "budget", field, "tvz"))
      if (r->reduction && r->delta_e_mean) {
        mean.points.push_back({*r->reduction, *r->delta_e_mean}), mean.labels.push_back(r->setting);
        p99.points.push_back({*r->reduction, *r->delta_e_p99});
      }
    if (!mean.points.empty()) {
      budget.series = {mean, p99};
      write("delta_e_budget_" + field + ".svg", budget, "image dE against the reduction the LOD budget asked for");
    }

    // τt against bytes per frame.
    eval::Plot tau{"Temporal tolerance vs bytes per frame: " + field, "tau-t (relative to the field's range)", "bytes per frame", false, false, {}, {}};
    eval::PlotSeries loaded{"loaded", {}, {}, true}, read{"read from the file", {}, {}, true};
    for (const Record* r : select(rs, "tau-t", field, "tvz"))
      if (r->bytes_loaded) {
        const double t = std::stod(r->setting);
        loaded.points.push_back({t, *r->bytes_loaded});
        if (r->bytes_read) read.points.push_back({t, *r->bytes_read});
      }
    if (!loaded.points.empty()) {
      tau.series = {loaded, read};
      write("tau_t_bytes_" + field + ".svg", tau, "compressed bytes a frame loads and reads against tau-t (mean over the frames)");
    }
  }
  return files;
}

void write_index(const fs::path& dir, const std::vector<Record>& rs, const std::vector<PlotFile>& plots, const nlohmann::json& machine,
                 const std::vector<std::string>& notes, const std::string& command) {
  std::ofstream h(dir / "index.html");
  h << "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>tvz eval</title>\n"
       "<style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;font-size:12px}"
       "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}td.t{text-align:left}img{margin:8px;border:1px solid #eee}</style>"
       "</head><body>\n<h1>tvz eval</h1>\n<p><code>"
    << eval::xml_escape(command) << "</code></p>\n<p>Measured on " << eval::xml_escape(machine.value("cpu", std::string("?"))) << ", "
    << machine.value("threads", 0u) << " threads";
  if (machine.contains("gl_renderer") && machine["gl_renderer"].is_string())
    h << ", GL renderer " << eval::xml_escape(machine["gl_renderer"].get<std::string>());
  h << ", " << eval::xml_escape(machine.value("date", std::string())) << ".</p>\n";
  for (const auto& p : plots) h << "<figure style=\"display:inline-block\"><img src=\"" << p.file << "\"><figcaption>" << eval::xml_escape(p.caption) << "</figcaption></figure>\n";
  if (!notes.empty()) {
    h << "<ul>\n";
    for (const auto& n : notes) h << "<li>" << eval::xml_escape(n) << "</li>\n";
    h << "</ul>\n";
  }
  h << "<table>\n<tr><th>knob</th><th>setting</th><th>method</th><th>field</th>";
  for (const auto& n : eval::figure_names()) h << "<th>" << n << "</th>";
  h << "<th>note</th></tr>\n";
  for (const auto& r : rs) {
    h << "<tr><td class=\"t\">" << eval::xml_escape(r.knob) << "</td><td class=\"t\">" << eval::xml_escape(r.setting) << "</td><td class=\"t\">"
      << r.method << "</td><td class=\"t\">" << eval::xml_escape(r.field) << "</td>";
    for (const auto& f : eval::figures(r)) h << "<td>" << eval::format_figure(f) << "</td>";
    h << "<td class=\"t\">" << eval::xml_escape(r.note) << "</td></tr>\n";
  }
  h << "</table>\n<p>Every figure is measured: sizes from the files, errors over every voxel of every evaluated step against the float "
       "features recomputed from the input, image dE*uv (CIE76 in CIELUV) against a full-resolution render of the lossless archive (of the "
       "archive itself when tvz eval was given an archive), times the fastest of the runs. tvz encode_ms is the whole tvz convert (features, "
       "resampling, quantization, coding, writing, all cores); the peers' encode_ms and decode_ms are the compressor alone on the float "
       "features, single thread. eval.json and eval.csv hold the same records.</p>\n</body></html>\n";
}

void run_eval(EvalArgs a, const GlobalOptions& g, const std::string& command) {
  if (a.repeat < 1 || a.repeat > 100) throw InputError("--repeat " + std::to_string(a.repeat) + ": expected 1..100");
  if (!fs::exists(a.input)) throw InputError(a.input + ": no such file");
  const bool archive_mode = is_archive(a.input);
  const auto size = parse_image_size(a.size);
  (void)parse_background(a.background);
  if (!is_view_preset(a.view) && !fs::exists(a.view))
    throw InputError("--view " + a.view + ": neither a preset (" + view_preset_names() + ") nor a camera file");

  // Knobs.
  std::vector<std::string> knobs;
  if (a.knobs.empty()) {
    if (!archive_mode) knobs = kCodecKnobs;
    knobs.insert(knobs.end(), kRenderKnobs.begin(), kRenderKnobs.end());
  } else {
    for (const auto& k : split_list(a.knobs)) {
      if (std::find(kCodecKnobs.begin(), kCodecKnobs.end(), k) == kCodecKnobs.end() &&
          std::find(kRenderKnobs.begin(), kRenderKnobs.end(), k) == kRenderKnobs.end())
        throw InputError("--knobs: unknown knob \"" + k + "\"; knobs: error, bits, block, temporal, bitstream, tau-t, tau-s, budget, step, interp, light, backend");
      if (std::find(knobs.begin(), knobs.end(), k) == knobs.end()) knobs.push_back(k);
    }
  }

  // Fields and steps.
  std::vector<std::string> fields = split_list(a.fields);
  std::vector<size_t> steps;
  if (archive_mode) {
    auto reader = unwrap(archive::ArchiveReader::open(a.input));
    const auto info = read_archive_info(*reader, a.input);
    if (fields.empty()) fields = {info.fields.at(0).name};
    steps = parse_step_list(a.steps, info.times.size(), a.input, "--steps");
  } else {
    if (fields.empty()) fields = {ConvertOptions{}.fields};
    auto ds = open_input(a.input);
    steps = parse_step_list(a.steps, ds->step_count(), a.input, "--steps");
    for (const auto& f : fields) (void)unwrap(preprocess::parse_feature(f));
  }
  fs::create_directories(a.out);

  const nlohmann::json machine = machine_json(true);
  std::vector<Record> records;
  std::vector<std::string> notes;
  const auto t0 = std::chrono::steady_clock::now();
  for (const auto& f : fields) {
    FieldEval fe(a, g, f, archive_mode, steps, size[0], size[1]);
    fe.run(knobs, records, notes);
  }
  for (const auto& n : notes)
    if (!g.quiet) std::fprintf(stderr, "tvz eval: %s\n", n.c_str());

  const fs::path dir(a.out);
  nlohmann::json j;
  j["tvz_eval"] = 1;
  j["command"] = command;
  j["input"] = a.input;
  j["machine"] = machine;
  j["notes"] = notes;
  j["steps"] = steps;
  j["seconds"] = ms_since(t0) / 1000;
  j["records"] = nlohmann::json::array();
  for (const auto& r : records) j["records"].push_back(eval::record_json(r));
  std::ofstream(dir / "eval.json") << j.dump(2) << "\n";
  std::ofstream(dir / "eval.csv") << eval::records_csv(records);
  const auto plots = write_plots(records, fields, dir);
  write_index(dir, records, plots, machine, notes, command);

  std::printf("tvz eval %s: %zu records, %zu steps, on %s (%u threads)%s\n\n", a.input.c_str(), records.size(), steps.size(),
              machine.value("cpu", std::string("?")).c_str(), machine.value("threads", 0u),
              machine.contains("gl_renderer") && machine["gl_renderer"].is_string()
                  ? (", GL " + machine["gl_renderer"].get<std::string>()).c_str()
                  : "");
  std::printf("%s\n", eval::records_table(records).c_str());
  std::printf("tvz encode_ms is the whole tvz convert (features, resampling, quantization, coding, writing; all cores) and decode_ms\n"
              "the CPU decode of every evaluated step (all cores); zfp and SZ3 compress the float features alone, single thread.\n"
              "Errors are over every voxel against the float features; dE against the reference render (%s).\n\n",
              archive_mode ? "this archive at full resolution" : "the lossless archive at full resolution");
  std::printf("wrote %s, %s, %s and %zu plots\n", (dir / "eval.json").c_str(), (dir / "eval.csv").c_str(), (dir / "index.html").c_str(),
              plots.size());
}

}  // namespace

void add_eval_command(CLI::App& app, GlobalOptions& g) {
  auto* cmd = app.add_subcommand(
      "eval",
      "What accuracy costs: sweep each knob (codec error, sample bits, block size, temporal layout, bitstream version, tau-t, tau-s, LOD budget, step, "
      "interpolation, lighting, backend) with the others at their defaults, and measure bytes, voxel errors, image dE against a "
      "lossless full-resolution reference and milliseconds per stage, beside zfp and SZ3; writes eval.json, eval.csv, SVG plots and "
      "index.html");
  auto a = std::make_shared<EvalArgs>();
  cmd->add_option("INPUT", a->input, "Input series (any format tvz convert reads: every knob) or a .tvz archive (the rendering knobs)")->required();
  cmd->add_option("-o,--out", a->out, "Folder for eval.json, eval.csv, the plots, index.html and the archives converted")->required();
  cmd->add_option("--fields", a->fields,
                  "Comma-separated fields to evaluate, each on its own (input: features as tvz convert --fields takes them, default "
                  "lambda2; archive: its field names, default the first)");
  cmd->add_option("--steps", a->steps, "Steps to evaluate: all, T or an inclusive range A:B")->capture_default_str();
  cmd->add_option("--knobs", a->knobs,
                  "Comma-separated knobs to sweep (default: all that apply): error, bits, block, temporal, bitstream (input only), tau-t, tau-s, budget, "
                  "step, interp, light, backend");
  cmd->add_option("--size", a->size, "Image size WxH of the rendered frames")->capture_default_str();
  cmd->add_option("--view", a->view, "View preset (" + view_preset_names() + ") or camera file, as tvz render takes it")->capture_default_str();
  cmd->add_option("--tf", a->tf, "FIELD=PRESET|FILE for a field's transfer function, as tvz render takes it (default: the field's preset)");
  cmd->add_option("--background", a->background, "Background the images are compared over (as tvz render --background)")->capture_default_str();
  cmd->add_option("--repeat", a->repeat, "Timings are the fastest of N runs (converts, decodes, frames)")->capture_default_str();
  cmd->add_flag("--quick", a->quick, "Fewer settings per knob, the first 3 steps rendered, one run each: a first look in about a minute");
  cmd->callback([a, &g, cmd] {
    std::string command = "tvz eval " + a->input + " -o " + a->out;
    for (const auto* opt : cmd->get_options())
      if (opt->count() > 0 && !opt->get_lnames().empty() && opt->get_lnames()[0] != "out" && opt->get_name() != "INPUT")
        command += " --" + opt->get_lnames()[0] + (opt->get_expected_max() == 0 ? "" : " " + opt->as<std::string>());
    run_eval(*a, g, command);
  });
}

}  // namespace tvz::cli
