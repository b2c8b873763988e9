#include "eval/record.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace tvz::eval {

const std::vector<std::string>& figure_names() {
  static const std::vector<std::string> names = {
      "bytes",        "bits_per_voxel", "ratio",      "max_error",  "rmse",      "psnr",      "delta_e_mean", "delta_e_p99",
      "encode_ms",    "decode_ms",      "decode_gpu_ms", "frame_ms", "lod_ms",   "load_ms",   "render_ms",    "bytes_read",
      "bytes_loaded", "bytes_uploaded", "reduction"};
  return names;
}

std::vector<Figure> figures(const Record& r) {
  return {r.bytes,     r.bits_per_voxel, r.ratio,         r.max_error, r.rmse,   r.psnr,    r.delta_e_mean,
          r.delta_e_p99, r.encode_ms,    r.decode_ms,     r.decode_gpu_ms, r.frame_ms, r.lod_ms, r.load_ms,
          r.render_ms, r.bytes_read,     r.bytes_loaded,  r.bytes_uploaded, r.reduction};
}

nlohmann::json record_json(const Record& r) {
  nlohmann::json j{{"knob", r.knob}, {"setting", r.setting}, {"method", r.method}, {"field", r.field}};
  const auto& names = figure_names();
  const auto values = figures(r);
  for (size_t i = 0; i < names.size(); ++i) {
    // JSON has no infinity: an exact match's PSNR is written as null with a note, never as a
    // made-up number.
    if (values[i] && std::isfinite(*values[i])) j[names[i]] = *values[i];
    else j[names[i]] = nullptr;
  }
  std::string note = r.note;
  if (r.psnr && std::isinf(*r.psnr)) note += std::string(note.empty() ? "" : "; ") + "psnr infinite (exact)";
  j["note"] = note;
  j["command"] = r.command.empty() ? nlohmann::json(nullptr) : nlohmann::json(r.command);
  return j;
}

namespace {
std::string csv_text(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}
}  // namespace

std::string records_csv(const std::vector<Record>& records) {
  std::string s = "knob,setting,method,field";
  for (const auto& n : figure_names()) s += "," + n;
  s += ",note,command\n";
  for (const auto& r : records) {
    s += csv_text(r.knob) + "," + csv_text(r.setting) + "," + csv_text(r.method) + "," + csv_text(r.field);
    for (const auto& f : figures(r)) {
      s += ",";
      if (f) {
        char buf[40];
        std::snprintf(buf, sizeof buf, "%.9g", *f);
        s += buf;
      }
    }
    s += "," + csv_text(r.note) + "," + csv_text(r.command) + "\n";
  }
  return s;
}

std::string format_figure(const Figure& f, int significant) {
  if (!f) return "-";
  if (std::isinf(*f)) return *f > 0 ? "inf" : "-inf";
  char buf[40];
  // Counts and sizes as integers (84524, not 8.452e+04); small figures with significant digits.
  if (std::abs(*f) >= 1e4 && std::abs(*f) < 1e15) std::snprintf(buf, sizeof buf, "%.0f", *f);
  else std::snprintf(buf, sizeof buf, "%.*g", significant, *f);
  return buf;
}

namespace {
// One table over the records that fill any of `group`'s figures, with the columns some record fills.
std::string group_table(const std::vector<Record>& records, const std::vector<std::string>& group, const std::string& title) {
  const auto& names = figure_names();
  std::vector<size_t> in_group;
  for (size_t c = 0; c < names.size(); ++c)
    if (std::find(group.begin(), group.end(), names[c]) != group.end()) in_group.push_back(c);
  std::vector<const Record*> rows;
  for (const auto& r : records) {
    const auto v = figures(r);
    if (std::any_of(in_group.begin(), in_group.end(), [&](size_t c) { return v[c].has_value(); })) rows.push_back(&r);
  }
  if (rows.empty()) return "";
  std::vector<size_t> cols;
  for (size_t c : in_group)
    if (std::any_of(rows.begin(), rows.end(), [&](const Record* r) { return figures(*r)[c].has_value(); })) cols.push_back(c);
  size_t wk = 4, ws = 7, wm = 6, wf = 5;
  for (const Record* r : rows) {
    wk = std::max(wk, r->knob.size());
    ws = std::max(ws, r->setting.size());
    wm = std::max(wm, r->method.size());
    wf = std::max(wf, r->field.size());
  }
  auto pad = [](const std::string& t, size_t w, bool right) {
    return t.size() >= w ? t : (right ? std::string(w - t.size(), ' ') + t : t + std::string(w - t.size(), ' '));
  };
  std::vector<size_t> wc;
  for (size_t c : cols) {
    size_t w = names[c].size();
    for (const Record* r : rows) w = std::max(w, format_figure(figures(*r)[c]).size());
    wc.push_back(w);
  }
  std::string s = title + "\n" + pad("knob", wk, false) + "  " + pad("setting", ws, false) + "  " + pad("method", wm, false) + "  " +
                  pad("field", wf, false);
  for (size_t i = 0; i < cols.size(); ++i) s += "  " + pad(names[cols[i]], wc[i], true);
  s += "\n";
  std::string last_knob;
  for (const Record* r : rows) {
    if (!last_knob.empty() && r->knob != last_knob) s += "\n";
    last_knob = r->knob;
    const auto v = figures(*r);
    s += pad(r->knob, wk, false) + "  " + pad(r->setting, ws, false) + "  " + pad(r->method, wm, false) + "  " + pad(r->field, wf, false);
    for (size_t i = 0; i < cols.size(); ++i) s += "  " + pad(format_figure(v[cols[i]]), wc[i], true);
    if (!r->note.empty()) s += "  " + r->note;
    s += "\n";
  }
  return s;
}
}  // namespace

std::string records_table(const std::vector<Record>& records) {
  std::string a = group_table(records, {"bytes", "bits_per_voxel", "ratio", "max_error", "rmse", "psnr", "encode_ms", "decode_ms"},
                              "size and accuracy (bytes of every evaluated step; errors over every voxel; ms: whole series)");
  std::string b = group_table(records,
                              {"delta_e_mean", "delta_e_p99", "frame_ms", "lod_ms", "load_ms", "render_ms", "decode_gpu_ms", "bytes_read",
                               "bytes_loaded", "bytes_uploaded", "reduction"},
                              "frames (image dE against the reference render; ms and bytes: mean per frame)");
  return a + (a.empty() || b.empty() ? "" : "\n") + b;
}

}  // namespace tvz::eval
