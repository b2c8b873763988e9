#!/usr/bin/env bash
# End-to-end checks of transfer functions in `tvz render` (the same parsing serves `tvz view`):
# presets placed with the field's statistics (q=vortex shows no Q < 0 and warns about nothing;
# a preset on a field it is not made for warns once, naming the field), ParaView colour maps
# stretched over the field's range unless :own-range is given (then a map that misses the
# field's range warns), and tvz TF JSON of the wrong shape refused naming the file, the key and
# the expected shape. Usage: tf_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

cd "$work"
for sub in render view; do
  expect_rc 0 "$sub --help" -- "$tvz" "$sub" --help
  expect_grep out "own-range" "$sub --help documents :own-range"
  expect_grep out "sigma" "$sub --help says presets are placed in standard deviations"
done

expect_rc 0 "synth a small boundary layer" -- "$tvz" --quiet synth boundary-layer -o bl/dataset.json --dims 64 24 16 --steps 3
expect_rc 0 "convert lambda2, q, udist" -- "$tvz" --quiet convert bl/dataset.json -o bl.tvz --fields lambda2,q,udist --error 1e-3r --block 8
render() {  # render STEM [options...]: one small frame and its stats
  local stem=$1; shift
  "$tvz" --quiet render bl.tvz --size 32x24 --light off --out "$stem.png" --stats "$stem.json" "$@"
}
# loaded STATS: blocks loaded (level > 0) in the first frame
loaded() { /usr/bin/python3 -c "import json,sys; l=json.load(open(sys.argv[1]))['frames'][0]['lod']; print(l['blocks'] - l['blocks_per_level'].get('0', 0))" "$1"; }

expect_rc 0 "q=vortex" -- render q --tf q=vortex
check "q=vortex warns about nothing" -- test ! -s "$work/err"
expect_rc 0 "lambda2=vortex" -- render l2 --tf lambda2=vortex
check "lambda2=vortex warns about nothing" -- test ! -s "$work/err"
check "the lambda2 vortex preset shows some blocks, not all" -- /usr/bin/python3 -c "
import json; l=json.load(open('l2.json'))['frames'][0]['lod']; n=l['blocks']-l['blocks_per_level'].get('0',0); assert 0 < n < l['blocks'], l"
expect_rc 0 "udist=vortex over every step" -- render uv --tf udist=vortex --time all
expect_grep err "warning: --tf udist=vortex" "a preset on a field it is not made for warns"
expect_grep err '"udist"' "the warning names the field"
check "the warning is given once, not per frame" -- test "$(grep -c warning "$work/err")" -eq 1

# ParaView's "Cool to Warm" over 0..1 whose opacity points show only the top tenth of the map.
cat > cool.json <<'JSON'
[{"ColorSpace": "Diverging", "Name": "Cool to Warm", "NanColor": [1, 1, 0],
  "RGBPoints": [0, 0.23, 0.299, 0.754, 0.5, 0.865, 0.865, 0.865, 1, 0.706, 0.016, 0.15],
  "Points": [0, 0, 0.5, 0, 0.9, 0, 0.5, 0, 1, 1, 0.5, 0]}]
JSON
expect_rc 0 "a ParaView map is stretched over the field's range" -- render pv --tf udist=cool.json
check "the stretched map shows the strongest u' > 0" -- test "$(loaded pv.json)" -gt 0
expect_rc 0 "udist=cool.json:own-range" -- render own --tf udist=cool.json:own-range
check "at its own values (u' < 0.9 everywhere) the map shows nothing" -- test "$(loaded own.json)" -eq 0
sed 's/"RGBPoints": \[0,/"RGBPoints": [10,/; s/0.5, 0.865/10.5, 0.865/; s/ 1, 0.706/ 11, 0.706/; s/"Points": .*/"Points": [10, 1, 0.5, 0, 11, 1, 0.5, 0]}]/' cool.json > farmap.json
expect_rc 0 "a map far from the field's range at its own values" -- render far --tf udist=farmap.json:own-range
expect_grep err "does not overlap" "a map that misses the field's range warns"
expect_grep err "farmap.json" "the warning names the file"
expect_rc 0 "the same map stretched" -- render farfit --tf udist=farmap.json
check "stretched, it does not warn" -- test ! -s "$work/err"

# tvz TF JSON of the wrong shape.
echo '{"points": {"value": 0, "rgba": [1, 0, 0, 1]}}' > shape.json
expect_rc 1 "points as an object" -- render x --tf udist=shape.json
expect_grep err "shape.json" "the message names the file"
expect_grep err '"points" must be a non-empty array' "the message names the key and the expected shape"
check "no library exception text" -- bash -c "! grep -q 'json.exception' '$work/err'"
echo '[{"RGBPoints": [0, 1, 1]}]' > short.json
expect_rc 1 "RGBPoints not in quadruples" -- render x --tf udist=short.json
expect_grep err '"RGBPoints" must be a flat array of numbers, x, r, g, b quadruples' "the message names the key and the shape"
expect_rc 1 "a missing file with :own-range" -- render x --tf udist=nothere.json:own-range
expect_grep err "nothere.json is neither a preset" "the message names the file without the suffix"

if ((fails)); then echo "$fails check(s) failed"; exit 1; fi
echo "all TF checks passed"
