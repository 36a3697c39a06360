#!/usr/bin/env bash
# The aarch64 test step (docs/arm.md). Installs what is missing (scripts/setup.sh, then
# `scripts/setup.sh arm`: cross g++, arm64 libstdc++/libgomp, qemu-user), cross-builds the
# engine-only C++ tests (P3D_ARCH=armv8.2, cmake/toolchain-aarch64.cmake) and
#   1. runs them with ctest under `qemu-aarch64 -cpu cortex-a76` on the reduced shape set
#      (P3D_TEST_SHAPES=reduced);
#   2. runs one of them under `qemu-aarch64 -cpu cortex-a53` (no fp16 / dotprod) and checks that
#      the library refuses to start: the one-line message of engine/cpu_features.cpp, exit 4.
# Usage: scripts/test_arm.sh [BUILD_DIR]   (default build-arm). Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-build-arm}
t0=$(date +%s)
bash scripts/setup.sh
bash scripts/setup.sh arm
# Compiler paths differ between clones (CI builds a fresh one): ccache keys on paths relative to
# the checkout, so a second clone on the same machine reuses the objects.
export CCACHE_BASEDIR="$PWD"
jobs=$(nproc 2>/dev/null || echo 2)
[ "$jobs" -gt 2 ] && jobs=2
cmake -S . -B "$dir" -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake -DP3D_ARCH=armv8.2 \
      -DCMAKE_BUILD_TYPE=Release -DP3D_QEMU_CPU=cortex-a76 >/dev/null
cmake --build "$dir" -j"$jobs"
t1=$(date +%s)
echo "[arm] cross-build: $((t1 - t0)) s"

# 1. The tests on an emulated Cortex-A76 (fp16 + dotprod), reduced shapes. qemu-user pays per
# reserved page: each Arena reserves 2 GiB instead of 64 (engine/arena.cpp).
export P3D_ARENA_RESERVE_MB=2048
(cd "$dir" && P3D_TEST_SHAPES=reduced ctest --output-on-failure -j"$jobs" --timeout 900)
t2=$(date +%s)
echo "[arm] tests under qemu-aarch64 -cpu cortex-a76: $((t2 - t1)) s"

# 2. The same binary on an emulated Cortex-A53 (ARMv8.0: no FPHP / ASIMDHP / ASIMDDP).
set +e
msg=$(qemu-aarch64 -L /usr/aarch64-linux-gnu -cpu cortex-a53 "$dir/test_engine_core" 2>&1 >/dev/null)
rc=$?
set -e
echo "[arm] cortex-a53: exit $rc: $msg"
if [ "$rc" -ne 4 ] || [ "$(printf '%s\n' "$msg" | wc -l)" -ne 1 ] ||
   ! printf '%s' "$msg" | grep -q "needs CPU features this core lacks (fphp asimdhp asimddp)"; then
  echo "[arm] FAIL: an armv8.2 build on a Cortex-A53 must exit 4 with the one-line feature message" >&2
  exit 1
fi
echo "[arm] cortex-a53 refusal: ok"
echo "[arm] total: $(( $(date +%s) - t0 )) s wall; CPU time of this script's children (user, sys):"
times
