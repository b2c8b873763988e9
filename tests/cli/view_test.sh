#!/usr/bin/env bash
# End-to-end checks of `tvz view` (the interactive viewer) under a virtual X server: a screenshot
# of the window equals `tvz render --backend gpu` of the same view, size and transfer functions
# (tolerance: every 8-bit channel within 1, at most 0.5 % of the channels differing at all — the
# same GLSL on the same llvmpipe, only the presenter's float sRGB curve against the CPU's may
# round the other way), the framebuffer has exactly the --size, playback advances steps, state
# files round-trip and render as the viewer shows them, the panel (driven by --ui-script) edits
# TFs, fields and settings, an idle viewer uses no CPU, and errors (no display, bad options, bad
# state files) exit 1 naming their cause.
# Usage: view_test.sh PATH/TO/tvz. Exits 77 (ctest: skipped) when xvfb-run is missing.
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

if ! command -v xvfb-run >/dev/null 2>&1; then
  echo "SKIP: xvfb-run is not installed (apt-get install xvfb xauth), tvz view cannot be tested without a display"
  exit 77
fi
xvfb() { xvfb-run -a -s "-screen 0 640x480x24" "$@"; }

# Compares two 8-bit RGB/RGBA PNGs (stdlib only: zlib + the five PNG filters).
# pngcmp A.png B.png MAX_DIFF MAX_FRACTION_DIFFERING [W H]
pngcmp() {
  /usr/bin/python3 - "$@" <<'PY'
import struct, sys, zlib
def read_png(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path + ": not a PNG"
    pos, idat, ihdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR": ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT": idat += body
        elif kind == b"IEND": break
    w, h, depth, ctype, _, _, interlace = ihdr
    assert depth == 8 and ctype in (2, 6) and interlace == 0, (path, ihdr)
    bpp = 3 if ctype == 2 else 4
    raw, stride, rows, prev = zlib.decompress(idat), w * bpp, [], bytearray(w * bpp)
    for y in range(h):
        f, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], (prev[i - bpp] if i >= bpp else 0)
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + b) & 255
            elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append([tuple(line[x * bpp:x * bpp + 3]) for x in range(w)])
        prev = line
    return w, h, rows
args = sys.argv[1:]
(w1, h1, a), (w2, h2, b) = read_png(args[0]), read_png(args[1])
max_diff, max_frac = int(args[2]), float(args[3])
ok = True
if len(args) >= 6 and (w1, h1) != (int(args[4]), int(args[5])):
    print(f"  {args[0]} is {w1}x{h1}, expected {args[4]}x{args[5]}"); ok = False
if (w1, h1) != (w2, h2):
    print(f"  sizes differ: {w1}x{h1} vs {w2}x{h2}"); sys.exit(1)
diffs = [abs(p[c] - q[c]) for ra, rb in zip(a, b) for p, q in zip(ra, rb) for c in range(3)]
differing = sum(1 for d in diffs if d)
corner = b[0][0]
shown = sum(1 for r in b for p in r if p != corner)
print(f"  {w1}x{h1}: max channel difference {max(diffs)}, {differing} of {len(diffs)} channels differ, {shown} pixels differ from the background")
if max(diffs) > max_diff or differing > max_frac * len(diffs): ok = False
if shown < 0.01 * w1 * h1:
    print("  the reference shows almost nothing: the comparison would prove nothing"); ok = False
sys.exit(0 if ok else 1)
PY
}

expect_rc 0 "view --help" -- "$tvz" view --help
expect_grep out "play / pause" "view --help explains the keys"
expect_grep out "\-\-screenshot" "view --help lists the scripted options"

# A small built-in series (as cli_test.sh makes it): 4 steps, two fields, 8^3 blocks.
expect_rc 0 "synth lamb-oseen" -- "$tvz" --quiet synth lamb-oseen -o "$work/lo/dataset.json" --dims 24,20,16 --steps 4
expect_rc 0 "convert" -- "$tvz" --quiet convert "$work/lo/dataset.json" -o "$work/lo.tvz" --fields lambda2,speed --error 1e-3r --block 8
arch="$work/lo.tvz"

