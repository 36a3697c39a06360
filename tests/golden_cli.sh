#!/bin/bash
# `pro3d golden` and `pro3d inspect` as a user drives them: the report format, exit codes
# (0 all pass, 1 a mismatch, 2 bad input with ONE line naming the file and the problem).
# Env: P3D_CLI (ctest sets it), run from the repo root; /usr/bin/python3 edits copies of goldens.
set -u
SRC=${P3D_SOURCE_DIR:-$(pwd)}
CLI=${P3D_CLI:?P3D_CLI must point at the pro3d binary}
PY=/usr/bin/python3
G="$SRC/tests/golden"
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

# run EXPECTED_RC ARGS... : runs the CLI, stdout -> $TMP/out, stderr -> $TMP/err
run() {
    local want=$1
    shift
    "$CLI" "$@" > "$TMP/out" 2> "$TMP/err"
    local rc=$?
    [ $rc -eq "$want" ] || fail "pro3d $* exited $rc, expected $want (stderr: $(head -c 300 "$TMP/err"))"
}
# bad_input PATTERN ARGS... : exit 2, exactly one stderr line matching PATTERN
bad_input() {
    local pat=$1
    shift
    run 2 "$@"
    [ "$(wc -l < "$TMP/err")" -eq 1 ] || fail "pro3d $*: expected one stderr line, got: $(cat "$TMP/err")"
    grep -q -- "$pat" "$TMP/err" || fail "pro3d $*: stderr '$(cat "$TMP/err")' lacks '$pat'"
}
# The edited copies of goldens, all made by one Python run (name, source, python edit of the
# tensors t and metadata m).
ok1="$G/layers_conv2d_3x3.safetensors"
ok2="$G/layers_resnet18_w4_batch2.safetensors"
okbn="$G/layers_conv2d_s2_bn_eps1e-3_relu_batch2.safetensors"
cfg() { echo "c = json.loads(m['config']); $1; m['config'] = json.dumps(c)"; }
EDITS=(
    perturbed "$ok1" 't["out/y"].flat[3] += 0.5'
    nan "$ok1" 't["out/y"].flat[0] = float("nan")'
    extra "$ok1" 't["conv.unused"] = t["conv.bias"]'
    unknown "$ok1" 'm["graph"] = "layers_no_such_graph"'
    noout "$ok1" 'del t["out/y"]'
    noin "$ok1" 'del t["in/x"]'
    badw "$ok1" 't["conv.weight"] = t["conv.weight"][:4]'
    badjson "$ok1" 'm["config"] = "{not json"'
    cfg_groups "$ok1" "$(cfg "c['groups'] = 3")"
    cfg_stride "$ok1" "$(cfg "c['stride'] = 0")"
    cfg_act "$ok1" "$(cfg "c['act'] = 'gelu'")"
    cfg_bias "$ok1" "$(cfg "c['bias'] = 'yes'")"
    cfg_kernel "$ok1" "$(cfg "c['kernel'] = [3, 3, 3]")"
    cfg_bn_eps "$okbn" "$(cfg "c['bn_eps'] = -1.0")"
    cfg_depth "$ok2" "$(cfg "c['depth'] = 19")"
    cfg_base_width "$ok2" "$(cfg "c['base_width'] = 0")"
    cfg_scale_factor "$G/layers_bilinear_x2.safetensors" "$(cfg "c['scale_factor'] = 'x'")"
    cfg_output_padding "$G/layers_deconv_k2s2.safetensors" "$(cfg "c['output_padding'] = 2")"
    cfg_padding "$G/layers_maxpool_3x3_s2_p1.safetensors" "$(cfg "c['padding'] = 2")"
    cfg_cout "$ok1" "$(cfg "del c['cout']")"
    small "$ok1" "$(cfg "c['padding'] = 0"); t['in/x'] = t['in/x'][:, :, :1, :1].copy()"
)
PYTHONPATH="$SRC/reference" $PY - "$TMP" "${EDITS[@]}" <<'PYEOF' || fail "python edits of goldens failed"
import json, sys
from p3d_ref import st
args = sys.argv[2:]
for i in range(0, len(args), 3):
    name, src, code = args[i:i + 3]
    t, m = st.load(src)
    t = {k: v.copy() for k, v in t.items()}
    exec(code)
    st.save(f"{sys.argv[1]}/{name}.safetensors", t, m)
PYEOF

