#include "cli/render_setup.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <sstream>

#include "cli/common.hpp"
#include "archive/tsp.hpp"
#include "render/vec3.hpp"

namespace tvz::cli {

namespace {

using Vec3 = std::array<double, 3>;

using render::to_array;
using render::to_glm;

// a / |a|, each component divided by the length (the fitted cameras' eye and up, bit for bit as
// they have always been; glm::normalize multiplies by 1 / |a|).
glm::dvec3 unit(const glm::dvec3& a) { return a / glm::length(a); }

// Whole-number parse with no sign, no trailing characters, bounded.
bool parse_dim(const std::string& s, int* out) {
  if (s.empty() || s.size() > 6) return false;
  int v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + (c - '0');
  }
  *out = v;
  return true;
}

}  // namespace

std::array<int, 2> parse_image_size(const std::string& text, const std::string& option) {
  const size_t sep = text.find_first_of("x,X");
  int w = 0, h = 0;
  if (sep == std::string::npos || !parse_dim(text.substr(0, sep), &w) || !parse_dim(text.substr(sep + 1), &h))
    throw InputError(option + " \"" + text + "\": expected WIDTHxHEIGHT in pixels, e.g. 640x360");
  constexpr int kMaxSide = 16384;
  if (w < 1 || h < 1 || w > kMaxSide || h > kMaxSide)
    throw InputError(option + " \"" + text + "\": width and height must lie in 1.." + std::to_string(kMaxSide));
  if (static_cast<int64_t>(w) * h > render::kMaxImagePixels)
    throw InputError(option + " \"" + text + "\": more than " + std::to_string(render::kMaxImagePixels) + " pixels");
  return {w, h};
}

// ---------------------------------------------------------------------------------------------
// Views

bool is_view_preset(const std::string& view) { return view == "front" || view == "top" || view == "diagonal"; }
std::string view_preset_names() { return "front, top, diagonal"; }

render::Camera fit_camera(const Vec3& dir, const Vec3& up, render::Projection projection, double fov_degrees, const Vec3& lo,
                          const Vec3& hi, int width, int height) {
  // Fits the eight corners of the box into the view: for each corner p (relative to the centre)
  // with screen coordinates x = p·r, y = p·u and depth D + p·f, the smallest distance D with
  // |y| ≤ t·depth and |x| ≤ t·aspect·depth, t = tan(fov/2); orthographic: the smallest height.
  constexpr double kMargin = 1.06;
  const glm::dvec3 f = unit(to_glm(dir));
  const glm::dvec3 r = unit(glm::cross(f, to_glm(up)));
  const glm::dvec3 u = glm::cross(r, f);
  const double aspect = height > 0 ? static_cast<double>(width) / height : 1.0;
  const glm::dvec3 c = 0.5 * (to_glm(lo) + to_glm(hi));
  double radius = 0, half_h = 0, distance = 0;
  const double t = std::tan(fov_degrees * (std::numbers::pi / 360.0));
  for (int i = 0; i < 8; ++i) {
    const glm::dvec3 p = glm::dvec3(i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]) - c;
    const double x = std::abs(glm::dot(p, r)), y = std::abs(glm::dot(p, u)), z = glm::dot(p, f);
    radius = std::max(radius, glm::length(p));
    half_h = std::max({half_h, y, x / aspect});
    distance = std::max(distance, kMargin * std::max(y / t, x / (t * aspect)) - z);
  }
  if (!(radius > 0)) radius = half_h = 1;  // a single voxel: a box of no extent
  render::Camera cam;
  cam.projection = projection;
  cam.target = to_array(c);
  cam.up = to_array(u);
  cam.fov_y_degrees = fov_degrees;
  cam.width = width;
  cam.height = height;
  if (projection == render::Projection::perspective) {
    distance = std::max(distance, 1.5 * radius);
  } else {
    cam.ortho_height = 2 * kMargin * half_h;
    distance = 2 * radius + 1;  // in front of the box; orthographic rays do not care how far
  }
  cam.eye = to_array(c - distance * f);
  return cam;
}

render::Camera make_camera(const ViewRequest& request, const Vec3& lo, const Vec3& hi, int width, int height) {
  if (!is_view_preset(request.view)) {
    if (request.projection_given || request.fov_given)
      throw InputError("--view " + request.view + ": --projection and --fov apply to the preset views (" + view_preset_names() +
                       "); a camera file sets them itself");
    return load_camera_file(request.view, width, height);
  }
  if (!(request.fov_degrees > 0 && request.fov_degrees < 180))
    throw InputError("--fov " + format_double(request.fov_degrees) + ": expected degrees in (0, 180)");
  Vec3 dir, up{0, 1, 0};
  if (request.view == "front") {
    dir = {0, 0, -1};
  } else if (request.view == "top") {
    dir = {0, -1, 0};
    up = {0, 0, -1};
  } else {
    dir = {0.6, -0.7, -1.0};
  }
  return fit_camera(dir, up, request.projection, request.fov_degrees, lo, hi, width, height);
}

