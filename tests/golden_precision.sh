#!/bin/bash
# `pro3d golden --precision bf16|fp16` (docs/precision.md): bundled goldens of each area pass
# their reduced-precision NMSE bound; the bf16 outputs are bit-identical for 1, 2 and 3 threads;
# a bad value exits 2 with one line; bf16 where the kernels cannot run it exits 4 with one line
# (this build on a CPU without AVX512-BF16, or P3D_ISA=avx2 on a dispatch build), and so does
# fp16fma on any build but P3D_ARCH=armv8.2.
# Env: P3D_CLI (ctest sets it), run from the repo root.
set -u
SRC=${P3D_SOURCE_DIR:-$(pwd)}
CLI=${P3D_CLI:?P3D_CLI must point at the pro3d binary}
G="$SRC/tests/golden"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

# a few goldens per area: Linear, convs (1x1, strided, Winograd), ResNet, attention, DINO, BEV, Pro3D
set -- "$G/layers_linear_bias.safetensors" "$G/layers_conv2d_7x7_s2_p3_bn.safetensors" \
    "$G/layers_bottleneck_s2_down.safetensors" "$G/layers_resnet50_w4.safetensors" \
    "$G/attention_mha_dino_self.safetensors" "$G/dino_small.safetensors" \
    "$G/bev_network_r18_1task.safetensors" "$G/pro3d_joint.safetensors"
files=("$@")

one_line() {  # one_line RC PATTERN ARGS...: exit RC, exactly one stderr line matching PATTERN
    local want=$1 pat=$2
    shift 2
    "$@" > "$TMP/out" 2> "$TMP/err"
    local rc=$?
    [ $rc -eq "$want" ] || fail "$* exited $rc, expected $want ($(head -c 300 "$TMP/err"))"
    [ "$(wc -l < "$TMP/err")" -eq 1 ] || fail "$*: expected one stderr line, got: $(cat "$TMP/err")"
    grep -q -- "$pat" "$TMP/err" || fail "$*: stderr '$(cat "$TMP/err")' lacks '$pat'"
}

one_line 2 "expected fp32, bf16, fp16 or fp16fma" "$CLI" golden "${files[0]}" --precision fp8
one_line 2 "expected fp32, bf16, fp16 or fp16fma" "$CLI" detect2d --weights "$SRC/pro3d/weights/dino_tiny.safetensors" \
    --image x.png --out "$TMP/o.json" --precision half

# fp16 runs on every build
"$CLI" golden "${files[@]}" --precision fp16 --threads 2 > "$TMP/fp16.txt" 2>&1 || fail "fp16 goldens: $(tail -5 "$TMP/fp16.txt")"
grep -q "precision fp16: each output passes at NMSE <= 7.9e-06" "$TMP/fp16.txt" || fail "fp16: bound line missing"

if "$CLI" golden "${files[0]}" --precision bf16 > "$TMP/probe" 2> "$TMP/probe.err"; then
    "$CLI" golden "${files[@]}" --precision bf16 --threads 2 > "$TMP/bf16.txt" 2>&1 || fail "bf16 goldens: $(grep -B3 FAIL "$TMP/bf16.txt" | head -20)"
    grep -q "precision bf16: each output passes at NMSE <= 1.0e-03" "$TMP/bf16.txt" || fail "bf16: bound line missing"
    grep -q "reference's selection is used" "$TMP/bf16.txt" || fail "bf16: dino top-k note missing"
    # bit-identical for any thread count (the engine's outputs, --dump)
    for t in 1 2 3; do
        mkdir -p "$TMP/t$t"
        "$CLI" golden "${files[@]}" --precision bf16 --threads $t --dump "$TMP/t$t" > /dev/null 2>&1 || fail "bf16 --threads $t"
    done
    for f in "${files[@]}"; do
        b=$(basename "$f")
        cmp -s "$TMP/t1/$b" "$TMP/t2/$b" || fail "bf16 $b: 1 vs 2 threads differ"
        cmp -s "$TMP/t1/$b" "$TMP/t3/$b" || fail "bf16 $b: 1 vs 3 threads differ"
    done
    # and differs from fp32 (the option takes effect)
    mkdir -p "$TMP/fp32"
    "$CLI" golden "${files[0]}" --threads 2 --dump "$TMP/fp32" > /dev/null 2>&1 || fail "fp32 golden"
    cmp -s "$TMP/fp32/$(basename "${files[0]}")" "$TMP/t2/$(basename "${files[0]}")" && fail "bf16 output equals fp32"
    # the dispatch build's avx2 kernels cannot run bf16: exit 4
    if "$CLI" --version | grep -q "P3D_ARCH=dispatch"; then
        P3D_ISA=avx2 one_line 4 "precision bf16 needs AVX512-BF16" "$CLI" golden "${files[0]}" --precision bf16
    fi
else
    rc=$?
    [ $rc -eq 4 ] || fail "bf16 probe exited $rc, expected 0 or 4 ($(cat "$TMP/probe.err"))"
    [ "$(wc -l < "$TMP/probe.err")" -eq 1 ] || fail "bf16 refusal: expected one line, got: $(cat "$TMP/probe.err")"
    echo "note: bf16 not available here: $(cat "$TMP/probe.err")"
fi

# fp16fma (fp16 arithmetic, gemm_f16_packed) exists in P3D_ARCH=armv8.2 builds only (scripts/test_arm.sh
# runs it there): elsewhere golden (check_precision) and detect2d (the API's Error::Kind::unsupported)
# refuse it with one line, exit 4
if ! "$CLI" --version | grep -q "P3D_ARCH=armv8.2"; then
    one_line 4 "precision fp16fma needs fp16 vector arithmetic" "$CLI" golden "${files[0]}" --precision fp16fma
    one_line 4 "precision fp16fma needs fp16 vector arithmetic" "$CLI" detect2d \
        --weights "$SRC/pro3d/weights/dino_tiny.safetensors" --image x.png --out "$TMP/o.json" --precision fp16fma
fi

[ $fails -eq 0 ] && echo "golden_precision: all checks passed"
exit $((fails > 0))