# --- passing goldens: per-output line with the three metrics and PASS, then the summary
run 0 golden "$ok1" "$ok2"
grep -Eq '^  y +max_abs [0-9.e+-]+  max_rel [0-9.e+-]+  nmse [0-9.e+-]+  PASS$' "$TMP/out" || fail "no PASS line for y: $(cat "$TMP/out")"
[ "$(grep -c ' PASS$' "$TMP/out")" -eq 5 ] || fail "expected 5 PASS outputs (y, c2..c5): $(cat "$TMP/out")"
[ "$(tail -1 "$TMP/out")" = "2 passed, 0 failed" ] || fail "summary: $(tail -1 "$TMP/out")"
run 0 golden --threads 1 --exact "$ok1"

# --- a perturbed expected output fails with exit 1 and names the output
run 1 golden "$TMP/perturbed.safetensors"
grep -Eq '^  y +max_abs 5\.000e-01 .* FAIL$' "$TMP/out" || fail "perturbed: no FAIL line with max_abs 0.5: $(cat "$TMP/out")"
grep -Eq '^  \[3\] got .* expected .* \(diff 0\.5\)$' "$TMP/out" || fail "perturbed: first mismatch [3] not shown: $(cat "$TMP/out")"
[ "$(tail -1 "$TMP/out")" = "0 passed, 1 failed" ] || fail "perturbed summary: $(tail -1 "$TMP/out")"
run 1 golden "$ok1" "$TMP/perturbed.safetensors"
[ "$(tail -1 "$TMP/out")" = "1 passed, 1 failed" ] || fail "mixed summary: $(tail -1 "$TMP/out")"
# a NaN in the engine's comparison target fails too
run 1 golden "$TMP/nan.safetensors"
grep -q "FAIL" "$TMP/out" || fail "NaN expected value did not fail"
# a weight the model does not use is exporter drift: bad input
bad_input "'conv.unused'" golden "$TMP/extra.safetensors"

# --- malformed / unknown files: exit 2, one line naming the file
bad_input "nope.safetensors" golden "$TMP/nope.safetensors"
head -c 100 "$ok1" > "$TMP/trunc.safetensors"
bad_input "trunc.safetensors" golden "$TMP/trunc.safetensors"
echo "this is not a safetensors file at all" > "$TMP/garbage.safetensors"
bad_input "garbage.safetensors" golden "$TMP/garbage.safetensors"
bad_input "unknown graph 'layers_no_such_graph'" golden "$TMP/unknown.safetensors"
bad_input "no expected outputs" golden "$TMP/noout.safetensors"
bad_input "in/x" golden "$TMP/noin.safetensors"
bad_input "conv.weight" golden "$TMP/badw.safetensors"
bad_input "'config' is not valid JSON" golden "$TMP/badjson.safetensors"
# inputs the graph cannot run (smaller than the kernel): bad input too, named
bad_input "small.safetensors: graph 'layers_conv2d' cannot run these inputs: conv input \[1, 4, 1, 1\] too small" golden "$TMP/small.safetensors"

# --- bad config values: exit 2, the message names the key
for k in groups stride act bias kernel bn_eps depth base_width scale_factor output_padding padding; do
    bad_input "config key '$k'" golden "$TMP/cfg_$k.safetensors"
done
bad_input "config key 'cout': missing" golden "$TMP/cfg_cout.safetensors"

# --- inspect: tensors with dtype and shape, then the metadata
run 0 inspect "$ok1"
grep -Eq '^conv.weight +F32 +\[8, 4, 3, 3\]$' "$TMP/out" || fail "inspect: no conv.weight line: $(cat "$TMP/out")"
grep -Eq '^in/x +F32 +\[1, 4, 9, 11\]$' "$TMP/out" || fail "inspect: no in/x line"
grep -Eq '^[0-9]+ tensors, [0-9]+ elements$' "$TMP/out" || fail "inspect: no tensor count"
grep -q '^meta graph = layers_conv2d$' "$TMP/out" || fail "inspect: no graph metadata"
grep -q '^meta tolerance = ' "$TMP/out" || fail "inspect: no tolerance metadata"
bad_input "garbage.safetensors" inspect "$TMP/garbage.safetensors"

if [ $fails -eq 0 ]; then echo "golden_cli: all checks passed"; exit 0; fi
echo "golden_cli: $fails check(s) failed"
exit 1
