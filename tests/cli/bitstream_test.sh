#!/usr/bin/env bash
# Block bitstream versions end to end (codec/README.md): `tvz convert --bitstream 2` writes
# version-2 streams (averaged coarse levels), recorded in the archive's codec metadata; both
# versions verify, per-step and TSP; the full-resolution decode of a version-2 archive is bit for
# bit the version-1 one; a coarse decode of version 2 is much closer to the box means of the full
# decode than version 1's point samples; version 1 (the default) archives read as before; a
# version other than 1 or 2 exits 1 naming the option. Usage: bitstream_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

cd "$work"
expect_rc 0 "convert --help lists --bitstream" -- "$tvz" convert --help
expect_grep out "--bitstream" "convert --help lists --bitstream"
expect_rc 0 "synth a small boundary layer" -- "$tvz" --quiet synth boundary-layer -o bl/dataset.json --dims 40 24 16 --steps 3
common=(--fields lambda2 --error 1e-3r --block 8)
expect_rc 0 "convert, default bitstream" -- "$tvz" --quiet convert bl/dataset.json -o v1.tvz "${common[@]}" --temporal none
expect_rc 0 "convert --bitstream 2" -- "$tvz" --quiet convert bl/dataset.json -o v2.tvz "${common[@]}" --temporal none --bitstream 2
expect_rc 0 "convert --bitstream 2 --temporal tsp" -- "$tvz" --quiet convert bl/dataset.json -o v2tsp.tvz "${common[@]}" --temporal tsp --bitstream 2
expect_rc 1 "convert --bitstream 3" -- "$tvz" --quiet convert bl/dataset.json -o v3.tvz "${common[@]}" --bitstream 3
expect_grep err "bitstream" "the message names --bitstream"
check "no archive for --bitstream 3" -- test ! -e v3.tvz

codec_version() { "$tvz" info --json --no-ranges "$1" | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["codec"]["version"])'; }
check "v1.tvz records codec version 1" -- test "$(codec_version v1.tvz)" = 1
check "v2.tvz records codec version 2" -- test "$(codec_version v2.tvz)" = 2
check "v2tsp.tvz records codec version 2" -- test "$(codec_version v2tsp.tvz)" = 2
for a in v1 v2 v2tsp; do
  expect_rc 0 "verify $a against the input" -- "$tvz" --quiet verify $a.tvz --against bl/dataset.json
done

for t in 0 2; do
  expect_rc 0 "decode v1 step $t" -- "$tvz" --quiet decode v1.tvz --time $t -o v1_full_$t.raw
  expect_rc 0 "decode v2 step $t" -- "$tvz" --quiet decode v2.tvz --time $t -o v2_full_$t.raw
  check "full level of v2 is bit for bit v1's (step $t)" -- cmp -s v1_full_$t.raw v2_full_$t.raw
done
for lv in 2 4; do
  for a in v1 v2 v2tsp; do
    expect_rc 0 "decode $a level $lv" -- "$tvz" --quiet decode $a.tvz --time 2 --level $lv -o ${a}_l$lv.raw
  done
  # RMS distance of each coarse decode to the box means of the full decode: v2 (per-step and
  # TSP) at most half of v1's point samples.
  check "level $lv: v2 cell means beat v1 point samples by 2x" -- /usr/bin/python3 - v1_full_2.raw v1_l$lv.raw v2_l$lv.raw v2tsp_l$lv.raw $lv <<'PY'
import struct, sys, math
full_path, p1, p2, p3, level = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
nx, ny, nz, B = 40, 24, 16, 8
s = B // level
def load(p):
    b = open(p, "rb").read()
    return struct.unpack("<%df" % (len(b) // 4), b)
full = load(full_path)
cx, cy, cz = nx // s, ny // s, nz // s
means = []
for k in range(cz):
    for j in range(cy):
        for i in range(cx):
            acc = 0.0
            for z in range(s):
                for y in range(s):
                    for x in range(s):
                        acc += full[((k * s + z) * ny + j * s + y) * nx + i * s + x]
            means.append(acc / s ** 3)
def rms(p):
    v = load(p)
    assert len(v) == len(means), (p, len(v), len(means))
    return math.sqrt(sum((a - b) ** 2 for a, b in zip(v, means)) / len(means))
r1, r2, r3 = rms(p1), rms(p2), rms(p3)
print("level", level, "rms v1", r1, "v2", r2, "v2 tsp", r3)
sys.exit(0 if r2 <= 0.5 * r1 and r3 <= 0.5 * r1 else 1)
PY
done
# Rendering a version-2 archive under a byte budget (coarse levels chosen) works like version 1.
for a in v1 v2 v2tsp; do
  expect_rc 0 "render $a at a coarse LOD" -- "$tvz" --quiet render $a.tvz --backend cpu --size 48x32 --budget 0.002 --out $a.png
  check "render $a wrote a PNG" -- test -s $a.png
done

if [[ $fails -ne 0 ]]; then echo "$fails --bitstream check(s) failed"; exit 1; fi
echo "all --bitstream checks passed"