# Errors come before any window: exit 1, the message names the cause.
expect_rc 1 "view without a display" -- env -u DISPLAY "$tvz" view "$arch"
expect_grep err "needs a display (DISPLAY is not set)" "the message says a display is needed"
expect_grep err "xvfb-run" "the message says what to do instead"
expect_rc 1 "bad --interp" -- "$tvz" view "$arch" --interp cubic
expect_grep err "\-\-interp cubic" "the message names --interp"
expect_rc 1 "bad --fps" -- "$tvz" view "$arch" --fps 0
expect_grep err "\-\-fps 0" "the message names --fps"
expect_rc 1 "bad --on-stall" -- "$tvz" view "$arch" --on-stall sometimes
expect_grep err "\-\-on-stall sometimes: expected wait or show-resident" "the message names --on-stall and the choices"
expect_rc 1 "bad --read-ahead" -- "$tvz" view "$arch" --read-ahead -1
expect_grep err "\-\-read-ahead -1" "the message names --read-ahead"
expect_rc 1 "bad --frames" -- "$tvz" view "$arch" --frames -2
expect_grep err "\-\-frames -2" "the message names --frames"
expect_rc 1 "bad --screenshot" -- "$tvz" view "$arch" --screenshot "$work/x.jpg"
expect_grep err "\-\-screenshot" "the message names --screenshot"
expect_rc 1 "bad --size" -- "$tvz" view "$arch" --size 40by30
expect_grep err "\-\-size \"40by30\"" "the message names --size as tvz render does"
expect_rc 1 "out-of-range --time" -- "$tvz" view "$arch" --time 9
expect_grep err "out of range" "the message says the step is out of range"
expect_rc 1 "--tf of a missing field" -- "$tvz" view "$arch" --tf pressure=grey
expect_grep err "no field \"pressure\"" "the message names the missing field"
expect_rc 1 "unknown option" -- "$tvz" view "$arch" --frobnicate

# 1. Default view, one field, lit: two frames (the second from the brick cache), screenshot.
expect_rc 0 "view --hidden --frames 2 --screenshot" -- xvfb "$tvz" view "$arch" --hidden --frames 2 --size 160x120 \
  --tf lambda2=vortex --screenshot "$work/shot1.png" --stats "$work/view1.json"
expect_grep out "screenshot .*shot1.png (160x120)" "the viewer prints the screenshot's path and size"
expect_grep out "tvz view: 2 frames, mean" "the viewer prints its one-line summary"
expect_grep out "0 stalls, " "the summary counts the stalls"
expect_rc 0 "render --backend gpu of the same view" -- "$tvz" --quiet render "$arch" --backend gpu --size 160x120 --tf lambda2=vortex \
  --out "$work/ref1.png"
check "screenshot = tvz render --backend gpu (lit, diagonal) within 1/255, framebuffer exactly 160x120" -- \
  pngcmp "$work/shot1.png" "$work/ref1.png" 1 0.005 160 120
check "the second frame uploads nothing (brick cache) and both show step 0" -- /usr/bin/python3 - "$work/view1.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
f = j["frames"]
assert len(f) == 2 and j["totals"]["frames"] == 2, len(f)
assert f[0]["bytes"]["upload"] > 0 and f[1]["bytes"]["upload"] == 0, [x["bytes"]["upload"] for x in f]
assert [x["step"] for x in f] == [0, 0]
assert f[0]["render_size"] == [160, 120] and f[0]["framebuffer_size"] == [160, 120]
assert all(x["frame_ms"] > 0 for x in f)
import re
assert all(re.match(r"lambda2 <= [0-9.e+-]+ \((every block at full level|full level: [0-9]+ of [0-9]+ blocks, [0-9]+ coarse)\)$", x["error_bound"]) for x in f), f[0]["error_bound"]
print("  HUD error line:", f[0]["error_bound"])
# The playback engine's counters: the first frame read its bytes from the file, the second (the
# same step, resident) read nothing; a scripted run waits for its steps, so nothing stalled.
assert f[0]["bytes"]["read"] > 0 and f[1]["bytes"]["read"] == 0, [x["bytes"]["read"] for x in f]
assert all(x["stalls"] == 0 for x in f) and j["totals"]["stalls"] == 0
assert j["totals"]["read_bytes"] == f[0]["bytes"]["read"]
assert set(f[0]["gpu"]["bricks"]) == {"own", "residual", "same", "mean"}, f[0]["gpu"]
assert sum(f[0]["gpu"]["bricks"].values()) == f[0]["gpu"]["bricks_needed"], f[0]["gpu"]
PY

