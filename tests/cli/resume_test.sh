#!/usr/bin/env bash
# Interrupted default (--temporal tsp) conversions: convert is killed with SIGKILL in each phase
# (range pass, step reading, coding, writing) through the TVZ_TEST_CRASH_AT hook, and --resume
# finishes it into exactly the bytes of an uninterrupted run; a new convert that finds the
# leftovers stops and lists them (--force starts over); SIGINT (a real `kill -INT`) and SIGTERM
# stop at a durable point with exit 130 / 143, say what they kept, and resume.
# Usage: resume_test.sh PATH/TO/tvz
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

cd "$work"
expect_rc 0 "synth a small boundary layer" -- "$tvz" --quiet synth boundary-layer -o bl/dataset.json --dims 40 24 16 --steps 5
# Same relative paths in every folder, so the provenance in the metadata is the same.
args=(../bl/dataset.json -o t.tvz --fields lambda2,udist --error 1e-3r --block 8)
mkdir -p full
expect_rc 0 "uninterrupted convert" -- bash -c "cd full && '$tvz' --quiet convert ${args[*]}"
expect_grep out "temporal: TSP tree" "the default layout is the temporal one"

resume_case() {  # resume_case NAME HOOK RESUME_PATTERN
  local name=$1 hook=$2 pattern=$3
  mkdir -p "$name"
  (cd "$name" && TVZ_TEST_CRASH_AT=$hook "$tvz" --quiet convert "${args[@]}") >/dev/null 2>&1
  local rc=$?
  check "$name: killed by SIGKILL at $hook (exit $rc)" -- test $rc -eq 137
  check "$name: the kill leaves no archive under the final name" -- test ! -e "$name/t.tvz"
  check "$name: the kill leaves the resumable state" -- test -s "$name/t.tvz.tsp.state"
  expect_rc 1 "$name: a new convert stops at the leftovers" -- bash -c "cd $name && '$tvz' --quiet convert ${args[*]}"
  expect_grep err "t.tvz.tsp.state (" "$name: the leftovers are listed with their sizes"
  expect_grep err "resume it with the same command and --resume, or start over with --force" "$name: the message gives both choices"
  expect_rc 0 "$name: --resume" -- bash -c "cd $name && '$tvz' convert ${args[*]} --resume"
  expect_grep err "$pattern" "$name: resume says where it continues"
  check "$name: resumed archive is byte-identical to the uninterrupted one" -- cmp -s "$name/t.tvz" full/t.tvz
  check "$name: no temporary files left" -- test -z "$(ls "$name" | grep -v '^t.tvz$')"
}
resume_case ranges ranges:2 "the range pass is redone"
resume_case steps steps:3 "ranges known, 2 of 5 steps spilled, 0 of 60 blocks coded"
# Field 0 (30 blocks) is checkpointed at its end, so at least those are not coded again.
resume_case coding coding:40 "5 of 5 steps spilled, [1-9][0-9]* of 60 blocks coded"
resume_case writing writing:2 "resuming t.tvz after 2 complete"
expect_grep err "60 of 60 blocks coded" "writing: coding is not redone"

expect_rc 1 "resume with other options is refused" -- bash -c "mkdir -p other && cd other && (TVZ_TEST_CRASH_AT=steps:2 '$tvz' --quiet convert ${args[*]} >/dev/null 2>&1; exit 0) && '$tvz' --quiet convert ${args[*]/1e-3r/1e-2r} --resume"
expect_grep err "other settings or input" "the refusal says why"
expect_grep err "1e-2r" "the refusal shows the other command line"
expect_rc 0 "--force starts over after a kill" -- bash -c "cd other && '$tvz' convert ${args[*]} --force"
expect_grep err "removed the leftovers" "--force says what it removed"
check "the forced run is byte-identical too" -- cmp -s other/t.tvz full/t.tvz

# SIGINT from outside: the hook stops the process (SIGSTOP) while step 3 is half spilled; the
# test sends SIGINT and continues it. A background job of a script starts with SIGINT ignored
# (which convert respects), so it is started through a wrapper that restores the default.
mkdir -p int
(cd int && TVZ_TEST_CRASH_AT=steps:3:STOP exec /usr/bin/python3 -c "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])" \
   "$tvz" --quiet convert "${args[@]}" >"$work/int.out" 2>"$work/int.err") &
pid=$!
for _ in $(seq 1 200); do
  [[ "$(awk '{print $3}' /proc/$pid/stat 2>/dev/null)" == T ]] && break
  sleep 0.05
done
kill -INT $pid
kill -CONT $pid
wait $pid
rc=$?
check "SIGINT exits with 130 (exit $rc)" -- test $rc -eq 130
cp "$work/int.err" "$work/err"
expect_grep err "interrupted by SIGINT: 3 of 5 steps spilled, 0 of 60 blocks coded" "SIGINT finishes the step and says how far it got"
expect_grep err "t.tvz.steps.tmp (" "SIGINT lists what it kept"
expect_grep err "continue with the same command and --resume, or remove them: rm " "SIGINT says how to go on"
expect_rc 0 "resume after SIGINT" -- bash -c "cd int && '$tvz' convert ${args[*]} --resume"
expect_grep err "3 of 5 steps spilled" "resume continues after the spilled steps"
check "archive resumed after SIGINT is byte-identical" -- cmp -s int/t.tvz full/t.tvz

mkdir -p term
expect_rc 143 "SIGTERM while coding exits with 143" -- bash -c "cd term && TVZ_TEST_CRASH_AT=coding:5:TERM exec '$tvz' --quiet convert ${args[*]}"
expect_grep err "interrupted by SIGTERM: 5 of 5 steps spilled" "SIGTERM says how far it got"
expect_rc 0 "resume after SIGTERM" -- bash -c "cd term && '$tvz' --quiet convert ${args[*]} --resume"
check "archive resumed after SIGTERM is byte-identical" -- cmp -s term/t.tvz full/t.tvz

# A killed --temporal none run: its partial archive is a leftover too.
mkdir -p none
(cd none && TVZ_TEST_CRASH_AFTER_STEPS=2 "$tvz" --quiet convert "${args[@]}" --temporal none >/dev/null 2>&1)
expect_rc 1 "a new convert stops at a partial archive" -- bash -c "cd none && '$tvz' --quiet convert ${args[*]} --temporal none"
expect_grep err "t.tvz.partial.journal (" "the partial archive's journal is listed"
expect_rc 1 "--resume of a tsp run finds no tsp state" -- bash -c "cd none && '$tvz' --quiet convert ${args[*]} --resume"
expect_grep err "resume that with --temporal none" "and points to the layout that was interrupted"
expect_rc 0 "resume the --temporal none run" -- bash -c "cd none && '$tvz' --quiet convert ${args[*]} --temporal none --resume"

if [[ $fails -ne 0 ]]; then echo "$fails resume CLI check(s) failed"; exit 1; fi
echo "all resume CLI checks passed"
