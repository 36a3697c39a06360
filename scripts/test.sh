#!/usr/bin/env bash
# Sets up (Debian packages), builds in Release and runs every test (ctest). Safe to re-run.
# Then builds the portable variants (P3D_ARCH=avx2 and generic = plain x86-64, scalar kernels)
# and runs their C++ tests too (P3D_TEST_PORTABLE=0 skips that part), then the one-binary
# dispatch build against them (scripts/test_isa_paths.sh; P3D_TEST_DISPATCH=0 skips it), then the aarch64
# cross-build of the engine-only tests under qemu (scripts/test_arm.sh; P3D_TEST_ARM=0 skips it),
# then the sanitizer builds and the fuzz harnesses (scripts/test_sanitize.sh; P3D_TEST_SANITIZE=0
# skips it). With the sanitizers on, their ASan + UBSan build is P3D_ARCH=avx2 and runs every C++
# test, so it takes the place of the plain avx2 build (docs/reliability.md "Sanitizers").
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$SECONDS
step() { echo "== [$((SECONDS - t0)) s] $*"; }
bash scripts/setup.sh
bash scripts/build.sh build native
step "native build done"
(cd build && ctest --output-on-failure -j"$(nproc)" --timeout 1500)
step "native tests done"
portable=()  # the fixed portable builds of this run, compared with the dispatch build below
if [ "${P3D_TEST_PORTABLE:-1}" = "1" ]; then
  archs="avx2 generic"
  [ "${P3D_TEST_SANITIZE:-1}" = "1" ] && archs="generic"  # avx2: the ASan + UBSan build below
  for arch in $archs; do
    portable+=("build-$arch/pro3d")
    echo "== portable build: P3D_ARCH=$arch =="
    P3D_CMAKE_ARGS=-DP3D_BUILD_BENCH=OFF bash scripts/build.sh "build-$arch" "$arch"
    # The script tests (Python reference, CLI) do not depend on the ISA and ran above.
    (cd "build-$arch" && ctest --output-on-failure -j"$(nproc)" --timeout 1500 -LE script)
    step "portable $arch done"
  done
fi
if [ "${P3D_TEST_DISPATCH:-1}" = "1" ]; then
  # One binary for every x86-64 CPU (docs/perf.md "One x86-64 binary"): each kernel path this CPU
  # runs against the fixed builds above, bit for bit, and the no-AVX-512 checks under qemu.
  echo "== dispatch build: P3D_ARCH=dispatch, scripts/test_isa_paths.sh =="
  bash scripts/setup.sh isa
  P3D_CMAKE_ARGS=-DP3D_BUILD_BENCH=OFF bash scripts/build.sh build-dispatch dispatch pro3d test_kernels_arm
  bash scripts/test_isa_paths.sh build-dispatch/pro3d build/pro3d "${portable[@]}"
  step "dispatch done"
fi
if [ "${P3D_TEST_ARM:-1}" = "1" ]; then
  echo "== aarch64 cross build under qemu: scripts/test_arm.sh =="
  bash scripts/test_arm.sh build-arm
  step "aarch64 done"
fi
if [ "${P3D_TEST_SANITIZE:-1}" = "1" ]; then
  echo "== sanitizers and fuzz harnesses: scripts/test_sanitize.sh =="
  bash scripts/test_sanitize.sh
  step "sanitizers and fuzz done"
fi