namespace {
// The JSON document in `path` (its size already checked by the caller); InputErrors name
// `where` (the option and file) and `what` ("camera file").
nlohmann::json parse_json_file(const std::string& path, const std::string& where, const std::string& what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(where + ": cannot open the " + what);
  std::stringstream ss;
  ss << in.rdbuf();
  try {
    return nlohmann::json::parse(ss.str());
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path + ": " + what + " is not valid JSON: " + e.what());
  }
}
}  // namespace

render::Camera load_camera_file(const std::string& path, int width, int height) {
  const std::string where = "--view " + path;
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) {
    if (!std::filesystem::exists(path))
      throw InputError(where + ": no such file, and not a preset view (" + view_preset_names() + ")");
    throw InputError(where + ": cannot read the camera file: " + ec.message());
  }
  if (size > (1u << 20)) throw InputError(where + ": camera file is larger than 1 MB");
  const nlohmann::json j = parse_json_file(path, where, "camera file");
  return camera_from_json(j, path, "", width, height);
}

render::Camera camera_from_json(const nlohmann::json& j, const std::string& path, const std::string& prefix, int width, int height) {
  const std::string what = prefix.empty() ? "camera file" : "key \"" + prefix.substr(0, prefix.size() - 1) + "\"";
  if (!j.is_object()) throw InputError(path + ": " + what + " must hold a JSON object");
  static const char* kKeys[] = {"eye", "target", "up", "projection", "fov", "ortho_height"};
  for (const auto& item : j.items()) {
    const std::string key = item.key();
    if (std::find_if(std::begin(kKeys), std::end(kKeys), [&](const char* k) { return key == k; }) == std::end(kKeys))
      throw InputError(path + ": unknown key \"" + prefix + key + "\" in the " + what + " (keys: eye, target, up, projection, fov, ortho_height)");
  }
  auto number = [&](const nlohmann::json& v, const std::string& key) {
    if (!v.is_number()) throw InputError(path + ": key \"" + prefix + key + "\" must be a number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) throw InputError(path + ": key \"" + prefix + key + "\" is not a finite number");
    return d;
  };
  auto vec3 = [&](const std::string& key) {
    const auto& v = j.at(key);
    if (!v.is_array() || v.size() != 3) throw InputError(path + ": key \"" + prefix + key + "\" must be an array of 3 numbers");
    Vec3 out;
    for (size_t i = 0; i < 3; ++i) out[i] = number(v[i], key + "[" + std::to_string(i) + "]");
    return out;
  };
  render::Camera cam;
  cam.width = width;
  cam.height = height;
  for (const char* key : {"eye", "target"})
    if (!j.contains(key)) throw InputError(path + ": " + what + " lacks the required key \"" + prefix + std::string(key) + "\"");
  cam.eye = vec3("eye");
  cam.target = vec3("target");
  if (j.contains("up")) cam.up = vec3("up");
  if (j.contains("projection")) {
    const auto& p = j.at("projection");
    if (!p.is_string() || (p != "perspective" && p != "orthographic"))
      throw InputError(path + ": key \"" + prefix + "projection\" must be \"perspective\" or \"orthographic\"");
    cam.projection = p == "perspective" ? render::Projection::perspective : render::Projection::orthographic;
  }
  if (cam.projection == render::Projection::perspective) {
    if (j.contains("ortho_height")) throw InputError(path + ": key \"" + prefix + "ortho_height\" applies to orthographic cameras only");
    if (j.contains("fov")) cam.fov_y_degrees = number(j.at("fov"), "fov");
    if (!(cam.fov_y_degrees > 0 && cam.fov_y_degrees < 180)) throw InputError(path + ": key \"" + prefix + "fov\" must lie in (0, 180) degrees");
  } else {
    if (j.contains("fov")) throw InputError(path + ": key \"" + prefix + "fov\" applies to perspective cameras only");
    if (!j.contains("ortho_height")) throw InputError(path + ": an orthographic camera needs the key \"" + prefix + "ortho_height\"");
    cam.ortho_height = number(j.at("ortho_height"), "ortho_height");
    if (!(cam.ortho_height > 0)) throw InputError(path + ": key \"" + prefix + "ortho_height\" must be > 0");
  }
  const glm::dvec3 f = to_glm(cam.target) - to_glm(cam.eye), up = to_glm(cam.up);
  if (!(glm::dot(f, f) > 0)) throw InputError(path + ": keys \"" + prefix + "eye\" and \"" + prefix + "target\" coincide");
  if (!(glm::dot(up, up) > 0) || glm::length(glm::cross(unit(f), unit(up))) < 1e-9)
    throw InputError(path + ": key \"" + prefix + "up\" is zero or parallel to the view direction (target - eye)");
  if (auto s = render::validate_camera(cam); !s.ok()) throw InputError(path + ": " + s.message());
  return cam;
}

// ---------------------------------------------------------------------------------------------
// Fields and transfer functions

std::string default_preset_for(const std::string& name, const std::string& source) {
  return render::default_preset(render::field_kind(source, name));
}

