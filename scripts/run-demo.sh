#!/usr/bin/env bash
# Sets everything up on a fresh Debian 12 machine, builds tvz in Release and runs the main job
# on built-in data: `tvz demo`. Usage: scripts/run-demo.sh [demo options, e.g. -o DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build --target tvz
./build/tvz demo "$@"
