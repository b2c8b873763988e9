#!/usr/bin/env bash
# tvz convert's range of interest and the checks before its long passes: by default nothing is
# clipped (the range is each field's full [min, max] over the series); a --range, in values or
# percentiles, clips on request, and convert, info and verify then report the max error over
# every voxel beside the bound inside the range. Options, outputs and bounds that cannot be met
# are refused before any pass over the input; the summary's wording and the progress lines.
# Usage: range_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

cd "$work"
expect_rc 0 "synth lamb-oseen" -- "$tvz" --quiet synth lamb-oseen -o lo/dataset.json --dims 24,20,16 --steps 3

# 1. The default: the full range, no voxel clipped, the max error over all voxels within the bound.
expect_rc 0 "convert with the default range" -- "$tvz" --quiet convert lo/dataset.json -o full.tvz --fields lambda2 --error 1e-3r --block 8 --temporal none
expect_grep out "full" "the summary names the range choice"
expect_grep out "all voxels" "the summary has the max error over all voxels"
expect_grep out "(codes)" "the tolerance column states its unit"
expect_rc 0 "info --json of the full-range archive" -- "$tvz" info --json full.tvz
check "range_kind full, no voxel clipped, max error over all voxels within the bound" -- /usr/bin/python3 -c "
import json; f = json.load(open('$work/out'))['fields'][0]
assert f['range_kind'] == 'full' and 'range_spec' not in f, f
assert f['clipped_voxels'] == 0, f
assert 0 < f['max_error_all_voxels'] <= f['error_bound'] and f['max_error_all_voxels'] == f['max_error_in_range'], f"
expect_rc 0 "verify --json the full-range archive" -- "$tvz" --quiet verify --json full.tvz --against lo/dataset.json
check "verify: nothing clipped, the all-voxel error equals the in-range error, and the range is the data's [min, max]" -- /usr/bin/python3 -c "
import json; j = json.load(open('$work/out')); f = j['fields'][0]
assert j['within_bounds']
for s in f['steps']:
    assert s['clamped_voxels'] == 0 and abs(s['max_abs_error_all_voxels'] - s['max_abs_error']) <= 1e-6 * f['error_bound'], s
assert max(s['max_abs_error_all_voxels'] for s in f['steps']) <= f['error_bound'] * (1 + 1e-6), f"