std::string tf_help() {
  return "FIELD=PRESET, FIELD=FILE.json or FIELD=FILE.json:own-range, once per visible field (at most two). Presets are placed "
         "with the field's statistics from the archive: " + render::preset_help() +
         ". Files: tvz TF JSON (in the field's own values, see README) or a ParaView colour map (RGBPoints, opacity Points), "
         "stretched over the field's data range as ParaView applies a preset; :own-range keeps the map's own values. Default: "
         "the first field with the preset of its kind (lambda2, q -> vortex; udist -> disturbance; vorticity, speed -> their "
         "own; others grey)";
}

namespace {
// Each warning once per process (tvz view builds its frame settings again on a reload).
void warn_once(const std::string& message) {
  static std::vector<std::string> said;
  if (std::find(said.begin(), said.end(), message) != said.end()) return;
  said.push_back(message);
  std::fprintf(stderr, "warning: %s\n", message.c_str());
}
}  // namespace

std::vector<FieldChoice> parse_field_choices(const std::vector<std::string>& specs, const ArchiveInfo& info, const std::string& archive,
                                             const archive::ArchiveReader& reader) {
  auto field_names = [&] {
    std::string names;
    for (const auto& f : info.fields) names += (names.empty() ? "" : ", ") + f.name;
    return names;
  };
  auto find_field = [&](const std::string& name) {
    for (size_t f = 0; f < info.fields.size(); ++f)
      if (info.fields[f].name == name) return static_cast<int>(f);
    return -1;
  };
  auto place = [&](FieldChoice& c) {
    const auto& af = info.fields[static_cast<size_t>(c.field)];
    const std::string where = "--tf " + c.name + "=" + c.tf_source;
    const auto stats = archive_field_statistics(reader, info, c.field);
    if (render::is_preset_name(c.tf_source)) {
      auto placed = render::place_preset(c.tf_source, render::field_kind(af.source, af.name), stats, c.name);
      if (!placed) throw InputError(where + ": " + placed.error().message);
      if (!placed->warning.empty()) warn_once(where + ": " + placed->warning);
      c.tf = std::move(placed->tf);
      return;
    }
    std::string file = c.tf_source;
    const std::string kOwn = ":own-range";
    const bool own_range = file.size() > kOwn.size() && file.compare(file.size() - kOwn.size(), kOwn.size(), kOwn) == 0 &&
                           !std::filesystem::exists(file);
    if (own_range) file.resize(file.size() - kOwn.size());
    if (!std::filesystem::exists(file))
      throw InputError(where + ": " + file + " is neither a preset (" + render::preset_names() +
                       ") nor an existing transfer function file");
    auto tf = render::read_transfer_function_file(file);
    if (!tf) throw InputError(where + ": " + tf.error().message);
    if (tf->format == render::TfFileFormat::paraview && !own_range) {
      // As ParaView applies a preset: the map's own range stretched over the field's data range.
      auto r = render::rescale(tf->tf, tf->lo, tf->hi, stats.min, stats.max);
      if (!r) throw InputError(where + ": " + file + ": " + r.error().message);
      c.tf = std::move(r).value();
      return;
    }
    if (tf->hi < stats.min || tf->lo > stats.max)
      warn_once(where + ": " + file + " covers [" + format_double(tf->lo) + ", " + format_double(tf->hi) + "], which does not overlap field \"" +
                c.name + "\"'s range [" + format_double(stats.min) + ", " + format_double(stats.max) + "]" +
                (tf->format == render::TfFileFormat::paraview ? "; drop :own-range to stretch the map over the field's range" : ""));
    c.tf = std::move(tf->tf);
  };
  std::vector<FieldChoice> out;
  if (specs.empty()) {
    FieldChoice c;
    c.field = 0;
    c.name = info.fields[0].name;
    c.tf_source = default_preset_for(c.name, info.fields[0].source);
    place(c);
    out.push_back(std::move(c));
    return out;
  }
  if (specs.size() > static_cast<size_t>(render::kMaxRenderFields))
    throw InputError("--tf given " + std::to_string(specs.size()) + " times: at most " + std::to_string(render::kMaxRenderFields) +
                     " fields can be rendered together");
  for (const auto& spec : specs) {
    const size_t eq = spec.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == spec.size())
      throw InputError("--tf \"" + spec + "\": expected FIELD=PRESET, FIELD=FILE.json or FIELD=FILE.json:own-range (presets: " +
                       render::preset_names() + ")");
    FieldChoice c;
    c.name = spec.substr(0, eq);
    c.tf_source = spec.substr(eq + 1);
    c.field = find_field(c.name);
    if (c.field < 0) throw InputError("--tf " + spec + ": " + archive + " has no field \"" + c.name + "\" (fields: " + field_names() + ")");
    for (const auto& o : out)
      if (o.field == c.field) throw InputError("--tf " + spec + ": field \"" + c.name + "\" is given twice");
    place(c);
    out.push_back(std::move(c));
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Backgrounds and images

void check_scene_options(const SceneOptions& o) {
  if (o.interp != "interblock" && o.interp != "nearest") throw InputError("--interp " + o.interp + ": expected interblock or nearest");
  if (o.light != "on" && o.light != "off") throw InputError("--light " + o.light + ": expected on or off");
  if (auto sl = render::parse_slices(o.slice); !sl) throw InputError("--slice " + o.slice + ": " + sl.error().message);
  if (o.projection != "perspective" && o.projection != "orthographic")
    throw InputError("--projection " + o.projection + ": expected perspective or orthographic");
  if (!(o.weight >= 0 && o.weight <= 1)) throw InputError("--weight " + format_double(o.weight) + ": expected a value in [0, 1]");
  if (!(std::isfinite(o.step) && o.step >= 0)) throw InputError("--step " + format_double(o.step) + ": expected world units > 0 (0: automatic)");
  if (!(std::isfinite(o.tau_t) && o.tau_t >= 0 && o.tau_t <= 1))
    throw InputError("--tau-t " + format_double(o.tau_t) + ": expected a temporal tolerance in [0, 1] (relative to each field's range)");
  if (!(std::isfinite(o.tau_s) && o.tau_s >= 0 && o.tau_s <= 1))
    throw InputError("--tau-s " + format_double(o.tau_s) + ": expected a spatial tolerance in [0, 1] (relative to each field's range)");
  if (o.budget_given && !(std::isfinite(o.budget_mb) && o.budget_mb >= 0 && o.budget_mb <= 1e9))
    throw InputError("--budget " + format_double(o.budget_mb) + ": expected megabytes (10^6 bytes) in [0, 1e9]");
  if (o.lod_select != "gain-per-byte" && o.lod_select != "seed")
    throw InputError("--lod-select " + o.lod_select + ": expected gain-per-byte or seed");
  if (o.gpu_memory_given && !(std::isfinite(o.gpu_memory_mb) && o.gpu_memory_mb > 0 && o.gpu_memory_mb <= 1e9))
    throw InputError("--gpu-memory-mb " + format_double(o.gpu_memory_mb) + ": expected megabytes (10^6 bytes) in (0, 1e9]");
}

ViewRequest view_request(const SceneOptions& o) {
  ViewRequest view;
  view.view = o.view;
  view.projection = o.projection == "orthographic" ? render::Projection::orthographic : render::Projection::perspective;
  view.fov_degrees = o.fov;
  view.projection_given = o.projection_given;
  view.fov_given = o.fov_given;
  return view;
}

void archive_box(const ArchiveInfo& info, std::array<double, 3>* lo, std::array<double, 3>* hi) {
  *lo = info.grid.origin;
  for (int ax = 0; ax < 3; ++ax) (*hi)[ax] = (*lo)[ax] + static_cast<double>(info.grid.dims[ax] - 1) * info.grid.spacing[ax];
}

FrameSettings make_frame_settings(const SceneOptions& o, const ArchiveInfo& info, const std::string& archive,
                                  const archive::ArchiveReader& reader, int width, int height) {
  FrameSettings s;
  if (o.tf.empty() && !o.state_fields.empty()) {
    if (o.state_fields.size() > static_cast<size_t>(render::kMaxRenderFields))
      throw InputError(o.state_path + ": key \"fields\" lists " + std::to_string(o.state_fields.size()) + " fields: at most " +
                       std::to_string(render::kMaxRenderFields) + " can be rendered together");
    for (size_t i = 0; i < o.state_fields.size(); ++i) {
      const auto& sf = o.state_fields[i];
      FieldChoice c;
      c.name = sf.name;
      c.tf_source = o.state_path;
      c.tf = sf.tf;
      c.field = -1;
      for (size_t f = 0; f < info.fields.size(); ++f)
        if (info.fields[f].name == sf.name) c.field = static_cast<int>(f);
      const std::string key = o.state_path + ": key \"fields[" + std::to_string(i) + "].name\"";
      if (c.field < 0) {
        std::string names;
        for (const auto& f : info.fields) names += (names.empty() ? "" : ", ") + f.name;
        throw InputError(key + ": " + archive + " has no field \"" + sf.name + "\" (fields: " + names + ")");
      }
      for (const auto& other : s.fields)
        if (other.field == c.field) throw InputError(key + ": field \"" + sf.name + "\" is given twice");
      s.fields.push_back(std::move(c));
    }
  } else {
    s.fields = parse_field_choices(o.tf, info, archive, reader);
  }
  s.weight = o.weight;
  s.budget_bytes = o.budget_given ? static_cast<uint64_t>(std::llround(o.budget_mb * 1e6)) : UINT64_MAX;
  s.lod_priority = o.lod_select == "seed" ? render::LodPriority::significance : render::LodPriority::gain_per_byte;
  s.lod_level1_free = o.lod_select != "seed";
  s.gpu_memory_bytes = o.gpu_memory_given ? static_cast<uint64_t>(std::llround(o.gpu_memory_mb * 1e6)) : UINT64_MAX;
  s.mode = o.interp == "nearest" ? render::SampleMode::nearest_block : render::SampleMode::interblock;
  s.step = o.step;
  s.light = o.light == "on";
  s.slices = render::parse_slices(o.slice).value();  // checked by check_scene_options
  s.adaptive_step = o.adaptive && !o.fixed_step;
  s.tau_t = o.tau_t;
  s.tau_s = o.tau_s;
  std::array<double, 3> lo, hi;
  archive_box(info, &lo, &hi);
  s.camera = scene_camera(o, lo, hi, width, height);
  return s;
}

render::Camera scene_camera(const SceneOptions& o, const std::array<double, 3>& lo, const std::array<double, 3>& hi, int width, int height) {
  if (!o.state_camera) return make_camera(view_request(o), lo, hi, width, height);
  render::Camera cam = *o.state_camera;
  cam.width = width;
  cam.height = height;
  return cam;
}

nlohmann::json camera_json(const render::Camera& cam) {
  const bool persp = cam.projection == render::Projection::perspective;
  nlohmann::json j = {{"eye", cam.eye}, {"target", cam.target}, {"up", cam.up}, {"projection", persp ? "perspective" : "orthographic"}};
  if (persp)
    j["fov"] = cam.fov_y_degrees;
  else
    j["ortho_height"] = cam.ortho_height;
  return j;
}

// ---------------------------------------------------------------------------------------------
// State files

StateFile load_state_file(const std::string& path) {
  const std::string where = "--state " + path;
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(path, ec);
  if (ec) throw InputError(where + ": " + (std::filesystem::exists(path) ? "cannot read the state file: " + ec.message() : "no such file"));
  if (bytes > (16u << 20)) throw InputError(where + ": state file is larger than 16 MB");
  nlohmann::json j = parse_json_file(path, where, "state file");
  if (!j.is_object()) throw InputError(path + ": a state file holds a JSON object with \"tvz_state\": " + std::to_string(kStateVersion));
  StateFile st;
  st.path = path;
  auto fail = [&](const std::string& key, const std::string& expected) -> InputError {
    return InputError(path + ": key \"" + key + "\" must be " + expected);
  };
  auto known = [&](const nlohmann::json& obj, std::initializer_list<const char*> keys, const std::string& prefix) {
    for (const auto& item : obj.items()) {
      bool ok = false;
      for (const char* k : keys) ok = ok || item.key() == k;
      if (ok) continue;
      std::string list;
      for (const char* k : keys) list += (list.empty() ? "" : ", ") + std::string(k);
      throw InputError(path + ": unknown key \"" + prefix + item.key() + "\" in the state file (keys" +
                       (prefix.empty() ? "" : " of \"" + prefix.substr(0, prefix.size() - 1) + "\"") + ": " + list + ")");
    }
  };
  auto number = [&](const nlohmann::json& obj, const std::string& key, const std::string& prefix, double lo, double hi,
                    const std::string& expected) -> std::optional<double> {
    if (!obj.contains(key)) return std::nullopt;
    const auto& v = obj.at(key);
    if (!v.is_number() || !std::isfinite(v.get<double>()) || !(v.get<double>() >= lo && v.get<double>() <= hi))
      throw fail(prefix + key, expected);
    return v.get<double>();
  };
  auto boolean = [&](const nlohmann::json& obj, const std::string& key, const std::string& prefix) -> std::optional<bool> {
    if (!obj.contains(key)) return std::nullopt;
    if (!obj.at(key).is_boolean()) throw fail(prefix + key, "true or false");
    return obj.at(key).get<bool>();
  };
  auto choice = [&](const std::string& key, std::initializer_list<const char*> values) -> std::optional<std::string> {
    if (!j.contains(key)) return std::nullopt;
    const auto& v = j.at(key);
    std::string list;
    for (const char* c : values) list += (list.empty() ? "\"" : " or \"") + std::string(c) + "\"";
    if (!v.is_string()) throw fail(key, list);
    for (const char* c : values)
      if (v.get<std::string>() == c) return v.get<std::string>();
    throw fail(key, list);
  };
  known(j, {"tvz_state", "archive", "size", "time", "background", "camera", "fields", "weight", "budget_mb", "step", "adaptive_step",
            "interp", "light", "slice", "tau_t", "tau_s", "viewer"},
        "");
  if (!j.contains("tvz_state")) throw InputError(path + ": not a tvz state file: the key \"tvz_state\" (the format version) is missing");
  if (!j.at("tvz_state").is_number_integer() || j.at("tvz_state").get<int64_t>() < 1) throw fail("tvz_state", "the format version 1");
  if (j.at("tvz_state").get<int64_t>() > kStateVersion)
    throw InputError(path + ": state file version " + std::to_string(j.at("tvz_state").get<int64_t>()) + " is newer than this tvz reads (" +
                     std::to_string(kStateVersion) + ")");
  if (j.contains("archive") && !j.at("archive").is_string()) throw fail("archive", "a string (the archive's file name)");
  if (j.contains("size")) {
    const auto& v = j.at("size");
    if (!v.is_array() || v.size() != 2 || !v[0].is_number_integer() || !v[1].is_number_integer())
      throw fail("size", "[width, height] in pixels");
    const std::string text = std::to_string(v[0].get<int64_t>()) + "x" + std::to_string(v[1].get<int64_t>());
    try {
      st.size = parse_image_size(text, path + ": key \"size\"");
    } catch (const InputError&) {
      throw fail("size", "[width, height], each in 1..16384 with at most " + std::to_string(render::kMaxImagePixels) + " pixels");
    }
  }
  if (j.contains("time")) {
    if (!j.at("time").is_number_unsigned()) throw fail("time", "a step index >= 0");
    st.time = j.at("time").get<size_t>();
  }
  if (j.contains("background")) {
    if (!j.at("background").is_string()) throw fail("background", "a --background value (black, white, grey, transparent, #rrggbb, r,g,b)");
    try {
      parse_background(j.at("background").get<std::string>());
    } catch (const InputError&) {
      throw fail("background", "a --background value (black, white, grey, transparent, #rrggbb, r,g,b)");
    }
    st.background = j.at("background").get<std::string>();
  }
  if (j.contains("camera")) {
    camera_from_json(j.at("camera"), path, "camera.", 1, 1);  // checked now, applied at the frame's size
    st.camera = j.at("camera");
  }
  if (j.contains("fields")) {
    const auto& v = j.at("fields");
    if (!v.is_array() || v.empty() || v.size() > static_cast<size_t>(render::kMaxRenderFields))
      throw fail("fields", "an array of 1.." + std::to_string(render::kMaxRenderFields) + " {\"name\": FIELD, \"tf\": {\"points\": [...]}}");
    for (size_t i = 0; i < v.size(); ++i) {
      const std::string key = "fields[" + std::to_string(i) + "]";
      if (!v[i].is_object()) throw fail(key, "an object {\"name\": FIELD, \"tf\": {\"points\": [...]}}");
      known(v[i], {"name", "tf"}, key + ".");
      if (!v[i].contains("name") || !v[i].at("name").is_string() || v[i].at("name").get<std::string>().empty())
        throw fail(key + ".name", "the field's name (a string)");
      if (!v[i].contains("tf")) throw InputError(path + ": key \"" + key + "\" lacks \"tf\" (a tvz transfer function {\"points\": [...]})");
      auto tf = render::parse_transfer_function_json(v[i].at("tf"), path + ": key \"" + key + ".tf\"");
      if (!tf) throw InputError(tf.error().message);
      st.fields.push_back({v[i].at("name").get<std::string>(), std::move(tf->tf)});
    }
  }
  st.weight = number(j, "weight", "", 0, 1, "a number in [0, 1] (as --weight)");
  st.step = number(j, "step", "", 0, 1e300, "world units >= 0 (as --step; 0: automatic)");
  st.tau_t = number(j, "tau_t", "", 0, 1, "a temporal tolerance in [0, 1] (as --tau-t)");
  st.tau_s = number(j, "tau_s", "", 0, 1, "a spatial tolerance in [0, 1] (as --tau-s)");
  if (j.contains("budget_mb")) {
    if (j.at("budget_mb").is_null())
      st.budget_mb = std::optional<double>();
    else
      st.budget_mb = number(j, "budget_mb", "", 0, 1e9, "megabytes in [0, 1e9] or null (no limit), as --budget");
  }
  st.adaptive_step = boolean(j, "adaptive_step", "");
  st.interp = choice("interp", {"interblock", "nearest"});
  st.light = choice("light", {"on", "off"});
  if (j.contains("slice")) {
    if (!j.at("slice").is_string() || !render::parse_slices(j.at("slice").get<std::string>()))
      throw fail("slice", "a --slice value (x=POS,y=POS,z=POS with POS in [0, 1], opacity=A; or none)");
    st.slice = j.at("slice").get<std::string>();
  }
  if (j.contains("viewer")) {
    const auto& v = j.at("viewer");
    if (!v.is_object()) throw fail("viewer", "an object {\"fps\", \"loop\", \"upload_budget_mb\", \"decode_budget_ms\", \"hysteresis\"}");
    known(v, {"fps", "loop", "upload_budget_mb", "decode_budget_ms", "hysteresis"}, "viewer.");
    st.fps = number(v, "fps", "viewer.", 1e-300, 1e300, "steps per second > 0 (as --fps)");
    st.upload_budget_mb = number(v, "upload_budget_mb", "viewer.", 0, 1e6, "megabytes in [0, 1e6] (as --upload-budget-mb)");
    st.decode_budget_ms = number(v, "decode_budget_ms", "viewer.", 0, 1e6, "milliseconds in [0, 1e6] (as --decode-budget-ms)");
    st.loop = boolean(v, "loop", "viewer.");
    st.hysteresis = boolean(v, "hysteresis", "viewer.");
  }
  return st;
}

void apply_state(const StateFile& st, SceneOptions& o, const std::set<std::string>& given) {
  auto use = [&](const char* option) { return !given.count(option); };
  o.state_path = st.path;
  if (st.weight && use("--weight")) o.weight = *st.weight;
  if (st.step && use("--step")) o.step = *st.step;
  if (st.tau_t && use("--tau-t")) o.tau_t = *st.tau_t;
  if (st.tau_s && use("--tau-s")) o.tau_s = *st.tau_s;
  if (st.adaptive_step && use("--adaptive-step") && use("--fixed-step")) o.adaptive = *st.adaptive_step;
  if (st.interp && use("--interp")) o.interp = *st.interp;
  if (st.light && use("--light")) o.light = *st.light;
  if (st.slice && use("--slice")) o.slice = *st.slice;
  if (st.budget_mb && use("--budget")) {
    o.budget_given = st.budget_mb->has_value();
    o.budget_mb = st.budget_mb->value_or(0);
  }
  if (!st.fields.empty() && use("--tf")) o.state_fields = st.fields;
  if (st.camera && use("--view")) {
    if (o.projection_given || o.fov_given)
      throw InputError(std::string(o.projection_given ? "--projection" : "--fov") + ": the camera comes from --state " + st.path +
                       ", which sets it itself; give --view too to replace that camera");
    o.state_camera = camera_from_json(*st.camera, st.path, "camera.", 1, 1);
  }
}

std::set<std::string> given_options(const CLI::App& cmd) {
  std::set<std::string> out;
  for (const CLI::Option* opt : cmd.get_options())
    if (opt->count() > 0 && !opt->get_lnames().empty()) out.insert("--" + opt->get_lnames().front());
  return out;
}

nlohmann::json state_json(const FrameSettings& s, const std::array<int, 2>& size, size_t time, const std::string& background,
                          const std::string& archive_name, const nlohmann::json& viewer) {
  nlohmann::json fields = nlohmann::json::array();
  for (const auto& f : s.fields) fields.push_back({{"name", f.name}, {"tf", render::transfer_function_json(f.tf)}});
  nlohmann::json j = {
      {"tvz_state", kStateVersion},
      {"archive", archive_name},
      {"size", size},
      {"time", time},
      {"background", background},
      {"camera", camera_json(s.camera)},
      {"fields", fields},
      {"weight", s.weight},
      // llround(budget_mb · 1e6) gives the bytes back: a double holds every byte count below 2^53.
      {"budget_mb", s.budget_bytes == UINT64_MAX ? nlohmann::json(nullptr) : nlohmann::json(static_cast<double>(s.budget_bytes) / 1e6)},
      {"step", s.step},
      {"adaptive_step", s.adaptive_step},
      {"interp", s.mode == render::SampleMode::nearest_block ? "nearest" : "interblock"},
      {"light", s.light ? "on" : "off"},
      {"slice", render::format_slices(s.slices)},
      {"tau_t", s.tau_t},
      {"tau_s", s.tau_s},
  };
  if (!viewer.is_null()) j["viewer"] = viewer;
  return j;
}

void write_state_file(const std::string& option, const std::string& path, const nlohmann::json& state) {
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(parent, ec);
    if (ec) throw InputError(option + " " + path + ": cannot create the folder " + parent.string() + ": " + ec.message());
  }
  std::ofstream out(path, std::ios::trunc);
  out << state.dump(2) << "\n";
  if (!out) throw InputError(option + " " + path + ": cannot write the state file");
}

