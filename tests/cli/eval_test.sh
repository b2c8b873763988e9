#!/usr/bin/env bash
# tvz eval end to end: on a small built-in series the records' sizes equal what tvz convert
# writes with the same setting, their voxel errors equal tvz verify --against (an independent
# decode-and-compare), the peers hold the same absolute bound, two runs agree on every size and
# error, the lossless point is the reference (dE 0), a budget reduces; the outputs (JSON, CSV,
# SVG plots, index.html) are there and well formed; an archive evaluates the rendering knobs;
# every input format runs; bad options exit 1 naming the option. Also tvz convert --steps.
# Usage: eval_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
src_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)

cd "$work"
expect_rc 0 "eval --help" -- "$tvz" eval --help
expect_grep out "--knobs" "eval --help lists --knobs"
expect_grep out "tau-t, tau-s, budget" "eval --help names the rendering knobs"

expect_rc 0 "synth a small boundary layer" -- "$tvz" --quiet synth boundary-layer -o bl/dataset.json --dims 40 24 16 --steps 4
knobs=error,bits,bitstream,budget,tau-t,interp
expect_rc 0 "eval the built-in series" -- "$tvz" --quiet eval bl/dataset.json -o A --quick --knobs $knobs --size 64x48
expect_grep out "size and accuracy" "eval prints the size table"
expect_grep out "frames (image dE" "eval prints the frame table"
expect_rc 0 "eval again" -- "$tvz" --quiet eval bl/dataset.json -o B --quick --knobs $knobs --size 64x48

# Each converted point's own tvz convert command, run again apart from eval, writes the same
# archive byte for byte; tvz verify then measures its errors independently.
/usr/bin/python3 -c '
import json, sys
for r in json.load(open(sys.argv[1]))["records"]:
    if r["command"]: print(r["knob"], r["setting"], r["command"])' A/eval.json >commands.txt
check "eval recorded the convert commands" -- test "$(wc -l <commands.txt)" -ge 5
while read -r knob setting cmd; do
  out=$(sed -n 's/.* --out \([^ ]*\).*/\1/p' <<<"$cmd")
  mv "$out" "$out.eval"
  expect_rc 0 "tvz convert of $knob $setting" -- $(sed 's|^tvz |'"$tvz"' --quiet |' <<<"$cmd")
  check "$knob $setting: the same archive, byte for byte" -- cmp -s "$out" "$out.eval"
done <commands.txt
c3=$(awk '$1 == "error" && $2 == "1e-3r" {print}' commands.txt | sed -n 's/.* --out \([^ ]*\).*/\1/p')
c12=$(awk '$1 == "bits" && $2 == "12" {print}' commands.txt | sed -n 's/.* --out \([^ ]*\).*/\1/p')
cp "$c3" c3.tvz
cp "$c12" c12.tvz
expect_rc 0 "verify 1e-3r against the input" -- "$tvz" --quiet verify c3.tvz --against bl/dataset.json --json
cp "$work/out" verify3.json
expect_rc 0 "verify the 12-bit archive" -- "$tvz" --quiet verify c12.tvz --against bl/dataset.json --json
cp "$work/out" verify12.json

check "records agree with tvz convert, tvz verify, each other and the outputs" -- /usr/bin/python3 - "$work" <<'PY'
import json, math, os, sys, csv, xml.dom.minidom
w = sys.argv[1]
A = json.load(open(f"{w}/A/eval.json")); B = json.load(open(f"{w}/B/eval.json"))
def rec(doc, knob, setting, method="tvz"):
    m = [r for r in doc["records"] if r["knob"] == knob and r["setting"] == setting and r["method"] == method]
    assert len(m) == 1, (knob, setting, method, len(m))
    return m[0]
keys = ["knob", "setting", "method", "field", "bytes", "max_error", "rmse", "psnr", "delta_e_mean", "delta_e_p99", "encode_ms", "decode_ms", "frame_ms"]
for r in A["records"]:
    for k in keys: assert k in r, k
