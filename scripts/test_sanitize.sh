#!/usr/bin/env bash
# The sanitizer part of CI (scripts/test.sh runs it unless P3D_TEST_SANITIZE=0; docs/reliability.md
# "Sanitizers"). Three steps, each in a build folder of its own:
#  1. build-asan: the whole project with ASan + UBSan (gcc, -O1 -g -fno-omit-frame-pointer,
#     -fno-sanitize-recover=all, LeakSanitizer on) for P3D_ARCH=avx2, so it also covers the AVX2
#     kernels in place of a plain avx2 build; every C++ test with P3D_TEST_SHAPES=reduced, then the
#     bad-input script tests against the sanitized CLI.
#  2. build-tsan: TSan (clang++; OpenMP through LLVM's libomp with the Archer tool loaded, which
#     tells TSan about OpenMP's barriers and task synchronisation: libgomp is not instrumented and
#     gives false reports), only the targets below: the engine's [threads] tests (bit-identical
#     results for 1, 2, 3 threads, per-thread scratch, FTZ) but the [alloc] ones (Archer allocates
#     per parallel region; the native, generic, ASan and ARM runs check "no heap allocation after
#     the first frame"), and test_api_concurrency (N detectors over one Model on N threads, one
#     instance called from two threads) on the tiny Pro3D case of tests/bevgeom/make_api_case.py.
#  3. build-fuzz: every fuzz harness over its committed corpus for P3D_FUZZ_RUNS (default 20000)
#     executions (scripts/fuzz.sh -n).
# Usage: scripts/test_sanitize.sh [asan] [tsan] [fuzz]   (default: all three)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh sanitize
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$(cd .. && pwd)}
jobs=$(nproc 2>/dev/null || echo 2)
steps=("$@")
[ ${#steps[@]} -gt 0 ] || steps=(asan tsan fuzz)
want() { local s; for s in "${steps[@]}"; do [ "$s" = "$1" ] && return 0; done; return 1; }
t_all=$SECONDS

if want asan; then
  t=$SECONDS
  echo "== ASan + UBSan (gcc, P3D_ARCH=avx2): build-asan =="
  cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=Release -DP3D_ARCH=avx2 -DP3D_SANITIZE=address,undefined \
    -DP3D_BUILD_BENCH=OFF >/dev/null
  cmake --build build-asan -j"$jobs"
  echo "asan build: $((SECONDS - t)) s"
  t=$SECONDS
  export ASAN_OPTIONS=detect_leaks=1:strict_init_order=1:check_initialization_order=1
  export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
  (cd build-asan && P3D_TEST_SHAPES=reduced ctest --output-on-failure -j"$jobs" --timeout 1500 -LE script)
  # The scripts that feed the CLI bad input (exit 2, one stderr line: a sanitizer report breaks both).
  (cd build-asan && ctest --output-on-failure -j"$jobs" --timeout 1500 -L script \
    -R '_errors$|^cli_basics$|^eval_cli$|^golden_cli$|^exif_orientation$')
  echo "asan tests: $((SECONDS - t)) s"
  unset ASAN_OPTIONS UBSAN_OPTIONS
fi

if want tsan; then
  t=$SECONDS
  echo "== TSan (clang++, libomp + Archer): build-tsan =="
  tsan_tests=(test_engine_core test_engine_frames test_kernels_gemm test_kernels_conv test_kernels_conv_small)
  cmake -S . -B build-tsan -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=Release -DP3D_ARCH=avx2 \
    -DP3D_ENGINE_ONLY=OFF -DP3D_BUILD_BENCH=OFF -DP3D_SANITIZE=thread >/dev/null
  cmake --build build-tsan -j"$jobs" --target "${tsan_tests[@]}" test_api_concurrency
  echo "tsan build: $((SECONDS - t)) s"
  t=$SECONDS
  archer=$(dirname "$(readlink -f "$(command -v clang++)")")/../lib/libarcher.so
  [ -f "$archer" ] || { echo "test_sanitize: $archer not found (Debian libomp-dev)" >&2; exit 1; }
  tsan_env=(OMP_TOOL_LIBRARIES="$archer" P3D_TEST_SHAPES=reduced
    TSAN_OPTIONS="halt_on_error=1 ignore_noninstrumented_modules=1 suppressions=$PWD/tests/tsan.supp")
  for tt in "${tsan_tests[@]}"; do
    # [alloc] cases are left to the other builds: Archer allocates per OpenMP parallel region.
    echo "-- $tt [threads]~[alloc]"
    env "${tsan_env[@]}" "build-tsan/tests/$tt" "[threads]~[alloc]" --order rand --rng-seed 1234
  done
  echo "-- test_api_concurrency"
  PYTHONPATH=reference /usr/bin/python3 tests/bevgeom/make_api_case.py build-tsan/api_case >/dev/null
  env "${tsan_env[@]}" P3D_API_CASE="$PWD/build-tsan/api_case" build-tsan/tests/test_api_concurrency \
    --order rand --rng-seed 1234
  echo "tsan tests: $((SECONDS - t)) s"
fi

if want fuzz; then
  t=$SECONDS
  echo "== fuzz harnesses, ${P3D_FUZZ_RUNS:-20000} runs each: build-fuzz =="
  bash scripts/fuzz.sh -n "${P3D_FUZZ_RUNS:-20000}" -b build-fuzz
  echo "fuzz: $((SECONDS - t)) s"
fi
echo "test_sanitize: all steps passed in $((SECONDS - t_all)) s"
