#!/usr/bin/env bash
# Sets up (Debian packages), builds in Release and runs every test (ctest). Safe to re-run.
# Then builds the portable variants (P3D_ARCH=avx2 and generic = plain x86-64, scalar kernels)
# and runs their C++ tests too (P3D_TEST_PORTABLE=0 skips that part), then the aarch64
# cross-build of the engine-only tests under qemu (scripts/test_arm.sh; P3D_TEST_ARM=0 skips it).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh build native
(cd build && ctest --output-on-failure -j"$(nproc)" --timeout 1500)
if [ "${P3D_TEST_PORTABLE:-1}" = "1" ]; then
  for arch in avx2 generic; do
    echo "== portable build: P3D_ARCH=$arch =="
    bash scripts/build.sh "build-$arch" "$arch"
    # The script tests (Python reference, CLI) do not depend on the ISA and ran above.
    (cd "build-$arch" && ctest --output-on-failure -j"$(nproc)" --timeout 1500 -LE script)
  done
fi
if [ "${P3D_TEST_ARM:-1}" = "1" ]; then
  echo "== aarch64 cross build under qemu: scripts/test_arm.sh =="
  bash scripts/test_arm.sh build-arm
fi