Background parse_background(const std::string& text) {
  Background bg;
  auto bad = [&] {
    return InputError("--background \"" + text + "\": expected black, white, grey, transparent, #rrggbb or r,g,b in [0, 1]");
  };
  std::array<float, 3> srgb{0, 0, 0};
  if (text == "black") {
  } else if (text == "white") {
    srgb = {1, 1, 1};
  } else if (text == "grey" || text == "gray") {
    srgb = {0.5f, 0.5f, 0.5f};
  } else if (text == "transparent") {
    bg.opaque = false;
  } else if (text.size() == 7 && text[0] == '#') {
    for (int i = 0; i < 3; ++i) {
      int v = 0;
      for (int k = 0; k < 2; ++k) {
        const char ch = static_cast<char>(std::tolower(static_cast<unsigned char>(text[static_cast<size_t>(1 + 2 * i + k)])));
        const int d = ch >= '0' && ch <= '9' ? ch - '0' : ch >= 'a' && ch <= 'f' ? ch - 'a' + 10 : -1;
        if (d < 0) throw bad();
        v = v * 16 + d;
      }
      srgb[static_cast<size_t>(i)] = static_cast<float>(v) / 255.0f;
    }
  } else {
    std::stringstream ss(text);
    std::string part;
    int i = 0;
    while (std::getline(ss, part, ',')) {
      if (i >= 3) throw bad();
      size_t used = 0;
      double v = 0;
      try {
        v = std::stod(part, &used);
      } catch (const std::exception&) {
        throw bad();
      }
      if (used != part.size() || !(v >= 0 && v <= 1)) throw bad();
      srgb[static_cast<size_t>(i++)] = static_cast<float>(v);
    }
    if (i != 3) throw bad();
  }
  for (int i = 0; i < 3; ++i) bg.linear[static_cast<size_t>(i)] = formats::srgb_decode(srgb[static_cast<size_t>(i)]);
  return bg;
}