# 1b. Per-frame upload budget: the first frame defers bricks and shows coarser data, the viewer
#     redraws until none is deferred, and the last frame is the unbudgeted one (within 1/255).
expect_rc 1 "bad --upload-budget-mb" -- "$tvz" view "$arch" --upload-budget-mb -1
expect_grep err "\-\-upload-budget-mb" "the message names --upload-budget-mb"
expect_rc 1 "bad --hysteresis" -- "$tvz" view "$arch" --hysteresis maybe
expect_rc 0 "view --upload-budget-mb 0.00001 --frames 6" -- xvfb "$tvz" view "$arch" --hidden --frames 6 --size 160x120 \
  --tf lambda2=vortex --upload-budget-mb 0.00001 --screenshot "$work/shot1b.png" --stats "$work/view1b.json"
check "budgeted frames defer bricks (one brick per frame at 10 bytes), then complete" -- /usr/bin/python3 - "$work/view1b.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))["frames"]
d = [x["gpu"]["bricks_deferred"] for x in f]
assert d[0] > 0, d
assert d[-1] == 0, d
assert all(a >= b for a, b in zip(d, d[1:])), d
PY
check "the completed budgeted frame = tvz render --backend gpu within 1/255" -- \
  pngcmp "$work/shot1b.png" "$work/ref1.png" 1 0.005 160 120

# 2. Playing: --frames 3 --play shows steps 0, 1, 2; two fields, weight, front view, unlit, nearest,
#    white background; the screenshot of step 2 equals tvz render --time 2.
scene=(--tf lambda2=vortex --tf speed=grey --weight 0.3 --view front --light off --interp nearest --background white --size 200x150)
expect_rc 0 "view --frames 3 --play" -- xvfb "$tvz" view "$arch" --hidden --frames 3 --play --fps 100 "${scene[@]}" \
  --screenshot "$work/shot2.png" --stats "$work/view2.json"
expect_grep out "3 distinct steps shown (first 0, last 2)" "the summary says which steps were shown"
check "playback advanced one step per frame: 0, 1, 2" -- /usr/bin/python3 - "$work/view2.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))["frames"]
assert [x["step"] for x in f] == [0, 1, 2], [x["step"] for x in f]
assert all(x["bytes"]["upload"] > 0 for x in f), "a new step uploads its bricks"
PY
expect_rc 0 "render --backend gpu --time 2 of the same scene" -- "$tvz" --quiet render "$arch" --backend gpu --time 2 "${scene[@]}" \
  --out "$work/ref2.png"
check "screenshot = tvz render --backend gpu (two fields, white, front, step 2) within 1/255" -- \
  pngcmp "$work/shot2.png" "$work/ref2.png" 1 0.005 200 150

# 2b. The overlay: tvz view --legend --label --axes draws into the frame what tvz render draws.
expect_rc 0 "view with --legend --label --axes" -- xvfb "$tvz" view "$arch" --hidden --frames 1 --time 2 "${scene[@]}" \
  --legend --label --axes --screenshot "$work/shot2o.png"
expect_rc 0 "render --backend gpu --legend --label --axes of the same scene" -- "$tvz" --quiet render "$arch" --backend gpu --time 2 \
  "${scene[@]}" --legend --label --axes --out "$work/ref2o.png"
check "screenshot with the overlay = tvz render with it within 1/255" -- pngcmp "$work/shot2o.png" "$work/ref2o.png" 1 0.005 200 150
check "the overlay is in the screenshot" -- bash -c "! cmp -s '$work/shot2o.png' '$work/shot2.png'"

# 2c. Presenting: the frame goes from the renderer's texture to the window, nothing uploaded per
#     frame (the overlay layer only when it changes: once for three frames of one step); the old
#     readback path (--present readback) shows the same pixels.
expect_rc 0 "view --present texture with the overlay, 3 frames" -- xvfb "$tvz" view "$arch" --hidden --frames 3 --size 200x150 \
  --tf lambda2=vortex --legend --label --axes --screenshot "$work/shot2t.png" --stats "$work/view2t.json"
expect_rc 0 "view --present readback, the same" -- xvfb "$tvz" view "$arch" --hidden --frames 3 --size 200x150 \
  --tf lambda2=vortex --legend --label --axes --present readback --screenshot "$work/shot2r.png" --stats "$work/view2r.json"
check "texture and readback presenting show the same pixels (within 1/255)" -- pngcmp "$work/shot2t.png" "$work/shot2r.png" 1 0.005 200 150
check "presenting a texture uploads only the overlay layer, once; readback uploads every frame" -- /usr/bin/python3 - \
  "$work/view2t.json" "$work/view2r.json" <<'PY'