# 2. Percentiles on request: 1 % clipped, reported in convert, info and verify, with an error
#    over all voxels far above the bound inside the range.
expect_rc 0 "convert --range lambda2=p0.5:p99.5" -- "$tvz" --quiet convert lo/dataset.json -o pct.tvz --fields lambda2 --error 1e-3r --block 8 --temporal none --range lambda2=p0.5:p99.5
expect_grep out "p0.5:p99.5" "the summary names the --range"
cp out pct_summary
check "the summary's clipped count and all-voxel error exceed zero and the bound" -- /usr/bin/python3 -c "
rows = [l.split() for l in open('$work/pct_summary') if l.split()[:1] == ['lambda2']]
assert len(rows) == 1, rows
r = rows[0]  # field lo hi range tolerance bound max-in-range max-all bits/vox clipped (pct)
bound, inr, allv, clipped = float(r[5]), float(r[6]), float(r[7]), int(r[9])
assert inr <= bound and allv > 10 * bound and clipped > 0, r"
expect_rc 0 "info of the clipped archive" -- "$tvz" info pct.tvz
expect_grep out "voxels clipped" "info names the clipped voxels"
expect_grep out "over all voxels" "info prints the max error over all voxels"
expect_grep out "range: --range lambda2=p0.5:p99.5" "info names the --range"
expect_rc 0 "info --json of the clipped archive" -- "$tvz" info --json pct.tvz
cp out pct_info.json
check "info --json: percentiles, clipped voxels, max error over all voxels above the bound" -- /usr/bin/python3 -c "
import json; f = json.load(open('$work/pct_info.json'))['fields'][0]
assert f['range_kind'] == 'percentiles' and f['range_spec'] == 'p0.5:p99.5', f
assert f['clipped_voxels'] > 0.005 * 24 * 20 * 16 * 3, f
assert f['max_error_in_range'] <= f['error_bound'] < f['max_error_all_voxels'], f"
expect_rc 0 "verify the clipped archive (the bound holds inside the range)" -- "$tvz" --quiet verify pct.tvz --against lo/dataset.json
expect_grep out "all voxels" "verify's table has the error over all voxels"
expect_rc 0 "verify --json the clipped archive" -- "$tvz" --quiet verify --json pct.tvz --against lo/dataset.json
check "verify: its clipped count and all-voxel error match what convert stored" -- /usr/bin/python3 -c "
import json; v = json.load(open('$work/out'))['fields'][0]; i = json.load(open('$work/pct_info.json'))['fields'][0]
assert sum(s['clamped_voxels'] for s in v['steps']) == i['clipped_voxels'], (v, i)
m = max(s['max_abs_error_all_voxels'] for s in v['steps'])
assert abs(m - i['max_error_all_voxels']) <= 1e-5 * m, (m, i['max_error_all_voxels'])"
# The same through the TSP path (its own accounting of the errors).
expect_rc 0 "convert --temporal tsp with a --range of values" -- "$tvz" --quiet convert lo/dataset.json -o tsp.tvz --fields lambda2,speed --error 1e-3r --block 8 --temporal tsp --range lambda2=-0.5:0
expect_rc 0 "info --json of the TSP archive" -- "$tvz" info --json tsp.tvz
cp out tsp_info.json
expect_rc 0 "verify --json of the TSP archive" -- "$tvz" --quiet verify --json tsp.tvz --against lo/dataset.json
check "TSP: values range recorded, clipped counted, the stored all-voxel error covers verify's" -- /usr/bin/python3 -c "
import json; i = json.load(open('$work/tsp_info.json'))['fields']; v = json.load(open('$work/out'))['fields']
assert i[0]['range_kind'] == 'values' and i[0]['range_spec'] == '-0.5:0' and i[1]['range_kind'] == 'full', i
assert i[0]['clipped_voxels'] == sum(s['clamped_voxels'] for s in v[0]['steps']) > 0 and i[1]['clipped_voxels'] == 0, i
for a, b in zip(i, v):
    m = max(s['max_abs_error_all_voxels'] for s in b['steps'])
    assert m <= a['max_error_all_voxels'] * (1 + 1e-6) + 1e-9, (m, a)"

# 3. Bounds even 24-bit samples cannot meet (finer bounds down to that get wider samples,
#    tests/cli/wide_test.sh): refused with the finest bound possible, before the range pass
#    (relative, or absolute with a --range of values) or right after it.
expect_rc 1 "--error 1e-9r" -- "$tvz" convert lo/dataset.json -o fine.tvz --fields lambda2 --error 1e-9r
expect_grep err "finest is 2.98e-08r" "the message gives the finest relative bound"
expect_grep err "lambda2" "the message names the field"
check "refused before the range pass" -- bash -c "! grep -q 'ranges' '$work/err'"
expect_rc 1 "an absolute bound finer than the grid over a --range of values" -- "$tvz" convert lo/dataset.json -o fine.tvz --fields lambda2 --error 1e-9 --range lambda2=-1:0
expect_grep err "finest is 2.98e-08r = 2.98e-08" "the message gives the finest bound in physical units"
check "refused before the range pass" -- bash -c "! grep -q 'ranges' '$work/err'"
expect_rc 1 "an absolute bound finer than the grid over the measured range" -- "$tvz" convert lo/dataset.json -o fine.tvz --fields lambda2 --error 1e-12 --temporal none
expect_grep err "the finest is" "the message gives the finest bound"
check "refused after the range pass, before reading and coding" -- bash -c "grep -q 'ranges' '$work/err' && ! grep -q '^convert' '$work/err'"
[[ ! -e fine.tvz && ! -e fine.tvz.partial ]] && echo "ok: no output left by a refused bound" || { echo "FAIL: a refused bound left output"; fails=$((fails + 1)); }

