#!/usr/bin/env bash
# End-to-end checks of `tvz features`: every output type, series keep their time values (one
# raw + JSON descriptor, a ParaView .pvd for .vti), output folders are made, and an output that
# would overwrite the input's own files is refused before anything is written.
# Usage: features_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

expect_rc 0 "synth lamb-oseen, 3 steps" -- "$tvz" --quiet synth lamb-oseen -o "$work/lo/dataset.json" --dims 10,9,8 --steps 3
sums_before=$(cd "$work/lo" && md5sum ./*)

# A series to .raw: one descriptor for all steps, with the input's times, read back as a series.
expect_rc 0 "features of a series to .raw" -- "$tvz" --quiet features "$work/lo/dataset.json" -o "$work/f/series.raw" --fields lambda2,q
expect_rc 0 "info --json of the written descriptor" -- "$tvz" --quiet info --json "$work/f/series.json"
check "the .raw series is one dataset with the input's times and both features" -- /usr/bin/python3 - "$work/out" "$work/lo/dataset.json" <<'PY'
import json, sys
j, src = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert j["steps"] == 3 and j["times"] == src["time"], (j["times"], src["time"])
assert [f["name"] for f in j["fields"]] == ["lambda2", "q"], j["fields"]
assert j["dims"] == [10, 9, 8] and j["grid"] == "uniform"
PY

# A series to .vti: numbered files plus a .pvd with the times, which tvz reads back.
expect_rc 0 "features of a series to .vti" -- "$tvz" --quiet features "$work/lo/dataset.json" -o "$work/v/deep/series.vti" --fields speed,udist:x
check "numbered .vti files in a folder made for them" -- test -s "$work/v/deep/series_0000.vti" -a -s "$work/v/deep/series_0002.vti"
expect_rc 0 "info --json of the .pvd" -- "$tvz" --quiet info --json "$work/v/deep/series.pvd"
check "the .pvd lists the steps with the input's times" -- /usr/bin/python3 - "$work/out" "$work/lo/dataset.json" <<'PY'
import json, sys
j, src = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))
assert j["format"] == "pvd" and j["steps"] == 3 and j["times"] == src["time"], j["times"]
assert [f["name"] for f in j["fields"]] == ["speed", "udist_x"], j["fields"]
PY

# NRRD: one file per step and feature. One step with --time: a single file, no step suffix.
expect_rc 0 "features of a series to .nrrd" -- "$tvz" --quiet features "$work/lo/dataset.json" -o "$work/n/f.nrrd" --fields lambda2,vorticity
check "one NRRD per step and feature" -- test -s "$work/n/f_0002_vorticity.nrrd" -a -s "$work/n/f_0000_lambda2.nrrd"
expect_rc 0 "one step to .vti" -- "$tvz" --quiet features "$work/lo/dataset.json" -o "$work/one.vti" --fields udist:x --time 1
check "one step writes one file and no collection" -- test -s "$work/one.vti" -a ! -e "$work/one.pvd"

# Outputs beside the input with its own names: refused, the input untouched.
expect_rc 1 "an output over the input's step files is refused" -- "$tvz" --quiet features "$work/lo/dataset.json" -o "$work/lo/dataset.raw" --fields lambda2
expect_grep err "would overwrite" "the message says the input would be overwritten"
expect_grep err "dataset_0000.raw" "the message names the file"
sum_one=$(md5sum < "$work/one.vti")
expect_rc 1 "an output over the input file itself is refused" -- "$tvz" --quiet features "$work/one.vti" -o "$work/one.vti" --fields udist_x
expect_grep err "would overwrite" "the message says why"
check "the single input file is unchanged" -- test "$(md5sum < "$work/one.vti")" = "$sum_one"
check "the input files are unchanged" -- test "$(cd "$work/lo" && md5sum ./*)" = "$sums_before"

if ((fails)); then echo "$fails check(s) failed"; exit 1; fi
echo "all features checks passed"
