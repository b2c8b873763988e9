#!/usr/bin/env bash
# Issue 11, item 7 on a machine with an NVIDIA GPU (headless EGL): builds tvz and bench_playback
# in Release and plays the seed-size built-in boundary layer (512x128x128, two fields, 48 steps)
# at 1024x576 and 1024x1024: paths (a) synchronous FrameRenderer, (b) raw 16-bit volumes and
# (c) the streaming engine playback::Engine, side by side
# (bench/bench_playback.cpp says what each column measures). Run from anywhere:
#   OUT=/some/dir bench/device_playback.sh
# Writes to $OUT (default device-out/ in the repository): gpu.txt (nvidia-smi), build.log, bench_playback.txt.
# Sized for about 5 minutes on 16 cores (build from scratch ~2, making the series ~1-2, frames
# ~1); the whole script keeps within $TOTAL seconds (default 450): the bench gets what the build
# left, is cut there (exit 3, not timeout's 124) and keeps what it printed (every frame, each
# size's table when that size is done).
# Knobs: BUILD (build folder, default build-device; reused when it was configured for this
# source folder, else made afresh beside it), STEPS (default 48),
# DIMS (default 512,128,128), SIZES (default 1024x576,1024x1024), BENCH_ARGS (more options).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-$PWD/device-out}
BUILD=${BUILD:-build-device}
mkdir -p "$OUT"

{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv || echo "nvidia-smi: not available"; nproc; } > "$OUT/gpu.txt" 2>&1

# Only NVIDIA's EGL vendor library, so that create_headless cannot land on Mesa's llvmpipe
# (surfaceless is tried first; with the NVIDIA library alone it fails over to the device platform).
for f in /usr/share/glvnd/egl_vendor.d/10_nvidia.json /etc/glvnd/egl_vendor.d/10_nvidia.json; do
  if [ -f "$f" ]; then export __EGL_VENDOR_LIBRARY_FILENAMES="$f"; break; fi
done

generator=Ninja
command -v ninja > /dev/null || generator="Unix Makefiles"
if [ -f "$BUILD/CMakeCache.txt" ]; then
  # A build folder carried from another checkout names another source folder: cmake refuses it.
  if [ "$(sed -n 's/^CMAKE_HOME_DIRECTORY:INTERNAL=//p' "$BUILD/CMakeCache.txt")" != "$PWD" ]; then BUILD="$BUILD-here"; fi
fi
if [ -f "$BUILD/CMakeCache.txt" ]; then generator=$(sed -n 's/^CMAKE_GENERATOR:INTERNAL=//p' "$BUILD/CMakeCache.txt"); fi
launcher=()
if command -v ccache > /dev/null; then launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache); fi
{
  cmake -S . -B "$BUILD" -G "$generator" -DCMAKE_BUILD_TYPE=Release -DTVZ_BUILD_TESTS=OFF -DTVZ_BUILD_BENCH=ON ${launcher[@]+"${launcher[@]}"}
  cmake --build "$BUILD" -j "$(nproc)" --target tvz bench_playback
} > "$OUT/build.log" 2>&1 || { tail -40 "$OUT/build.log"; exit 1; }

# The series (velocity steps, archive, raw 16-bit volumes: several GB at this size) goes to a
# temporary folder of its own, removed at the end even when the bench is cut.
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
left=$(( ${TOTAL:-450} - SECONDS ))
if [ "$left" -lt 60 ]; then echo "device_playback.sh: the build took ${SECONDS} s, less than a minute is left for the bench" >&2; exit 1; fi
status=0
TVZ_BENCH_DIR="$work" TVZ_BIN="$PWD/$BUILD/tvz" timeout "$left" "$BUILD/bench/bench_playback" \
  --dims "${DIMS:-512,128,128}" --steps "${STEPS:-48}" --size "${SIZES:-1024x576,1024x1024}" --per-frame ${BENCH_ARGS:-} \
  > "$OUT/bench_playback.txt" 2>&1 || status=$?
grep -v '^  \(sync\|raw\)  ' "$OUT/bench_playback.txt" || true
if grep -q 'llvmpipe' "$OUT/bench_playback.txt"; then echo "device_playback.sh: the GL context is Mesa llvmpipe, not the GPU" >&2; fi
if [ "$status" -eq 124 ]; then echo "device_playback.sh: bench_playback cut after ${left} s (output so far in $OUT/bench_playback.txt)" >&2; exit 3; fi
exit "$status"