bool is_frame_extension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  return ext == ".png" || ext == ".exr";
}

void write_frame(const std::string& path, const formats::ImageRGBA& img, const Background& bg) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  if (ext == ".exr") {
    check(formats::write_exr(path, img));
  } else if (ext == ".png") {
    if (!bg.opaque) {
      check(formats::write_png(path, img));
      return;
    }
    formats::ImageRGBA over = img;
    for (size_t i = 0; i + 3 < over.pixels.size(); i += 4) {
      const float t = 1.0f - std::clamp(over.pixels[i + 3], 0.0f, 1.0f);
      for (size_t c = 0; c < 3; ++c) over.pixels[i + c] += t * bg.linear[c];
      over.pixels[i + 3] = 1.0f;
    }
    check(formats::write_png(path, over));
  } else {
    throw InputError(path + ": unknown image type \"" + ext + "\", expected .png or .exr");
  }
}

render::OverlayRequest overlay_request(const FrameSettings& s, const ArchiveInfo& info, size_t step, bool legend, bool label, bool axes) {
  render::OverlayRequest rq;
  if (legend)
    for (const auto& f : s.fields) {
      const auto& af = info.fields[static_cast<size_t>(f.field)];
      rq.legend.push_back({f.name, af.units, f.tf, af.lo, af.hi});
    }
  if (label) rq.label = render::step_label(step, info.times);
  rq.axes = axes;
  rq.camera = s.camera;
  archive_box(info, &rq.box_lo, &rq.box_hi);
  return rq;
}

