#!/usr/bin/env bash
# Attention-area goldens through the CLI: all bundled ones pass (exit 0) with 1 and 2 threads;
# malformed attention goldens (each class of bad input the runners read: config keys, config
# values, input tensors) exit 2 with one line naming the file and the problem.
set -u
cli=${P3D_CLI:-build/pro3d}
src=${P3D_SOURCE_DIR:-.}
py=/usr/bin/python3
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0; pass=0
check() {  # check NAME EXPECTED_RC EXPECTED_STDERR_SUBSTRING CMD...
  local name=$1 want=$2 msg=$3; shift 3
  local err="$tmp/err" out="$tmp/out"
  "$@" >"$out" 2>"$err"; local rc=$?
  if [ "$rc" -ne "$want" ]; then
    echo "FAIL $name: exit $rc, wanted $want; stderr: $(head -c 300 "$err") stdout: $(tail -c 300 "$out")"; fail=$((fail+1))
  elif [ "$want" -eq 2 ] && { [ "$(wc -l <"$err")" -ne 1 ] || ! grep -qF -- "$msg" "$err"; }; then
    echo "FAIL $name: stderr should be one line containing '$msg', got: $(cat "$err")"; fail=$((fail+1))
  else
    pass=$((pass+1))
  fi
}
goldens=$(ls "$src"/tests/golden/attention_*.safetensors)
check "bundled attention goldens, 1 thread" 0 "" "$cli" golden --threads 1 $goldens
check "bundled attention goldens, 2 threads" 0 "" "$cli" golden --threads 2 $goldens

# mutate FILE OUT PYTHON: rewrites a golden with (tensors t, metadata m) edited by PYTHON
mutate() {
  local in=$1 out=$2 code=$3
  PYTHONPATH="$src/reference" "$py" - "$in" "$out" <<PYEOF
import json, sys
from p3d_ref import st
t, m = st.load(sys.argv[1])
cfg = json.loads(m["config"])
$code
m["config"] = json.dumps(cfg)
st.save(sys.argv[2], t, m)
PYEOF
}
g="$src/tests/golden"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/no_heads.safetensors" 'del cfg["heads"]'
check "missing config key" 2 "config has no key 'heads'" "$cli" golden "$tmp/no_heads.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/heads_str.safetensors" 'cfg["heads"] = "two"'
check "config value of the wrong type" 2 "config 'heads' must be an integer" "$cli" golden "$tmp/heads_str.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/heads_3.safetensors" 'cfg["heads"] = 3'
check "heads not dividing d" 2 "is not divisible by heads" "$cli" golden "$tmp/heads_3.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/layout.safetensors" 'cfg["layout"] = "sideways"'
check "unknown enum value" 2 "config 'layout' must be one of batch_first|seq_first" "$cli" golden "$tmp/layout.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/shapes.safetensors" 't["in/spatial_shapes"][0, 0] = 16'
check "spatial shapes not matching the tokens" 2 "input 'in/input' has shape" "$cli" golden "$tmp/shapes.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/shapes0.safetensors" 't["in/spatial_shapes"][2, 1] = 0'
check "zero-sized level" 2 "expected positive integers" "$cli" golden "$tmp/shapes0.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/noref.safetensors" 'del t["in/ref"]'
check "missing input tensor" 2 "golden input 'in/ref' is missing" "$cli" golden "$tmp/noref.safetensors"
mutate "$g/attention_mha_seqfirst_masks.safetensors" "$tmp/kpm.safetensors" 't["in/key_padding_mask"] = t["in/key_padding_mask"][:, :-1].copy()'
check "key padding mask of the wrong shape" 2 "input 'in/key_padding_mask' has shape" "$cli" golden "$tmp/kpm.safetensors"
mutate "$g/attention_layernorm_rows.safetensors" "$tmp/eps.safetensors" 'cfg["eps"] = None'
check "non-numeric eps" 2 "config 'eps' must be a finite number" "$cli" golden "$tmp/eps.safetensors"
mutate "$g/attention_groupnorm.safetensors" "$tmp/groups.safetensors" 'cfg["groups"] = 5'
check "channels not divisible by groups" 2 "not divisible by 5 groups" "$cli" golden "$tmp/groups.safetensors"
mutate "$g/attention_msda_points_pad.safetensors" "$tmp/weight.safetensors" 't["attn.value_proj.weight"] = t["attn.value_proj.weight"][:, :-1].copy()'
check "weight of the wrong shape" 2 "attn.value_proj.weight" "$cli" golden "$tmp/weight.safetensors"
# a golden whose expected output was altered must fail (exit 1): the comparison is live
mutate "$g/attention_msda_border.safetensors" "$tmp/wrong_out.safetensors" 't["out/out"][0, 3, 1] += 1e-3'
check "altered expected output fails" 1 "" "$cli" golden "$tmp/wrong_out.safetensors"
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