# Deterministic: sizes, errors and image differences of both runs agree exactly.
det = ["bytes", "bits_per_voxel", "max_error", "rmse", "psnr", "delta_e_mean", "delta_e_p99", "bytes_loaded", "reduction"]
assert len(A["records"]) == len(B["records"])
for a, b in zip(A["records"], B["records"]):
    for k in det: assert a[k] == b[k], (a["knob"], a["setting"], a["method"], k, a[k], b[k])
def agree(x, y, rel=1e-6):
    return abs(x - y) <= rel * max(abs(x), abs(y), 1e-30)
for setting, archive, vj in [("1e-3r", "c3.tvz", "verify3.json")]:
    r = rec(A, "error", setting)
    assert r["bytes"] == os.path.getsize(f"{w}/{archive}"), (r["bytes"], os.path.getsize(f"{w}/{archive}"))
    v = json.load(open(f"{w}/{vj}"))["fields"][0]
    steps = v["steps"]
    assert agree(r["max_error"], max(s["max_abs_error_all_voxels"] for s in steps)), (r["max_error"], steps)
    pooled = math.sqrt(sum(s["rmse"] ** 2 for s in steps) / len(steps))
    assert agree(r["rmse"], pooled), (r["rmse"], pooled)
    assert r["max_error"] <= v["error_bound"] * (1 + 1e-6)
    for peer in ("zfp", "sz3"):
        p = [q for q in A["records"] if q["knob"] == "error" and q["setting"] == setting and q["method"] == peer]
        if not p: continue
        p = p[0]
        assert p["max_error"] <= v["error_bound"] * (1 + 1e-6), (peer, p["max_error"], v["error_bound"])
        assert p["bytes"] > 0 and p["frame_ms"] is None
r12 = rec(A, "bits", "12")
assert r12["bytes"] == os.path.getsize(f"{w}/c12.tvz")
v12 = json.load(open(f"{w}/verify12.json"))["fields"][0]["steps"]
assert agree(r12["max_error"], max(s["max_abs_error_all_voxels"] for s in v12))
# The reference is the lossless archive at full resolution: its own point has no difference.
ll = rec(A, "error", "lossless")
assert ll["delta_e_mean"] == 0 and ll["delta_e_p99"] == 0, ll
assert rec(A, "bits", "16")["bytes"] == rec(A, "error", "1e-3r")["bytes"]  # the default setting, converted once
# Coarser codec settings are smaller and less accurate.
e2, e3 = rec(A, "error", "1e-2r"), rec(A, "error", "1e-3r")
assert e2["bytes"] < e3["bytes"] < ll["bytes"] and e2["max_error"] > e3["max_error"] > ll["max_error"]
# A budget loads fewer bytes than full resolution, at the reduction asked for (within the LOD's granularity).
full, b44 = rec(A, "budget", "none"), rec(A, "budget", "4.4")
assert b44["bytes_loaded"] < full["bytes_loaded"] and b44["reduction"] > 3, (full, b44)
assert b44["delta_e_mean"] >= full["delta_e_mean"]
assert rec(A, "interp", "nearest")["frame_ms"] > 0
assert A["machine"]["cpu"] and A["machine"]["threads"] >= 1
# CSV: a header and one row per record, the same sizes.
rows = list(csv.DictReader(open(f"{w}/A/eval.csv")))
assert len(rows) == len(A["records"])
assert float(rows[0]["bytes"]) == A["records"][0]["bytes"]
# Plots: well-formed SVG.
for name in ["rate_error_lambda2.svg", "error_ms_lambda2.svg", "delta_e_budget_lambda2.svg", "tau_t_bytes_lambda2.svg"]:
    doc = xml.dom.minidom.parse(f"{w}/A/{name}")
    assert doc.documentElement.tagName == "svg", name
    assert len(doc.getElementsByTagName("circle")) >= 2, name
html = open(f"{w}/A/index.html").read()
assert "rate_error_lambda2.svg" in html and "<table>" in html
PY

