#!/usr/bin/env bash
# Configures and builds in Release. Usage: scripts/build.sh [BUILD_DIR] [P3D_ARCH] [targets...]
#   P3D_ARCH: native (default; tuned for this machine), avx512 (x86-64-v4), avx2 (x86-64-v3),
#   generic (plain x86-64, scalar path), dispatch (one x86-64 binary, kernels picked at start-up)
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-build}; arch=${2:-native}; shift $(( $# > 2 ? 2 : $# )) || true
jobs=$(nproc 2>/dev/null || echo 2)
# ccache: paths under the checkout's parent become relative, so build folders of one checkout (and
# fresh clones) share cached objects; the dispatch build reuses the generic build's objects (same
# flags for everything but its avx512 / avx2 kernels).
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$(cd .. && pwd)}
# P3D_CMAKE_ARGS: extra cmake options, e.g. -DP3D_BUILD_BENCH=OFF.
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release -DP3D_ARCH="$arch" ${P3D_CMAKE_ARGS:-} >/dev/null
if [ $# -gt 0 ]; then
  cmake --build "$dir" -j"$jobs" --target "$@"
else
  cmake --build "$dir" -j"$jobs"
fi
