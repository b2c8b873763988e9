#!/usr/bin/env bash
# LeakSanitizer stays useful next to the GL driver (issue "defects", item 1):
#  - a process that does GPU work and frees what it owns passes the leak check, although Mesa
#    keeps allocations and eglTerminate unloads the driver before the check runs
#    (gpu/driver_sanitizer.hpp pins the driver and suppresses its modules by name);
#  - the same process with one deliberate leak in tvz code fails, and the report names exactly
#    that allocation and nothing else;
#  - a stand-in driver module (probe_dri.c) that keeps memory and is unloaded before the check
#    gives the "(<unknown module>)" report when nothing pins it, and passes when a GL
#    Context was made while it was loaded (the Context pins driver modules).
# Usage: lsan_test.sh PATH/TO/lsan_probe PATH/TO/tvz_probe_dri.so.
# Exit 77 (skip) in a build without LeakSanitizer.
set -uo pipefail
probe=$1
module=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Options of our own, whatever the caller set: leaks reported with LSan's exit code.
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=0
export LSAN_OPTIONS=exitcode=23
fail() { echo "FAIL: $*"; echo "--- stderr of the last run:"; cat "$work/err"; exit 1; }

"$probe" clean 2>"$work/err"
rc=$?
if [[ $rc -eq 77 ]]; then cat "$work/err"; echo "skipped: this build has no LeakSanitizer"; exit 77; fi
[[ $rc -eq 0 ]] || fail "clean probe exited $rc (expected 0: GL work with no leak of tvz's own)"
grep -q LeakSanitizer "$work/err" && fail "clean probe printed a LeakSanitizer report"
echo "ok: GL work without a tvz leak passes the leak check"

"$probe" leak 2>"$work/err"
rc=$?
[[ $rc -eq 23 ]] || fail "leaking probe exited $rc (expected LeakSanitizer's exit code 23)"
grep -q "ERROR: LeakSanitizer: detected memory leaks" "$work/err" || fail "no LeakSanitizer report"
grep -q "Direct leak of 4242 byte(s) in 1 object(s)" "$work/err" || fail "the deliberate 4242-byte leak is not reported"
grep -q "tvz_probe_deliberate_leak" "$work/err" || fail "the report does not name the leaking function"
n=$(grep -cE "^(Direct|Indirect) leak of" "$work/err")
[[ $n -eq 1 ]] || fail "$n leaks reported, expected only the deliberate one"
grep -q "unknown module" "$work/err" && fail "a frame of an unloaded module appears in the report"
echo "ok: a deliberate leak in tvz code is caught and is the only leak reported"

"$probe" driver-leak-unpinned "$module" 2>"$work/err"
rc=$?
[[ $rc -eq 23 ]] || fail "unpinned driver module: exited $rc (expected 23: its leak, unnamed, cannot be suppressed)"
grep -q "Direct leak of 128 byte(s) in 1 object(s)" "$work/err" || fail "unpinned driver module: its 128-byte leak is not reported"
grep -q "unknown module" "$work/err" || fail "unpinned driver module: the leak's frames were named (the failure mode is gone?)"
echo "ok: an unloaded driver module's leak shows as (<unknown module>) when nothing pins it"

"$probe" driver-leak "$module" 2>"$work/err"
rc=$?
[[ $rc -eq 0 ]] || fail "driver module loaded while a Context was made: exited $rc (expected 0: pinned and suppressed)"
grep -q LeakSanitizer "$work/err" && fail "driver module loaded while a Context was made: a LeakSanitizer report"
echo "ok: the same leak passes once a Context has pinned the module"
echo "4 passed, 0 failed"