import json, sys
t = [f["presenter_upload_bytes"] for f in json.load(open(sys.argv[1]))["frames"]]
r = [f["presenter_upload_bytes"] for f in json.load(open(sys.argv[2]))["frames"]]
print("  texture:", t, "readback:", r)
layer = 200 * 150 * 16
assert t == [layer, 0, 0], t
assert r == [layer] * 3, r
PY
expect_rc 0 "view --present texture without the overlay" -- xvfb "$tvz" view "$arch" --hidden --frames 2 --size 160x120 \
  --tf lambda2=vortex --stats "$work/view1t.json"
check "without the overlay nothing at all is uploaded to present" -- /usr/bin/python3 -c "
import json, sys
t = [f['presenter_upload_bytes'] for f in json.load(open('$work/view1t.json'))['frames']]
sys.exit(0 if t == [0, 0] else 1)"
expect_rc 1 "bad --present" -- "$tvz" view "$arch" --present cpu
expect_grep err "\-\-present cpu" "the message names --present"

# 3. A window larger than --max-size renders smaller and shows it scaled, the screenshot keeps
#    the window's size.
expect_rc 0 "view with --max-size below the window" -- xvfb "$tvz" view "$arch" --hidden --frames 1 --size 200x100 --max-size 100x100 \
  --tf lambda2=vortex --screenshot "$work/shot3.png" --stats "$work/view3.json"
expect_grep out "shot3.png (200x100)" "the screenshot has the window's size"
check "the frame was rendered at the fitted size 100x50" -- /usr/bin/python3 -c \
  "import json,sys; f=json.load(open(sys.argv[1]))['frames'][0]; assert f['render_size']==[100,50] and f['framebuffer_size']==[200,100], f['render_size']" "$work/view3.json"

# 4. State files: the viewer saves what it shows (--save-state at quit), reads it back (--state)
#    and saves it again unchanged; tvz render --state renders it exactly as the same options on
#    the command line do, and within 2/255 of the viewer's screenshot; options beside --state
#    override it; bad files fail naming the file and the key.
state_opts=(--tf lambda2=vortex --tf speed=speed --weight 0.3 --light off --interp nearest --tau-t 0.01 --tau-s 0.02 --budget 0.0004
            --step 0.05 --time 2 --size 160x120 --background grey)
expect_rc 0 "view --save-state" -- xvfb "$tvz" view "$arch" --hidden --frames 1 "${state_opts[@]}" --save-state "$work/st/s1.json" \
  --screenshot "$work/st_shot1.png"
expect_grep out "state .*s1.json" "the viewer prints the state file's path"
check "the state holds camera, fields with their TFs, weight, budget, step, interpolation, light, tau_t, tau_s, time, size" -- \
  /usr/bin/python3 - "$work/st/s1.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert j["tvz_state"] == 1 and j["archive"] == "lo.tvz", j
assert [f["name"] for f in j["fields"]] == ["lambda2", "speed"], j["fields"]
assert all(len(f["tf"]["points"]) >= 2 for f in j["fields"])
assert j["weight"] == 0.3 and j["interp"] == "nearest" and j["light"] == "off", j
assert j["tau_t"] == 0.01 and j["tau_s"] == 0.02 and j["step"] == 0.05 and j["budget_mb"] == 0.0004, j
assert j["time"] == 2 and j["size"] == [160, 120] and j["background"] == "grey", j
assert set(j["camera"]) == {"eye", "target", "up", "projection", "fov"}, j["camera"]
assert j["viewer"]["fps"] == 10 and j["viewer"]["loop"] is True, j["viewer"]
PY
expect_rc 0 "view --state --save-state (round trip)" -- xvfb "$tvz" view "$arch" --hidden --frames 1 --state "$work/st/s1.json" \
  --save-state "$work/st/s2.json" --screenshot "$work/st_shot2.png"
check "a state read and saved again is byte-identical" -- cmp "$work/st/s1.json" "$work/st/s2.json"
check "the viewer started from the state shows the same image" -- cmp "$work/st_shot1.png" "$work/st_shot2.png"
for backend in cpu gpu; do
  expect_rc 0 "render --state ($backend)" -- "$tvz" --quiet render "$arch" --backend $backend --state "$work/st/s1.json" \
    --out "$work/st_state_$backend.png" --stats "$work/st_state_$backend.json"
  expect_rc 0 "render with the same options on the command line ($backend)" -- "$tvz" --quiet render "$arch" --backend $backend \
    "${state_opts[@]}" --out "$work/st_cli_$backend.png" --stats "$work/st_cli_$backend.json"
  check "render --state = render with the options ($backend), byte for byte" -- cmp "$work/st_state_$backend.png" "$work/st_cli_$backend.png"