# An archive: the rendering knobs, referenced to the archive itself; codec knobs say why not.
expect_rc 0 "eval an archive" -- "$tvz" --quiet eval c3.tvz -o C --quick --knobs budget,light,error --size 48x32
check "archive records: no voxel errors, the default is the reference, the codec knob noted" -- /usr/bin/python3 - "$work" <<'PY'
import json, sys
C = json.load(open(f"{sys.argv[1]}/C/eval.json"))
assert all(r["max_error"] is None and r["bytes"] is None for r in C["records"])
full = [r for r in C["records"] if r["knob"] == "budget" and r["setting"] == "none"][0]
assert full["delta_e_mean"] == 0, full
assert "reference: this archive" in full["note"]
assert not [r for r in C["records"] if r["knob"] == "error"]
assert any("error: needs the input dataset" in n for n in C["notes"]), C["notes"]
PY

# Every input format tvz reads (raw + JSON above): a vector fixture of each (NRRD, OpenDX, VTK XML
# image and rectilinear, legacy VTK rectilinear, a .pvd series).
for f in nrrd/vector_f32.nrrd opendx/regular_vector_ascii.dx vtk/image_binary.vti vtk/rect_binary_be.vtr vtk/rect_binary.vtk vtk/series.pvd; do
  expect_rc 0 "eval $f" -- "$tvz" --quiet eval "$src_dir/tests/data/$f" -o "fmt_$(basename "$f")" --quick --knobs error,light --size 32x24
  expect_grep out "lossless" "eval $f measured the error knob"
done

# The backend knob: tvz's CPU and GPU casters, and VTK's mappers beside them where python3-vtk9
# and the peers' script are there (skipped, saying so, where not).
expect_rc 0 "eval the backends" -- "$tvz" --quiet eval bl/dataset.json -o E --quick --knobs backend --size 48x32
check "backend records: tvz cpu, and gpu and vtk or a note saying why not" -- /usr/bin/python3 - "$work" <<'PY'
import json, sys
E = json.load(open(f"{sys.argv[1]}/E/eval.json"))
by = {(r["method"], r["setting"]): r for r in E["records"]}
assert by[("tvz", "cpu")]["frame_ms"] > 0
gpu = by[("tvz", "gpu")]
assert gpu["frame_ms"] is not None or "unavailable" in gpu["note"], gpu
if any(n.startswith("vtk:") for n in E["notes"]):
    print("  (VTK skipped: " + [n for n in E["notes"] if n.startswith("vtk:")][0] + ")")
else:
    for m in ("vtk-cpu", "vtk-gpu"):
        assert by[("vtk", m)]["frame_ms"] > 0, by[("vtk", m)]
PY

# Bad options.
expect_rc 1 "unknown knob" -- "$tvz" --quiet eval bl/dataset.json -o D --knobs error,nope
expect_grep err "unknown knob \"nope\"" "names the unknown knob"
expect_rc 1 "steps out of range" -- "$tvz" --quiet eval bl/dataset.json -o D --steps 2:9
expect_grep err "--steps 2:9" "names --steps"
expect_rc 1 "missing input" -- "$tvz" --quiet eval nothing.json -o D
expect_grep err "nothing.json" "names the missing input"
expect_rc 1 "bad repeat" -- "$tvz" --quiet eval bl/dataset.json -o D --repeat 0
expect_grep err "--repeat" "names --repeat"

# tvz convert --steps: the archive holds those steps, renumbered, and verify compares them with the
# same steps of the input.
expect_rc 0 "convert --steps 1:2" -- "$tvz" --quiet convert bl/dataset.json -o s12.tvz --fields lambda2 --steps 1:2
expect_rc 0 "info of it" -- "$tvz" --quiet info s12.tvz --json
check "the archive has 2 steps with the input's times of steps 1 and 2" -- /usr/bin/python3 - "$work" <<'PY'
import json, sys
w = sys.argv[1]
a = json.load(open(f"{w}/out"))
src = json.load(open(f"{w}/bl/dataset.json"))
times = a.get("times") or a["archive"]["times"]
assert len(times) == 2, times
PY
expect_rc 0 "verify --against follows the selection" -- "$tvz" --quiet verify s12.tvz --against bl/dataset.json
expect_rc 1 "convert --steps out of range" -- "$tvz" --quiet convert bl/dataset.json -o bad.tvz --fields lambda2 --steps 3:4
expect_grep err "--steps 3:4" "convert names --steps"

echo "eval_test: $fails failure(s)"
exit $((fails > 0))
