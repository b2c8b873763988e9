#!/usr/bin/env bash
# End-to-end checks of the image overlay of `tvz render` (--legend, --label, --axes) on a small
# two-field archive: the help lists the flags; without them the frame and its stats are what they
# always were (no "overlay" key, bit-identical PNG and EXR across runs); each flag changes pixels
# only inside the region --stats reports for it, and that region lies in its corner (label top
# left, legends bottom right) or, for the axes, around the projected box; the ink follows the
# background (light on black, dark on white); the label changes from step to step; EXR frames
# carry the overlay too. Usage: overlay_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

cd "$work"
expect_rc 0 "render --help" -- "$tvz" render --help
for flag in --legend --label --axes; do expect_grep out "$flag" "render --help lists $flag"; done
expect_grep out "x streamwise (red)" "render --help says what --axes draws"

expect_rc 0 "synth a small boundary layer" -- "$tvz" --quiet synth boundary-layer -o bl/dataset.json --dims 48 24 16 --steps 3
expect_rc 0 "convert two fields" -- "$tvz" --quiet convert bl/dataset.json -o bl.tvz --fields lambda2,udist --error 1e-3r --block 8

render() {  # render NAME [extra...]: step 1, both fields, 256 x 192, stats NAME.json
  local name=$1; shift
  "$tvz" --quiet render bl.tvz --time 1 --size 256x192 --tf lambda2=vortex --tf udist=disturbance --out "$name.png" --stats "$name.json" "$@"
}
expect_rc 0 "render without overlay" -- render plain
expect_rc 0 "render without overlay again" -- render plain2
check "frames without overlay are bit-identical across runs" -- cmp -s plain.png plain2.png
expect_rc 0 "render --label" -- render label --label
expect_rc 0 "render --legend" -- render legend --legend
expect_rc 0 "render --axes" -- render axes --axes
expect_rc 0 "render --legend --label --axes" -- render all --legend --label --axes
expect_rc 0 "render --legend --label --axes on white" -- render white --legend --label --axes --background white
expect_rc 0 "render on white without overlay" -- render white_plain --background white

# compare.py PLAIN.png WITH.png WITH.json PARTS: the changed pixels lie inside the reported
# regions of PARTS (label, legend, axes), each region holds changed pixels and sits where it should.
cat >compare.py <<'PY'
import json, struct, sys, zlib

def read_png(path):
    d = open(path, "rb").read()
    assert d[:8] == b"\x89PNG\r\n\x1a\n", path
    i, idat = 8, b""
    while i < len(d):
        n, = struct.unpack(">I", d[i:i + 4]); kind = d[i + 4:i + 8]; c = d[i + 8:i + 8 + n]; i += 12 + n
        if kind == b"IHDR": w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", c)
        elif kind == b"IDAT": idat += c
    assert depth == 8 and ctype == 6 and interlace == 0, (path, depth, ctype, interlace)
    raw, stride, prev, rows, p = zlib.decompress(idat), w * 4, bytearray(w * 4), [], 0
    for _ in range(h):
        f, line = raw[p], bytearray(raw[p + 1:p + 1 + stride]); p += 1 + stride
        for x in range(stride):
            a = line[x - 4] if x >= 4 else 0; b = prev[x]; c = prev[x - 4] if x >= 4 else 0
            if f == 1: line[x] = (line[x] + a) & 255
            elif f == 2: line[x] = (line[x] + b) & 255
            elif f == 3: line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line)); prev = line
    return w, h, rows

