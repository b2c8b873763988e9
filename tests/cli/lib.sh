# Shared by the end-to-end CLI scripts (sourced, not run): `tvz` from $1, a private $work folder
# removed on exit, a failure counter, and the check helpers. Each script ends with its summary.
set -u
tvz=$(realpath "$1")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fails=0
expect_rc() {  # expect_rc RC DESCRIPTION -- command...
  local want=$1 what=$2; shift 3
  "$@" >"$work/out" 2>"$work/err"
  local rc=$?
  if [[ $rc -ne $want ]]; then
    echo "FAIL: $what: exit $rc, expected $want"; sed 's/^/  stdout: /' "$work/out" | head -5; sed 's/^/  stderr: /' "$work/err" | head -5
    fails=$((fails + 1))
  else
    echo "ok: $what"
  fi
}
expect_grep() {  # expect_grep FILE PATTERN DESCRIPTION
  if ! grep -q -- "$2" "$work/$1"; then echo "FAIL: $3: '$2' not in $1"; sed 's/^/  /' "$work/$1" | head -5; fails=$((fails + 1)); else echo "ok: $3"; fi
}
check() {  # check DESCRIPTION -- command...
  local what=$1; shift 2
  if "$@"; then echo "ok: $what"; else echo "FAIL: $what"; fails=$((fails + 1)); fi
}
