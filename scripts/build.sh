#!/usr/bin/env bash
# Configures and builds in Release. Usage: scripts/build.sh [BUILD_DIR] [P3D_ARCH] [targets...]
#   P3D_ARCH: native (default; tuned for this machine), avx2, generic (plain x86-64, scalar path)
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-build}; arch=${2:-native}; shift $(( $# > 2 ? 2 : $# )) || true
jobs=$(nproc 2>/dev/null || echo 2)
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release -DP3D_ARCH="$arch" >/dev/null
if [ $# -gt 0 ]; then
  cmake --build "$dir" -j"$jobs" --target "$@"
else
  cmake --build "$dir" -j"$jobs"
fi
