#!/usr/bin/env bash
# CLI conventions: --help everywhere (exit 0), unknown flags and missing subcommands are errors
# (exit 2, one line on stderr), every subcommand is listed in the top-level help.
set -u
cli=${P3D_CLI:-build/pro3d}
fail=0; pass=0
check() {  # check NAME EXPECTED_RC CMD...
  local name=$1 want=$2; shift 2
  local err; err=$(mktemp)
  "$@" >/dev/null 2>"$err"; local rc=$?
  if [ "$rc" -ne "$want" ]; then
    echo "FAIL $name: exit $rc, wanted $want; stderr: $(head -c 300 "$err")"; fail=$((fail+1))
  elif [ "$want" -eq 2 ] && [ "$(wc -l <"$err")" -ne 1 ]; then
    echo "FAIL $name: stderr has $(wc -l <"$err") lines, wanted 1: $(cat "$err")"; fail=$((fail+1))
  else
    pass=$((pass+1))
  fi
  rm -f "$err"
}
check "top help" 0 "$cli" --help
check "no subcommand" 2 "$cli"
check "unknown subcommand" 2 "$cli" frobnicate
check "unknown top flag" 2 "$cli" --frobnicate
for sub in golden inspect detect2d detect draw synth eval prior; do
  "$cli" --help | grep -q "^  $sub " || { echo "FAIL: '$sub' missing from top-level help"; fail=$((fail+1)); }
  check "$sub --help" 0 "$cli" "$sub" --help
  check "$sub unknown flag" 2 "$cli" "$sub" --no-such-flag
done
check "threads must be >= 1" 2 "$cli" golden --threads 0 tests/golden/manifest.json
check "threads not a number" 2 "$cli" golden --threads abc tests/golden/manifest.json
check "golden on a non-safetensors file" 2 "$cli" golden tests/golden/manifest.json
check "golden --dump into a missing folder" 2 "$cli" golden --dump /nonexistent/dir tests/golden/layers_relu.safetensors
# --version: one line naming the version, the build's P3D_ARCH and the kernels that run.
check "--version" 0 "$cli" --version
v=$("$cli" --version)
[[ $v =~ ^pro3d\ [0-9]+\.[0-9]+\.[0-9]+\ \(P3D_ARCH=[a-z0-9.]+,\ kernels\ (avx512|avx2|scalar|neon)\)$ ]] ||
  { echo "FAIL --version: '$v'"; fail=$((fail+1)); }
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
