#!/usr/bin/env bash
# The kernel paths of a P3D_ARCH=dispatch build (docs/perf.md "One x86-64 binary"):
#  1. every path this CPU runs (P3D_ISA=avx512 / avx2 / scalar) is the one `pro3d --version`
#     names, passes every bundled golden, and dumps its outputs (pro3d golden --dump);
#  2. each fixed-ISA build given as an argument computes, bit for bit, what the dispatch build
#     computes on the path of that build's kernels (cmp of the dumps);
#  3. P3D_ISA naming no path is one line and exit 2; under qemu-x86_64 (a CPU model without
#     AVX-512, when qemu-user is installed) the dispatch build picks avx2 or scalar by itself,
#     refuses P3D_ISA=avx512 with one line and exit 4, and a fixed AVX-512 build refuses to start
#     with one line and exit 4.
# Usage: scripts/test_isa_paths.sh DISPATCH_PRO3D [FIXED_PRO3D...]  (run from the repository root)
set -uo pipefail
cd "$(dirname "$0")/.."
disp=$1
shift
fixed=("$@")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fail=0
bad() { echo "FAIL: $*"; fail=1; }
goldens=(tests/golden/*.safetensors)
kernels_of() { "$@" --version | sed -n 's/.*kernels \([a-z0-9]*\)).*/\1/p'; }

best=$(kernels_of "$disp")
echo "dispatch build: $("$disp" --version)"
[ -n "$best" ] || bad "pro3d --version names no kernel path"
ran=()
for isa in avx512 avx2 scalar; do
  out=$(P3D_ISA=$isa "$disp" --version 2>&1)
  rc=$?
  if [ $rc -eq 4 ]; then
    echo "path $isa: this CPU cannot run it ($out)"
    continue
  fi
  [ $rc -eq 0 ] || { bad "P3D_ISA=$isa --version exit $rc: $out"; continue; }
  [ "$(P3D_ISA=$isa kernels_of "$disp")" = "$isa" ] || bad "P3D_ISA=$isa runs $(P3D_ISA=$isa kernels_of "$disp") kernels"
  mkdir -p "$work/$isa"
  t=$SECONDS
  P3D_ISA=$isa "$disp" golden --threads 2 --dump "$work/$isa" "${goldens[@]}" > "$work/$isa.log" 2>&1
  rc=$?
  summary=$(tail -1 "$work/$isa.log")
  echo "path $isa: pro3d golden: $summary ($((SECONDS - t)) s)"
  [ $rc -eq 0 ] || { bad "path $isa: goldens failed"; grep -B3 FAIL "$work/$isa.log" | head -20; }
  # The kernels' own checks (every ISA of the object against the scalar kernels, bit for bit,
  # threads 1/2/3) inside this path's object.
  tk=$(dirname "$disp")/tests/test_kernels_arm
  if [ -x "$tk" ]; then
    P3D_ISA=$isa "$tk" --order rand --rng-seed 1234 > "$work/$isa.tk.log" 2>&1 ||
      { bad "path $isa: test_kernels_arm failed"; tail -20 "$work/$isa.tk.log"; }
    echo "path $isa: test_kernels_arm: $(tail -2 "$work/$isa.tk.log" | tr -s '\n' ' ')"
  else
    bad "$tk not built"
  fi
  ran+=("$isa")
done
[ ${#ran[@]} -ge 2 ] || bad "fewer than two kernel paths ran (${ran[*]:-none})"
[ "${ran[0]:-}" = "$best" ] || bad "the default path is $best, the widest that runs is ${ran[0]:-none}"

for f in "${fixed[@]}"; do
  isa=$(kernels_of "$f")
  if [ ! -d "$work/$isa" ]; then
    echo "fixed build $f: kernels $isa, a path this CPU does not run: not compared"
    continue
  fi
  mkdir -p "$work/fixed"
  rm -f "$work/fixed"/*
  "$f" golden --threads 1 --dump "$work/fixed" "${goldens[@]}" > "$work/fixed.log" 2>&1 || bad "$f: goldens failed"
  differ=0
  for g in "${goldens[@]}"; do
    n=$(basename "$g")
    cmp -s "$work/fixed/$n" "$work/$isa/$n" || { differ=$((differ + 1)); [ $differ -le 5 ] && echo "  differs: $n"; }
  done
  if [ $differ -eq 0 ]; then
    echo "fixed build $f ($("$f" --version)): all ${#goldens[@]} golden outputs equal the dispatch build's $isa path, bit for bit"
  else
    bad "fixed build $f: $differ of ${#goldens[@]} golden outputs differ from the dispatch build's $isa path"
  fi
done

# Bad P3D_ISA: one line, exit 2.
out=$(P3D_ISA=avx1024 "$disp" --version 2>&1)
rc=$?
[ $rc -eq 2 ] && [ "$(printf '%s\n' "$out" | wc -l)" -eq 1 ] && [[ $out == *P3D_ISA* ]] ||
  bad "P3D_ISA=avx1024: exit $rc, output: $out"

# A CPU without AVX-512 (qemu-user's x86-64 TCG model has AVX2, no AVX-512).
if command -v qemu-x86_64 >/dev/null; then
  q() { qemu-x86_64 -cpu max "$@"; }
  k=$(q "$disp" --version 2>&1 | sed -n 's/.*kernels \([a-z0-9]*\)).*/\1/p')
  if [ "$k" = "avx2" ] || [ "$k" = "scalar" ]; then
    echo "qemu-x86_64 -cpu max: the dispatch build picks $k"
  else
    bad "qemu-x86_64 -cpu max: the dispatch build runs '$k' kernels"
  fi
  out=$(P3D_ISA=avx512 q "$disp" --version 2>&1)
  rc=$?
  [ $rc -eq 4 ] && [ "$(printf '%s\n' "$out" | wc -l)" -eq 1 ] || bad "qemu, P3D_ISA=avx512: exit $rc, output: $out"
  echo "qemu-x86_64 -cpu max, P3D_ISA=avx512: exit $rc: $out"
  out=$(q "$disp" golden tests/golden/layers_conv2d_3x3.safetensors 2>&1)
  rc=$?
  [ $rc -eq 0 ] || bad "qemu, dispatch build, $k path: a golden failed (exit $rc): $(printf '%s\n' "$out" | tail -3)"
  for f in "${fixed[@]}"; do
    [ "$(kernels_of "$f")" = "avx512" ] || continue
    out=$(q "$f" --version 2>&1)
    rc=$?
    [ $rc -eq 4 ] && [ "$(printf '%s\n' "$out" | wc -l)" -eq 1 ] || bad "qemu, fixed AVX-512 build $f: exit $rc, output: $out"
    echo "qemu-x86_64 -cpu max, fixed build $f: exit $rc: $out"
  done
else
  echo "qemu-x86_64 not installed (Debian qemu-user): the no-AVX-512 CPU checks were not run"
  fail=1
fi
[ $fail -eq 0 ] && echo "isa_paths: OK"
exit $fail