done
check "render --state rendered the saved step with the saved budget and tolerances" -- /usr/bin/python3 - "$work/st_state_gpu.json" \
  "$work/st_cli_gpu.json" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
for k in ("size", "camera", "weight", "budget_bytes", "interp", "light", "step", "tau_t", "tau_s"):
    assert a[k] == b[k], (k, a[k], b[k])
assert a["frames"][0]["step"] == 2 and a["frames"][0]["bytes"]["loaded"] == b["frames"][0]["bytes"]["loaded"]
PY
check "render --state --backend gpu = the viewer's screenshot (every 8-bit channel within 2)" -- \
  pngcmp "$work/st_shot1.png" "$work/st_state_gpu.png" 2 1.0 160 120
expect_rc 0 "render --state with --light on beside it" -- "$tvz" --quiet render "$arch" --state "$work/st/s1.json" --light on \
  --out "$work/st_over.png"
expect_rc 0 "render with the options and --light on" -- "$tvz" --quiet render "$arch" "${state_opts[@]/off/on}" --out "$work/st_over_ref.png"
check "an option beside --state overrides the file" -- cmp "$work/st_over.png" "$work/st_over_ref.png"
check "and the override changed the image" -- bash -c "! cmp -s '$work/st_over.png' '$work/st_state_cpu.png'"
expect_rc 0 "render --state --time all" -- "$tvz" --quiet render "$arch" --state "$work/st/s1.json" --time all --out "$work/st_all/f.png"
check "--time beside --state renders every step" -- test -f "$work/st_all/f_0000.png" -a -f "$work/st_all/f_0003.png"

# Bad state files: exit 1, the message names the file and the key.
bad_state() {  # bad_state NAME JSON-PATCH(python expression on j) EXPECTED-MESSAGE
  /usr/bin/python3 -c "import json,sys; j=json.load(open(sys.argv[1])); $2; json.dump(j, open(sys.argv[2], 'w'))" \
    "$work/st/s1.json" "$work/st/$1.json"
  expect_rc 1 "render --state $1" -- "$tvz" render "$arch" --state "$work/st/$1.json" --out "$work/st_bad.png"
  expect_grep err "$work/st/$1.json: $3" "the message names $1.json and says: $3"
}
bad_state unknown_key 'j["colour"] = 1' "unknown key \"colour\""
bad_state weight 'j["weight"] = 2' "key \"weight\" must be a number in \[0, 1\]"
bad_state interp 'j["interp"] = "cubic"' "key \"interp\" must be \"interblock\" or \"nearest\""
bad_state rgba 'j["fields"][1]["tf"]["points"][0]["rgba"] = [1, 2]' "key \"fields\[1\].tf\": key \"points\[0\].rgba\" must be"
bad_state field 'j["fields"][0]["name"] = "pressure"' "key \"fields\[0\].name\": .* has no field \"pressure\""
bad_state eye 'j["camera"]["eye"] = [0, 0]' "key \"camera.eye\" must be an array of 3 numbers"
bad_state time 'j["time"] = 9' "key \"time\": step 9 is out of range"
bad_state version 'j["tvz_state"] = 7' "state file version 7 is newer"
bad_state noversion 'del j["tvz_state"]' "not a tvz state file"
bad_state viewer 'j["viewer"]["fps"] = "fast"' "key \"viewer.fps\" must be"
printf '{"tvz_state": 1,' > "$work/st/broken.json"
expect_rc 1 "render --state of broken JSON" -- "$tvz" render "$arch" --state "$work/st/broken.json" --out "$work/st_bad.png"
expect_grep err "st/broken.json: state file is not valid JSON" "the message names the file and says it is not JSON"
expect_rc 1 "render --state of a missing file" -- "$tvz" render "$arch" --state "$work/st/none.json" --out "$work/st_bad.png"
expect_grep err "\-\-state .*none.json: no such file" "the message names --state and the file"
expect_rc 1 "view --state with --fov and no --view" -- "$tvz" view "$arch" --state "$work/st/s1.json" --fov 40
expect_grep err "\-\-fov: the camera comes from --state" "the message says the state sets the camera"
expect_rc 1 "view --save-state of a non-JSON name" -- "$tvz" view "$arch" --save-state "$work/st/s.txt"
expect_grep err "\-\-save-state .*s.txt: expected a .json file name" "the message names --save-state"

