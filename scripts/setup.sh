#!/usr/bin/env bash
# Installs the Debian 12 packages tvz builds and tests with, only those that are missing.
# Usage: scripts/setup.sh [--with-fixture-tools]
#   --with-fixture-tools  also install the outside tools that regenerate test fixtures
#                         (python3-vtk9, teem-apps); not needed to build or test.
set -euo pipefail
pkgs=(build-essential cmake pkg-config ninja-build
      libglm-dev libglfw3-dev libopenexr-dev libzstd-dev libepoxy-dev
      libegl-dev libgl-dev libgles-dev libopengl-dev libegl-mesa0 libgl1-mesa-dri libgbm1 libglx-mesa0
      glslang-tools libgtest-dev libgmock-dev libbenchmark-dev libzfp-dev zfp libpng-dev zlib1g-dev
      libxxhash-dev libcli11-dev nlohmann-json3-dev libimgui-dev
      clang-14 libclang-rt-14-dev xvfb xauth zstd time)
if [[ "${1:-}" == "--with-fixture-tools" ]]; then pkgs+=(python3-vtk9 python3-numpy teem-apps); fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "tvz setup: installing ${missing[*]}"
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
