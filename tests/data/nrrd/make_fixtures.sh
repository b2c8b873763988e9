#!/bin/sh
# Regenerates the NRRD fixtures in this folder with teem's unu (Debian package teem-apps, command
# teem-unu) from raw arrays written by numpy. Every array holds a known pattern so the tests can
# check exact values: scalar(x, y, z) = x + 10 y + 100 z (+ 1000 t for the time series) on a
# 5 x 4 x 3 grid, vector component c = scalar + 1000 c.
# Usage: sh tests/data/nrrd/make_fixtures.sh   (from anywhere; writes next to this script)
set -eu
cd "$(dirname "$0")"
UNU=${UNU:-teem-unu}
PY=${PY:-/usr/bin/python3}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

$PY - "$TMP" <<'PYEOF'
import sys
import numpy as np
out = sys.argv[1]
z, y, x = np.meshgrid(np.arange(3), np.arange(4), np.arange(5), indexing="ij")
s = (x + 10 * y + 100 * z).astype(np.float64)
s.astype("<f4").tofile(out + "/f32.raw")
s.astype(">f4").tofile(out + "/f32be.raw")
s.astype("<f8").tofile(out + "/f64.raw")
s.astype("<u2").tofile(out + "/u16.raw")
(s - 150).astype(">i2").tofile(out + "/i16be.raw")
v = np.stack([s + 1000 * c for c in range(3)], axis=-1)  # component axis fastest
v.astype("<f4").tofile(out + "/vec.raw")
t = np.stack([s + 1000 * k for k in range(2)])           # time axis slowest
t.astype("<f4").tofile(out + "/time.raw")
for k in range(3):                                        # one z slice per file
    s[k].astype("<f4").tofile(out + "/slice%d.raw" % k)
with open(out + "/skip.raw", "wb") as f:                  # 2 text lines + 16 junk bytes first
    f.write(b"junk line one\njunk line two\n" + bytes(range(16)) + s.astype("<f4").tobytes())
PYEOF

# Attached, raw, spacings (no space): the simplest teem output.
$UNU make -i "$TMP/f32.raw" -t float -s 5 4 3 -sp 0.5 1 2 -c temperature -o scalar_raw.nrrd
# Attached, gzip, space directions + origin.
$UNU make -i "$TMP/f32.raw" -t float -s 5 4 3 -spc 3 -orig "(1,2,3)" \
  -dirs "(0.5,0,0) (0,1,0) (0,0,2)" -c pressure -o "$TMP/dirs.nrrd"
$UNU save -i "$TMP/dirs.nrrd" -f nrrd -e gzip -o scalar_gzip.nrrd
# Detached header + raw data file, u16.
cp "$TMP/u16.raw" detached_u16.raw
$UNU make -h -i detached_u16.raw -t ushort -s 5 4 3 -sp 1 2 3 -o detached_u16.nhdr
# Big-endian int16, attached.
$UNU make -i "$TMP/i16be.raw" -t short -en big -s 5 4 3 -o "$TMP/be_in.nrrd"
$UNU save -i "$TMP/be_in.nrrd" -f nrrd -e raw -en big -o bigendian_i16.nrrd
# Big-endian float, gzip.
$UNU make -i "$TMP/f32be.raw" -t float -en big -s 5 4 3 -o "$TMP/bef.nrrd"
$UNU save -i "$TMP/bef.nrrd" -f nrrd -e gzip -en big -o bigendian_f32_gzip.nrrd
# 3-vector field, component axis first.
$UNU make -i "$TMP/vec.raw" -t float -s 3 5 4 3 -k vector domain domain domain -spc 3 \
  -orig "(-1,0,0.5)" -dirs "none (0.25,0,0) (0,0.25,0) (0,0,0.25)" -c velocity -o vector_f32.nrrd
# Double, ascii encoding.
$UNU make -i "$TMP/f64.raw" -t double -s 5 4 3 -sp 1 1 1 -o "$TMP/f64.nrrd"
$UNU save -i "$TMP/f64.nrrd" -f nrrd -e ascii -o double_ascii.nrrd
# Double, hex encoding.
$UNU save -i "$TMP/f64.nrrd" -f nrrd -e hex -o double_hex.nrrd
# Time series: a 4th axis of kind time, 2 steps, spacing 0.5 starting at 10.
$UNU make -i "$TMP/time.raw" -t float -s 5 4 3 2 -k domain domain domain time -sp 1 1 1 0.5 \
  -o "$TMP/time.nrrd"
$UNU axinfo -i "$TMP/time.nrrd" -a 3 -mm 10 10.5 -o time_f32.nrrd
# Detached, one file per z slice: LIST and printf-style range.
for k in 0 1 2; do cp "$TMP/slice$k.raw" "slice$k.raw"; done
$UNU make -h -i slice0.raw slice1.raw slice2.raw -t float -s 5 4 3 -o slices_list.nhdr
$UNU make -h -i "slice%d.raw" 0 2 1 -t float -s 5 4 3 -o slices_pattern.nhdr
# Detached with line skip and byte skip.
cp "$TMP/skip.raw" skip.raw
$UNU make -h -i skip.raw -t float -s 5 4 3 -ls 2 -bs 16 -o skip.nhdr
# 3-vector field without kinds, as `unu make -s 3 X Y Z` writes it: read as a vector field, with
# a notice.
$UNU make -i "$TMP/vec.raw" -t float -s 3 5 4 3 -o vector_nokinds.nrrd

# Must-reject layouts, in ../reject/nrrd (listed in its EXPECTED). Without kinds these stay
# ambiguous: a first axis of 3 that has a spacing or a space direction (measured in space, so
# perhaps x of a time series), a first axis of another size (a time series or a 5-vector?), a
# 3-sample axis last, and any dimension but 4.
REJ=../reject/nrrd
$UNU make -i "$TMP/vec.raw" -t float -s 3 5 4 3 -sp 1 1 1 1 -o $REJ/ambiguous_4d.nrrd
$UNU make -i "$TMP/vec.raw" -t float -s 3 5 4 3 -spc 3 -dirs "(1,0,0) (0,1,0) (0,0,1) none" \
  -o $REJ/ambiguous_4d_direction_first.nrrd
$UNU make -i "$TMP/time.raw" -t float -s 5 4 3 2 -o $REJ/ambiguous_4d_first_axis_5.nrrd
$UNU make -i "$TMP/vec.raw" -t float -s 5 4 3 3 -o $REJ/ambiguous_4d_three_last.nrrd
$UNU make -i "$TMP/vec.raw" -t float -s 3 5 4 3 1 -o $REJ/ambiguous_5d.nrrd
# A detached header whose sizes need more bytes than its data file holds (two of three slices):
# the error must name the header, where the sizes are.
cp "$TMP/slice0.raw" $REJ/lying_sizes.raw
cat "$TMP/slice1.raw" >> $REJ/lying_sizes.raw
$UNU make -h -i lying_sizes.raw -t float -s 5 4 3 -o $REJ/lying_sizes.nhdr