def main():
    plain_png, with_png, with_json, parts = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(",")
    w, h, a = read_png(plain_png)
    w2, h2, b = read_png(with_png)
    assert (w, h) == (w2, h2)
    ov = json.load(open(with_json))["frames"][0]["overlay"]
    regions = {"label": [ov["label"]] if ov["label"] else [], "legend": [r for r in ov["legend"] if r], "axes": [ov["axes"]] if ov["axes"] else []}
    for part in ("label", "legend", "axes"):
        assert bool(regions[part]) == (part in parts), (part, ov)
    inside = lambda x, y, r: r[0] <= x < r[2] and r[1] <= y < r[3]
    allowed = [r for p in parts for r in regions[p]]
    changed = [(x, y) for y in range(h) for x in range(w) if a[y][4 * x:4 * x + 4] != b[y][4 * x:4 * x + 4]]
    outside = [(x, y) for x, y in changed if not any(inside(x, y, r) for r in allowed)]
    assert not outside, ("pixels changed outside the reported regions", outside[:5], ov)
    for r in allowed:
        assert 0 <= r[0] < r[2] <= w and 0 <= r[1] < r[3] <= h, r
        assert any(inside(x, y, r) for x, y in changed), ("a reported region without a change", r)
    if "label" in parts:
        r = regions["label"][0]
        assert r[2] <= w // 2 and r[3] <= h // 4, ("label not in the top-left corner", r)
    if "legend" in parts:
        assert len(regions["legend"]) == 2, ov
        for r in regions["legend"]:
            assert r[0] >= w // 2 and r[1] >= h // 2, ("legend not in the bottom-right corner", r)
        assert regions["legend"][0][3] <= regions["legend"][1][1] + 1, ("the first field's legend is not above the second's", ov)
    if "axes" in parts:
        r = regions["axes"][0]
        assert (r[2] - r[0]) * (r[3] - r[1]) > w * h // 4, ("the axes cover less than the fitted box would", r)
    print("changed", len(changed), "pixels, all inside", allowed)

if __name__ == "__main__":
    main()
PY
overlay_py() { /usr/bin/python3 compare.py "$@"; }
check "--label changes only the label's region, top left" -- overlay_py plain.png label.png label.json label
check "--legend changes only the legends' regions, bottom right" -- overlay_py plain.png legend.png legend.json legend
check "--axes changes only the region around the box" -- overlay_py plain.png axes.png axes.json axes
check "all three change only their regions" -- overlay_py plain.png all.png all.json label,legend,axes
check "on white, too" -- overlay_py white_plain.png white.png white.json label,legend,axes
check "no overlay key in the stats without the flags" -- /usr/bin/python3 -c "
import json
assert all('overlay' not in f for f in json.load(open('$work/plain.json'))['frames'])"

# The ink follows the background: light text on black, dark on white, in the label's region.
cat >ink.py <<'PY'
import json, sys
from compare import read_png  # ink.py PNG JSON light|dark
w, h, rows = read_png(sys.argv[1])
r = json.load(open(sys.argv[2]))["frames"][0]["overlay"]["label"]
vals = [rows[y][4 * x] for y in range(r[1], r[3]) for x in range(r[0], r[2])]
if sys.argv[3] == "light": assert max(vals) >= 230, max(vals)
else: assert min(vals) <= 25, min(vals)
PY
check "light ink on black" -- /usr/bin/python3 ink.py all.png all.json light
check "dark ink on white" -- /usr/bin/python3 ink.py white.png white.json dark

# A series: the label shows each step's time, so the frames differ in the label's region.
expect_rc 0 "render --time all --label" -- "$tvz" --quiet render bl.tvz --time all --size 256x192 --out seq/f.png --label --stats seq.json
check "the label differs from step to step" -- /usr/bin/python3 -c "
import json
from compare import read_png
frames = json.load(open('$work/seq.json'))['frames']
imgs = [read_png('$work/seq/f_%04d.png' % f['step'])[2] for f in frames]
r = frames[0]['overlay']['label']
crop = lambda rows: [rows[y][4 * r[0]:4 * r[2]] for y in range(r[1], r[3])]
assert len(frames) == 3 and crop(imgs[0]) != crop(imgs[1]) != crop(imgs[2])"

# EXR frames carry the overlay too; without the flags they are bit-identical across runs.
expect_rc 0 "render EXR without overlay" -- "$tvz" --quiet render bl.tvz --time 1 --size 64x40 --out e1.exr
expect_rc 0 "render EXR without overlay again" -- "$tvz" --quiet render bl.tvz --time 1 --size 64x40 --out e2.exr
expect_rc 0 "render EXR with the overlay" -- "$tvz" --quiet render bl.tvz --time 1 --size 64x40 --out e3.exr --label --legend --axes
check "EXR without overlay is bit-identical across runs" -- cmp -s e1.exr e2.exr
check "EXR frames carry the overlay" -- bash -c "! cmp -s e1.exr e3.exr"

echo "$fails failure(s)"
[[ $fails -eq 0 ]]