# 5. The panel, driven through ImGui's input by a script (--ui-script): a click on the TF canvas
#    adds a point and the frame changes at once; the state saved after it renders with tvz render
#    --state --backend gpu as the viewer shows it (every 8-bit channel within 2); a field is
#    switched on, the light switched off, the TF inverted, the step slider dragged to the last
#    step; a TF point dragged and deleted; h shows
#    the help in the window.
ui_opts=(--hidden --size 400x300 --tf lambda2=vortex)
cat > "$work/ui1.txt" <<UI
# before, then a new opacity point high on the right of lambda2's canvas
screenshot $work/ui_before.png
click tf0.canvas 0.9 0.2
wait 2
screenshot $work/ui_after.png
state $work/ui_state1.json
capture $work/ui_window.png
key h
wait 1
move help
UI
expect_rc 0 "view --ui-script (TF edit)" -- xvfb "$tvz" view "$arch" "${ui_opts[@]}" --ui-script "$work/ui1.txt" --stats "$work/ui1_stats.json"
expect_grep out "state .*ui_state1.json" "the script's state was written"
check "h shows the help in the window, not on the terminal" -- bash -c "! grep -q 'left drag' '$work/out'"
check "the TF edit changed the frame" -- bash -c "! cmp -s '$work/ui_before.png' '$work/ui_after.png'"
check "the panel is drawn in the window (capture differs from the volume alone)" -- bash -c "! cmp -s '$work/ui_window.png' '$work/ui_after.png'"
check "the saved TF has the added point (opacity about 0.8 at 90 % of lambda2's range)" -- /usr/bin/python3 - "$work/ui_state1.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
pts = j["fields"][0]["tf"]["points"]
assert len(pts) == 4, pts
new = max(pts, key=lambda p: p["value"])
assert abs(new["rgba"][3] - 0.8) < 0.05, new
PY
check "the TF edit re-rendered the frame from the brick cache" -- /usr/bin/python3 - "$work/ui1_stats.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))["frames"]
assert len(f) >= 2, len(f)
assert f[-1]["fields_loaded"] == ["lambda2"], f[-1]["fields_loaded"]
assert f[-1]["gpu"]["cache_hits"] > 0, f[-1]["gpu"]
PY
check "the TF edit re-selected only the blocks whose level changed: decoded bricks <= changed blocks, the rest hits" -- \
  /usr/bin/python3 - "$work/ui1_stats.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))["frames"]
assert f[0]["blocks_changed"] is None, f[0]["blocks_changed"]
edits = [x for x in f if x["blocks_changed"]]
assert edits, [x["blocks_changed"] for x in f]
for x in edits:
    print(f"  frame: {x['blocks_changed']} of {x['lod']['blocks']} blocks changed level, {x['gpu']['cache_misses']} bricks decoded, {x['gpu']['cache_hits']} hits")
    assert 0 < x["blocks_changed"] < x["lod"]["blocks"], x["blocks_changed"]
    assert x["gpu"]["cache_misses"] <= x["blocks_changed"], x["gpu"]
    assert x["gpu"]["cache_hits"] > 0, x["gpu"]
assert all(x["gpu"]["cache_misses"] == 0 for x in f[1:] if x["blocks_changed"] == 0), "an unchanged selection decodes nothing"
PY
expect_rc 0 "render --state of the edited TF (gpu)" -- "$tvz" --quiet render "$arch" --backend gpu --state "$work/ui_state1.json" \
  --out "$work/ui_render1.png"
check "the viewer's screenshot after the TF edit = tvz render --state --backend gpu (every channel within 2)" -- \
  pngcmp "$work/ui_after.png" "$work/ui_render1.png" 2 1.0 400 300
