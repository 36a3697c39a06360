#!/usr/bin/env bash
# The aarch64 test step (docs/arm.md). Installs what is missing (scripts/setup.sh, then
# `scripts/setup.sh arm`: cross g++, arm64 libstdc++/libgomp, qemu-user and the arm64 OpenCV
# sysroot /opt/p3d-arm64-sysroot), then
#   1. cross-builds P3D_ARCH=armv8.2 (cmake/toolchain-aarch64.cmake) with pro3d/ against that
#      sysroot: the engine-only C++ tests and the pro3d CLI;
#   2. runs the tests with ctest under `qemu-aarch64 -cpu cortex-a76` on the reduced shape set
#      (P3D_TEST_SHAPES=reduced);
#   3. runs the pro3d CLI under qemu -cpu cortex-a76: `pro3d golden` on bundled goldens (each must
#      PASS; again with --precision fp16fma, each output within its NMSE bound) and `pro3d detect` of the bundled Pro3D-tiny + DINO-tiny on tests/arm/frame, whose
#      boxes must equal the x86-64 generic build's (tests/arm/expected) within the golden tolerance;
#   4. runs test_engine_core of the armv8.2 build under `-cpu cortex-a53` (no fp16 / dotprod) and
#      checks that the library refuses to start: the one-line message of engine/cpu_features.cpp, exit 4;
#   5. cross-builds P3D_ARCH=armv8 (plain NEON, engine-only) and runs a reduced test set under
#      `-cpu cortex-a53`.
# Usage: scripts/test_arm.sh [BUILD_DIR]   (default build-arm; the armv8 build goes to BUILD_DIR-armv8).
# Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:-build-arm}
dir8=$dir-armv8
SYSROOT=/opt/p3d-arm64-sysroot
t0=$(date +%s)
bash scripts/setup.sh
bash scripts/setup.sh arm
t_setup=$(date +%s)
echo "[arm] setup: $((t_setup - t0)) s"
# Compiler paths differ between clones (CI builds a fresh one): ccache keys on paths relative to
# the checkout, so a second clone on the same machine reuses the objects.
export CCACHE_BASEDIR="$PWD"
jobs=$(nproc 2>/dev/null || echo 2)
[ "$jobs" -gt 2 ] && jobs=2
cmake -S . -B "$dir" -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake -DP3D_ARCH=armv8.2 \
      -DCMAKE_BUILD_TYPE=Release -DP3D_QEMU_CPU=cortex-a76 -DP3D_ARM_SYSROOT=$SYSROOT >/dev/null
cmake --build "$dir" -j"$jobs"
t1=$(date +%s)
echo "[arm] cross-build armv8.2 (tests + pro3d CLI): $((t1 - t_setup)) s"

# 2. The tests on an emulated Cortex-A76 (fp16 + dotprod), reduced shapes. qemu-user pays per
# reserved page: each Arena reserves 2 GiB instead of 64 (engine/arena.cpp).
export P3D_ARENA_RESERVE_MB=2048
(cd "$dir" && P3D_TEST_SHAPES=reduced ctest --output-on-failure -j"$jobs" --timeout 900)
t2=$(date +%s)
echo "[arm] tests under qemu-aarch64 -cpu cortex-a76: $((t2 - t1)) s"

# 3. The pro3d CLI on the emulated Cortex-A76, its libraries (OpenCV and what it needs) from the sysroot.
a76() { qemu-aarch64 -L "$SYSROOT" -cpu cortex-a76 "$dir/pro3d" "$@"; }
GOLDENS=(tests/golden/pro3d_joint.safetensors tests/golden/dino_small.safetensors
    tests/golden/bev_network_r18_1task.safetensors tests/golden/attention_msda_dino_heads.safetensors
    tests/golden/layers_resnet101_w4.safetensors)
a76 golden "${GOLDENS[@]}" | sed 's/^/   /'
# fp16 arithmetic in every Linear (docs/precision.md "fp16fma"): each output within the fp16fma bound
a76 golden "${GOLDENS[@]}" --precision fp16fma | sed 's/^/   /'
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
W=pro3d/weights F=tests/arm/frame
a76 detect --weights $W/pro3d_tiny.safetensors --detector2d $W/dino_tiny.safetensors --image $F/000000.jpg \
    --calib $F/camera_intrinsic.json,$F/virtuallidar_to_camera.json --prior $F/prior_day.jpg --out "$out" -q
/usr/bin/python3 tests/arm/compare_detect.py "$out/000000.json" tests/arm/expected/000000.json
t3=$(date +%s)
echo "[arm] pro3d CLI under qemu-aarch64 -cpu cortex-a76 (goldens, detect): $((t3 - t2)) s"

# 4. The armv8.2 binary on an emulated Cortex-A53 (ARMv8.0: no FPHP / ASIMDHP / ASIMDDP).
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

# 5. P3D_ARCH=armv8 (plain NEON: FCVTL but no fp16 arithmetic) on the emulated Cortex-A53: the
# kernels' ISA-equality tests (GEMM, conv, exp, softmax), the core, the gemm_f16 absence check and
# the Linear layer (its fp16fma refusal).
# test_layers_linear: Linear refuses Precision::fp16fma there (UnsupportedError, one line).
ARMV8_TESTS=(test_engine_core test_kernels_arm test_kernels_gemm test_gemm_f16_arm test_attention_kernels
  test_layers_linear)
cmake -S . -B "$dir8" -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-aarch64.cmake -DP3D_ARCH=armv8 \
      -DCMAKE_BUILD_TYPE=Release -DP3D_QEMU_CPU=cortex-a53 >/dev/null
cmake --build "$dir8" -j"$jobs" --target "${ARMV8_TESTS[@]}"
t4=$(date +%s)
echo "[arm] cross-build armv8: $((t4 - t3)) s"
(cd "$dir8" && P3D_TEST_SHAPES=reduced ctest --output-on-failure -j"$jobs" --timeout 900 \
   -R "^($(IFS='|'; echo "${ARMV8_TESTS[*]}"))\$")
t5=$(date +%s)
echo "[arm] armv8 tests under qemu-aarch64 -cpu cortex-a53: $((t5 - t4)) s"
echo "[arm] total: $((t5 - t0)) s wall; CPU time of this script's children (user, sys):"
times
