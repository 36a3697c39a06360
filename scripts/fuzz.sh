#!/usr/bin/env bash
# Builds the libFuzzer harnesses (tests/fuzz, clang++ with ASan + UBSan) in BUILD_DIR and runs
# each over its seed corpus, one at a time, under nice.
#   scripts/fuzz.sh [-t SECONDS | -n RUNS] [-b BUILD_DIR] [NAME...]
#   -t: stop each harness after SECONDS (libFuzzer -max_total_time); -n: after RUNS executions
#   (-runs); both: whichever comes first; default -n 1000000. NAME: weights config calib labels prompts eval image (default all).
# The committed corpus (tests/fuzz/corpus/NAME) is only read; inputs libFuzzer finds go to
# BUILD_DIR/fuzz-work/NAME, crashes / leaks / timeouts to BUILD_DIR/fuzz-work/artifacts/NAME/.
# Prints one summary line per harness (executions, crashes, leaks, timeouts) and exits 1 if any
# harness found something.
set -uo pipefail
cd "$(dirname "$0")/.."
runs=; secs=; dir=build-fuzz
while getopts "t:n:b:" o; do
  case $o in
    t) secs=$OPTARG ;;
    n) runs=$OPTARG ;;
    b) dir=$OPTARG ;;
    *) echo "usage: $0 [-t SECONDS | -n RUNS] [-b BUILD_DIR] [NAME...]" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
mode=()
[ -n "$secs" ] && mode+=(-max_total_time="$secs")
[ -n "$runs" ] || [ -n "$secs" ] || runs=1000000
[ -n "$runs" ] && mode+=(-runs="$runs")
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(weights config calib labels prompts eval image)
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD/..}
nice -n 10 cmake -S . -B "$dir" -DCMAKE_CXX_COMPILER=clang++ -DP3D_FUZZ=ON -DCMAKE_BUILD_TYPE=Release >/dev/null || exit 2
nice -n 10 cmake --build "$dir" -j"$(nproc)" --target $(printf 'fuzz_%s ' "${names[@]}") >/dev/null || exit 2
status=0
for n in "${names[@]}"; do
  work="$dir/fuzz-work/$n"; art="$dir/fuzz-work/artifacts/$n"
  rm -rf "$art"; mkdir -p "$work" "$art"
  log="$dir/fuzz-work/$n.log"
  # leaks: LeakSanitizer at exit of each run; -timeout: one input taking > 10 s is a finding.
  ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=0 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    nice -n 10 "$dir/tests/fuzz/fuzz_$n" "${mode[@]}" -timeout=10 -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 \
      -artifact_prefix="$art/" "$work" "tests/fuzz/corpus/$n" >"$log" 2>&1
  rc=$?
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  crashes=$(ls "$art" | grep -c '^crash-'); leaks=$(ls "$art" | grep -c '^leak-')
  timeouts=$(ls "$art" | grep -c '^timeout-'); ooms=$(ls "$art" | grep -c '^oom-')
  echo "fuzz_$n: executions ${execs:-?}, crashes $crashes, leaks $leaks, timeouts $timeouts, ooms $ooms (exit $rc; log $log)"
  [ $rc -eq 0 ] && [ $((crashes + leaks + timeouts + ooms)) -eq 0 ] || status=1
done
exit $status