cat > "$work/ui2.txt" <<UI
click field.speed
wait 1
click tf0.invert
wait 1
click tab.settings
wait 1
click light
wait 1
drag time.step 0.1 0.5 0.99 0.5
wait 3
screenshot $work/ui2_shot.png
state $work/ui_state2.json
UI
expect_rc 0 "view --ui-script (fields, light, invert)" -- xvfb "$tvz" view "$arch" "${ui_opts[@]}" --ui-script "$work/ui2.txt"
check "speed was switched on, the light off, lambda2's TF mirrored" -- /usr/bin/python3 - "$work/ui_state2.json" "$work/ui_state1.json" <<'PY'
import json, sys
j, before = (json.load(open(p)) for p in sys.argv[1:])
assert [f["name"] for f in j["fields"]] == ["lambda2", "speed"], j["fields"]
assert j["light"] == "off", j["light"]
assert j["time"] == 3, ("the step slider dragged to its end", j["time"])
a = [p["rgba"][3] for p in j["fields"][0]["tf"]["points"]]
b = [p["rgba"][3] for p in before["fields"][0]["tf"]["points"][:3]]
assert a == b[::-1], (a, b)
PY
expect_rc 0 "render --state of two fields, unlit, inverted (gpu)" -- "$tvz" --quiet render "$arch" --backend gpu --state "$work/ui_state2.json" \
  --out "$work/ui_render2.png"
check "the viewer's screenshot = tvz render --state --backend gpu (two fields; every channel within 2)" -- \
  pngcmp "$work/ui2_shot.png" "$work/ui_render2.png" 2 1.0 400 300
cat > "$work/ui3.txt" <<UI
drag tf0.canvas 0.9 0.2 0.95 0.6
wait 1
state $work/ui_state3.json
rclick tf0.canvas 0.95 0.6
wait 1
state $work/ui_state4.json
UI
expect_rc 0 "view --state --ui-script (drag a point, delete it)" -- xvfb "$tvz" view "$arch" --hidden --state "$work/ui_state1.json" \
  --ui-script "$work/ui3.txt"
check "a drag moved the added point (value to 95 % of the range, opacity 0.4), a right click deleted it" -- /usr/bin/python3 - \
  "$work/ui_state1.json" "$work/ui_state3.json" "$work/ui_state4.json" <<'PY'
import json, sys
s1, s3, s4 = (json.load(open(p))["fields"][0]["tf"]["points"] for p in sys.argv[1:])
assert len(s3) == 4, s3
moved, added = max(s3, key=lambda p: p["value"]), max(s1, key=lambda p: p["value"])
assert moved["value"] > added["value"] and abs(moved["rgba"][3] - 0.4) < 0.05, (moved, added)
assert s3[:3] == s1[:3], "the other points stay"
assert s4 == s1[:3], s4
PY
printf 'click no.such.widget\n' > "$work/ui_bad.txt"
expect_rc 1 "a script naming a missing widget" -- xvfb "$tvz" view "$arch" "${ui_opts[@]}" --ui-script "$work/ui_bad.txt"
expect_grep err "ui_bad.txt:1: no widget \"no.such.widget\"" "the message names the script, the line and the widget"
printf 'key w\nwait 1\n' > "$work/ui_w.txt"
expect_rc 0 "the w key writes a numbered state file" -- bash -c "cd '$work' && xvfb-run -a -s '-screen 0 640x480x24' '$tvz' view lo.tvz \
  --hidden --size 160x120 --ui-script ui_w.txt"
check "w wrote tvz_view_state_0001.json, which tvz render reads" -- "$tvz" --quiet render "$arch" --state "$work/tvz_view_state_0001.json" \
  --out "$work/ui_w.png"

# 5b. Slice planes: tvz view --slice shows what tvz render --slice --backend gpu writes (within
#     1/255), on the CPU backend too within the casters' tolerance; the panel's Slices tab
#     turns a plane on (the frame changes), the state keeps it and tvz render --state renders it.
expect_rc 0 "view --slice" -- xvfb "$tvz" view "$arch" --hidden --frames 1 --size 200x150 --tf lambda2=vortex \
  --slice x=0.5,z=0.4,opacity=0.8 --screenshot "$work/slice_view.png" --save-state "$work/slice_state.json"
expect_rc 0 "render --slice (gpu)" -- "$tvz" --quiet render "$arch" --backend gpu --size 200x150 --tf lambda2=vortex \
  --slice x=0.5,z=0.4,opacity=0.8 --out "$work/slice_gpu.png" --stats "$work/slice_gpu.json"
expect_rc 0 "render --slice (cpu)" -- "$tvz" --quiet render "$arch" --backend cpu --size 200x150 --tf lambda2=vortex \
  --slice x=0.5,z=0.4,opacity=0.8 --out "$work/slice_cpu.png"