# 4. Options and outputs checked before any pass; outputs named by the user's file.
expect_rc 1 "--error 0" -- "$tvz" convert lo/dataset.json -o zero.tvz --error 0
expect_grep err "expected a positive number" "the message says what --error takes"
check "--error 0 refused before the range pass" -- bash -c "! grep -q 'ranges' '$work/err'"
expect_rc 1 "an existing output" -- "$tvz" convert lo/dataset.json -o full.tvz --fields lambda2
expect_grep err "full.tvz: exists; use --force" "the message names the output"
check "an existing output refused before the range pass" -- bash -c "! grep -q 'ranges' '$work/err'"
expect_rc 1 "an output that is not .tvz" -- "$tvz" convert lo/dataset.json -o e1.vti --fields lambda2
expect_grep err "e1.vti: tvz convert writes a .tvz archive" "the message says convert writes .tvz"
[[ ! -e e1.vti ]] && echo "ok: nothing written under the .vti name" || { echo "FAIL: e1.vti written"; fails=$((fails + 1)); }
for t in tsp none; do
  expect_rc 0 "convert into a missing folder (--temporal $t)" -- "$tvz" --quiet convert lo/dataset.json -o nodir_$t/sub/e1.tvz --fields lambda2 --block 8 --temporal $t
  [[ -s nodir_$t/sub/e1.tvz ]] && echo "ok: the folder was made" || { echo "FAIL: no nodir_$t/sub/e1.tvz"; fails=$((fails + 1)); }
done
expect_rc 0 "decode into a missing folder" -- "$tvz" --quiet decode full.tvz -o dec/l2.vti
[[ -s dec/l2.vti ]] && echo "ok: decode made the folder" || { echo "FAIL: no dec/l2.vti"; fails=$((fails + 1)); }

# 5. Wording: one step and one field in the singular; progress lines that end at 100 % and
#    say no "0.27/1".
expect_rc 0 "synth one step" -- "$tvz" --quiet synth lamb-oseen -o one/dataset.json --dims 12,10,8 --steps 1
expect_rc 0 "convert one step, one field" -- "$tvz" --quiet convert one/dataset.json -o one.tvz --fields lambda2 --block 8
expect_grep out ", 1 step, 1 field$" "singular step and field"
expect_rc 0 "convert --temporal tsp with progress" -- "$tvz" convert lo/dataset.json -o prog.tvz --fields lambda2 --block 8 --temporal tsp
expect_grep err "code time tree: 100%" "the time-tree progress ends at 100 %"
check "the time-tree progress shows no fraction of 1" -- bash -c "! grep 'code time tree' '$work/err' | grep -q '/1 '"
expect_rc 0 "verify with progress" -- "$tvz" verify prog.tvz --against lo/dataset.json
expect_grep err "compare with lo/dataset.json: 100%" "verify's progress ends at 100 %"
expect_grep err "3/3 steps" "verify counts every step"

# 6. A misspelt option gets the nearest one.
expect_rc 1 "--feilds" -- "$tvz" convert lo/dataset.json -o x.tvz --feilds lambda2
expect_grep err "did you mean --fields?" "the message suggests --fields"
expect_rc 1 "--eror=1e-3r" -- "$tvz" convert lo/dataset.json -o x.tvz --eror=1e-3r
expect_grep err "did you mean --error?" "the message suggests --error"
expect_rc 1 "an option nothing is near" -- "$tvz" verify full.tvz --zzzzzzzz
expect_grep err "unknown option --zzzzzzzz for tvz verify" "the message names the option and the command"

# 7. A stretched wall grid: spacing per axis in the summary, a warning naming --grid.
expect_rc 0 "synth a stretched boundary layer" -- "$tvz" --quiet synth boundary-layer -o bl/dataset.json --dims 40 24 16 --steps 1
expect_rc 0 "convert it at the input's counts" -- "$tvz" --quiet convert bl/dataset.json -o bl.tvz --fields udist --block 8
expect_grep out "grid spacing, input (rectilinear" "the summary states the input spacing"
expect_grep out "warning: the uniform grid is coarser than the finest input spacing" "the summary warns"
expect_grep out "\-\-grid X,Y,Z" "the warning names --grid"
expect_rc 0 "convert a uniform input" -- "$tvz" --quiet convert lo/dataset.json -o lo_grid.tvz --fields lambda2 --block 8
check "no warning on a uniform input at its own counts" -- bash -c "! grep -q 'warning' '$work/out'"

echo "range_test: $fails failure(s)"
exit $((fails > 0))
