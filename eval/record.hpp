#pragma once
// One measured point of tvz eval and its outputs: eval.json (a list of records), eval.csv, the
// stdout table. Every figure is optional: null (JSON), empty (CSV) or "-" (table) where it does
// not apply (a peer has no frame time, an archive has no float input to take errors against).
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

namespace tvz::eval {

using Figure = std::optional<double>;

struct Record {
  std::string knob;     // "error", "bits", "block", "temporal", "tau-t", "tau-s", "budget", "step", "interp", "light", "backend"
  std::string setting;  // as a user writes it on the command line: "1e-3r", "lossless", "16", "4.4", "adaptive", "gpu"
  std::string method = "tvz";  // "tvz", or the peer measured beside it ("zfp", "sz3")
  std::string field;           // the field the figures are about
  Figure bytes, bits_per_voxel, ratio;  // size: archive (tvz) or compressed stream (peers), every evaluated step
  Figure max_error, rmse, psnr;         // every voxel of every evaluated step against the float feature
  Figure delta_e_mean, delta_e_p99;     // image ΔE*uv against the reference render, pixels of every frame pooled
  Figure encode_ms, decode_ms, decode_gpu_ms;  // whole series; min over --repeat
  Figure frame_ms, lod_ms, load_ms, render_ms;  // per frame, mean over the frames, min over --repeat
  Figure bytes_read, bytes_loaded, bytes_uploaded;  // per frame, mean over the frames
  Figure reduction;                             // full-resolution bytes / loaded bytes
  std::string note;                             // what a reader must know about this point
  // The tvz convert command that writes this point's archive, byte for byte (empty where the
  // point converts nothing: peers, rendering knobs).
  std::string command;
};

// Names of the figures, in output order (the JSON keys and CSV columns after knob, setting,
// method, field).
const std::vector<std::string>& figure_names();
// The figures of `r` in figure_names() order.
std::vector<Figure> figures(const Record& r);

nlohmann::json record_json(const Record& r);
// "knob,setting,method,field,<figures>,note,command" with a header line; text fields quoted per RFC 4180.
std::string records_csv(const std::vector<Record>& records);
// Two fixed-width tables, size and accuracy, then frames: each over the records that have its
// figures, with the columns some record fills, rows grouped by knob, notes at the line ends.
std::string records_table(const std::vector<Record>& records);
// Significant-digit formatting of a figure for tables ("-" when absent, "inf" for +inf).
std::string format_figure(const Figure& f, int significant = 4);

}  // namespace tvz::eval