check "view --slice = render --slice --backend gpu within 1/255" -- pngcmp "$work/slice_view.png" "$work/slice_gpu.png" 1 0.005 200 150
# float against double: a plane's edge on a box face or a block face can round to the other side
# (measured: 15 of 90000 channels differ, by up to 7/255); test_gl_raycast bounds the dE.
check "render --slice: gpu = cpu within 8/255, at most 0.05 % of the channels differing" -- \
  pngcmp "$work/slice_gpu.png" "$work/slice_cpu.png" 8 0.0005 200 150
expect_rc 0 "render without --slice (gpu)" -- "$tvz" --quiet render "$arch" --backend gpu --size 200x150 --tf lambda2=vortex \
  --out "$work/slice_none.png" --stats "$work/slice_none.json"
check "the planes are in the image" -- bash -c "! cmp -s '$work/slice_gpu.png' '$work/slice_none.png'"
check "blocks the planes pass through are loaded (at least their level-1 mean) where the TF culls them" -- /usr/bin/python3 - \
  "$work/slice_gpu.json" "$work/slice_none.json" <<'PY'
import json, sys
a, b = (json.load(open(p))["frames"][0]["lod"]["blocks_per_level"] for p in sys.argv[1:3])
print("  level-0 blocks with planes", a["0"], "without", b["0"], "; level-1 with", a["1"], "without", b["1"])
assert a["0"] < b["0"] and a["1"] > b["1"], (a, b)
PY
check "the state file keeps the planes" -- grep -q '"slice": "x=0.5,z=0.4000000000000000[0-9]*,opacity=0.8' "$work/slice_state.json"
expect_rc 1 "bad --slice" -- "$tvz" render "$arch" --slice w=0.5 --out "$work/x.png"
expect_grep err "\-\-slice w=0.5" "the message names --slice"
expect_rc 1 "a slice outside the box" -- "$tvz" view "$arch" --slice x=1.5
expect_grep err "POS in \[0, 1\]" "the message says the range"
cat > "$work/ui_slice.txt" <<UI
screenshot $work/ui_slice_before.png
click tab.slices
click slice.y 0.1 0.5
wait 2
screenshot $work/ui_slice_after.png
state $work/ui_slice_state.json
UI
expect_rc 0 "view --ui-script (slice on)" -- xvfb "$tvz" view "$arch" "${ui_opts[@]}" --ui-script "$work/ui_slice.txt"
check "turning a plane on in the panel changed the frame" -- bash -c "! cmp -s '$work/ui_slice_before.png' '$work/ui_slice_after.png'"
check "the state has the y plane" -- grep -q '"slice": "y=0.5"' "$work/ui_slice_state.json"
expect_rc 0 "render --state with the plane (gpu)" -- "$tvz" --quiet render "$arch" --backend gpu --state "$work/ui_slice_state.json" \
  --out "$work/ui_slice_render.png"
check "the viewer's screenshot with the plane = tvz render --state --backend gpu (every channel within 2)" -- \
  pngcmp "$work/ui_slice_after.png" "$work/ui_slice_render.png" 2 1.0 400 300

# 6. An idle viewer uses no CPU: once its first frame is shown (its CPU time stops growing), 5
#    seconds left alone cost less than 0.05 s of CPU time (user + system over all its threads, from
#    /proc; a viewer that polled or redrew would spend seconds).
cat > "$work/idle.sh" <<'SH'
"$1" view "$2" --hidden --size 64x48 >/dev/null 2>&1 &
pid=$!
ticks() { awk '{print $14 + $15}' "/proc/$pid/stat"; }
prev=-1; now=$(ticks); waited=0
while [[ $now != "$prev" && $waited -lt 60 ]]; do prev=$now; sleep 1; now=$(ticks); waited=$((waited + 1)); done
a=$(ticks); sleep 5; b=$(ticks)
kill -TERM $pid; wait $pid
echo "idle $a $b $(getconf CLK_TCK) settled after ${waited}s"
SH
expect_rc 0 "an idle viewer, measured" -- xvfb bash "$work/idle.sh" "$tvz" "$arch"
sed 's/^/  /' "$work/out"
check "5 s of an idle viewer cost < 0.05 s of CPU" -- /usr/bin/python3 -c "
import sys
_, a, b, hz, *_ = open('$work/out').read().split()
sys.exit(0 if (int(b) - int(a)) / int(hz) < 0.05 else 1)"

echo "view_test: $fails failure(s)"
[[ $fails -eq 0 ]]