nlohmann::json overlay_regions_json(const render::OverlayRegions& r) {
  auto rect = [](const render::PixelRect& p) { return p.empty() ? nlohmann::json(nullptr) : nlohmann::json({p.x0, p.y0, p.x1, p.y1}); };
  nlohmann::json legend = nlohmann::json::array();
  for (const auto& l : r.legend) legend.push_back(rect(l));
  return {{"label", rect(r.label)}, {"legend", legend}, {"axes", rect(r.axes)}};
}

nlohmann::json frame_report_json(const FrameReport& r, int block_size) {
  nlohmann::json per_level = nlohmann::json::object();
  per_level["0"] = r.blocks_per_level[0];
  for (int l = 0; (1 << l) <= block_size && l < archive::kArchiveMaxLevels; ++l)
    per_level[std::to_string(1 << l)] = r.blocks_per_level[static_cast<size_t>(1 + l)];
  return {
      {"step", r.step},
      {"time", r.time},
      {"node", r.node},
      {"tau_t", r.tau_t},
      {"tau_s", r.tau_s},
      {"spatial", {{"blocks_capped", r.blocks_capped}}},
      {"temporal", {{"bricks_shown", r.bricks_shown}, {"bricks_from_inner_nodes", r.bricks_from_inner}}},
      {"backend", r.backend},
      {"fields_loaded", r.fields_loaded},
      {"lod",
       {{"ms", r.lod_ms},
        {"blocks", r.blocks},
        {"blocks_per_level", per_level},
        {"selected_bytes", r.selected_bytes},
        {"base_bytes", r.base_bytes},
        {"selected_gpu_bytes", r.selected_gpu_bytes}}},
      {"bytes",
       {{"loaded", r.loaded_bytes},
        {"full", r.full_bytes},
        {"reduction", r.reduction()},
        {"read", r.read_bytes},
        {"upload", r.upload_bytes}}},
      {"stalls", r.stalls},
      {"steps_ready", r.steps_ready},
      {"blocks_changed", r.blocks_changed < 0 ? nlohmann::json(nullptr) : nlohmann::json(r.blocks_changed)},
      {"timings_ms", {{"lod", r.lod_ms}, {"decode", r.decode_ms}, {"render", r.render_ms}}},
      {"gpu",
       r.backend == "gpu" ? nlohmann::json{{"bricks_needed", r.bricks_needed},
                                           {"cache_hits", r.cache_hits},
                                           {"cache_misses", r.cache_misses},
                                           {"evictions", r.evictions},
                                           {"bricks_deferred", r.bricks_deferred},
                                           {"bricks_kept", r.bricks_kept},
                                           {"bricks",
                                            {{"own", r.bricks_own}, {"residual", r.bricks_residual}, {"same", r.bricks_same}, {"mean", r.bricks_mean}}},
                                           {"read_ms", r.read_ms},
                                           {"upload_ms", r.upload_ms},
                                           {"decode_ms", r.gpu_decode_ms},
                                           {"memory",
                                            {{"bricks", r.gpu_brick_bytes}, {"atlas", r.gpu_atlas_bytes}, {"budget", r.gpu_memory_budget}}}}
                          : nlohmann::json(nullptr)},
      {"render",
       {{"rays", r.render.rays},
        {"rays_hit", r.render.rays_hit},
        {"samples", r.render.samples},
        {"field_samples", r.render.field_samples},
        {"gradient_evaluations", r.render.gradient_evaluations},
        {"blocks_skipped", r.render.blocks_skipped},
        {"rays_terminated", r.render.rays_terminated},
        {"samples_skipped", r.render.samples_skipped}}},
  };
}

}  // namespace tvz::cli
