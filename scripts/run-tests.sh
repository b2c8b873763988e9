#!/usr/bin/env bash
# Sets everything up on a fresh Debian 12 machine and runs the whole test suite, as CI does:
#   1. Release build (warnings are errors) with every test, GL tests included (Mesa llvmpipe)
#   2. AddressSanitizer + UndefinedBehaviorSanitizer build running the unit tests
#   3. glslangValidator over every shader variant, assembled as the runtime does
#   4. libFuzzer targets (clang) for a short fixed time each, on a copy of the saved corpus
# Environment: TVZ_FUZZ_SECONDS (default 20) per fuzz target; TVZ_FUZZ_SEED (default 1; the
# gate is reproducible, longer exploratory campaigns use other seeds); TVZ_SKIP_SANITIZE=1, TVZ_SKIP_FUZZ=1.
set -euo pipefail
cd "$(dirname "$0")/.."
# The outside tools (VTK's Python module, teem) let the tests check that real VTK and teem
# read what tvz writes; without them those tests would only skip.
scripts/setup.sh --with-fixture-tools
jobs=$(nproc)
step() { printf '\n==== %s ====\n' "$*"; }

step "release build"
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DTVZ_WERROR=ON >/dev/null
cmake --build build -j "$jobs"
step "release tests (all labels)"
# TVZ_REQUIRE_GL=1: a GL test that cannot get a context fails instead of skipping.
TVZ_REQUIRE_GL=1 ctest --test-dir build --output-on-failure -j "$jobs"

if [[ "${TVZ_SKIP_SANITIZE:-0}" != 1 ]]; then
  step "ASan + UBSan build, unit tests"
  cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTVZ_WERROR=ON -DTVZ_SANITIZE=ON \
        -DTVZ_BUILD_BENCH=OFF >/dev/null
  cmake --build build-asan -j "$jobs"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build-asan --output-on-failure -j "$jobs" -L unit
fi

step "shader validation"
# Shaders get their #version, defines and #includes at load time, so they are validated as the
# runtime assembles them: every variant in gpu/shaders/variants.txt through glslangValidator.
ctest --test-dir build -R gpu_shader_variants_validate --output-on-failure

if [[ "${TVZ_SKIP_FUZZ:-0}" != 1 ]]; then
  step "fuzzing (${TVZ_FUZZ_SECONDS:-20} s per target)"
  CC=clang-14 CXX=clang++-14 cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTVZ_FUZZ=ON \
        -DTVZ_BUILD_BENCH=OFF -DTVZ_BUILD_TESTS=ON >/dev/null
  targets=$(cd tests/fuzz && ls fuzz_*.cpp 2>/dev/null | sed 's/\.cpp$//')
  if [[ -n "$targets" ]]; then
    # shellcheck disable=SC2086
    cmake --build build-fuzz -j "$jobs" --target $targets
    for t in $targets; do
      short=${t#fuzz_}
      work=$(mktemp -d)
      cp -r "tests/fuzz/corpus/$short/." "$work/" 2>/dev/null || true
      echo "-- $t"
      log="build-fuzz/$t.log"
      # The whole log is kept; a finding prints its report (the stack and the reproducer's path)
      # instead of only the last lines, so a CI log alone says what broke.
      if ! ./build-fuzz/tests/$t -max_total_time="${TVZ_FUZZ_SECONDS:-20}" -rss_limit_mb=2048 -timeout=10 -seed="${TVZ_FUZZ_SEED:-1}" \
             -artifact_prefix="build-fuzz/$t-" -print_final_stats=0 "$work" >"$log" 2>&1; then
        grep -v '^#[0-9]' "$log" | grep -A60 -m1 -E 'ERROR|terminate called|deadly signal|timeout|out-of-memory' || tail -n 60 "$log"
        echo "fuzz target $t found a failure; reproduce with: ./build-fuzz/tests/$t <artifact above>"
        rm -rf "$work"
        exit 1
      fi
      tail -n 1 "$log"
      rm -rf "$work"
    done
  fi
fi
step "all tests passed"
