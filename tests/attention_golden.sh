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

# All malformed variants are written by ONE Python run (start-up dominates on a loaded machine):
# each entry = (source golden, output name, edit of the tensors t / metadata config cfg).
g="$src/tests/golden"
PYTHONPATH="$src/reference" "$py" - "$g" "$tmp" <<'PYEOF'
import json, os, sys
from p3d_ref import st
g, out = sys.argv[1], sys.argv[2]
def m_del(k):
    return lambda t, c: c.pop(k)
def m_set(k, v):
    return lambda t, c: c.__setitem__(k, v)
def m_ss(i, j, v):
    def f(t, c): t["in/spatial_shapes"][i, j] = v
    return f
def m_drop(name):
    return lambda t, c: t.pop(name)
def m_trim(name):
    def f(t, c): t[name] = t[name][:, :-1].copy()
    return f
def m_bump(t, c):
    t["out/out"][0, 3, 1] += 1e-3
msda = "attention_msda_points_pad.safetensors"
cases = [
    (msda, "no_heads", m_del("heads")),
    (msda, "heads_str", m_set("heads", "two")),
    (msda, "heads_3", m_set("heads", 3)),
    (msda, "layout", m_set("layout", "sideways")),
    (msda, "shapes", m_ss(0, 0, 16)),
    (msda, "shapes0", m_ss(2, 1, 0)),
    (msda, "noref", m_drop("in/ref")),
    ("attention_mha_seqfirst_masks.safetensors", "kpm", m_trim("in/key_padding_mask")),
    ("attention_layernorm_rows.safetensors", "eps", m_set("eps", None)),
    ("attention_groupnorm.safetensors", "groups", m_set("groups", 5)),
    (msda, "weight", m_trim("attn.value_proj.weight")),
    ("attention_msda_border.safetensors", "wrong_out", m_bump),
]
for src, name, edit in cases:
    t, m = st.load(os.path.join(g, src))
    cfg = json.loads(m["config"])
    edit(t, cfg)
    m["config"] = json.dumps(cfg)
    st.save(os.path.join(out, name + ".safetensors"), t, m)
PYEOF
check "missing config key" 2 "config has no key 'heads'" "$cli" golden "$tmp/no_heads.safetensors"
check "config value of the wrong type" 2 "config 'heads' must be an integer" "$cli" golden "$tmp/heads_str.safetensors"
check "heads not dividing d" 2 "is not divisible by heads" "$cli" golden "$tmp/heads_3.safetensors"
check "unknown enum value" 2 "config 'layout' must be one of batch_first|seq_first" "$cli" golden "$tmp/layout.safetensors"
check "spatial shapes not matching the tokens" 2 "input 'in/input' has shape" "$cli" golden "$tmp/shapes.safetensors"
check "zero-sized level" 2 "expected positive integers" "$cli" golden "$tmp/shapes0.safetensors"
check "missing input tensor" 2 "golden input 'in/ref' is missing" "$cli" golden "$tmp/noref.safetensors"
check "key padding mask of the wrong shape" 2 "input 'in/key_padding_mask' has shape" "$cli" golden "$tmp/kpm.safetensors"
check "non-numeric eps" 2 "config 'eps' must be a finite number" "$cli" golden "$tmp/eps.safetensors"
check "channels not divisible by groups" 2 "not divisible by 5 groups" "$cli" golden "$tmp/groups.safetensors"
check "weight of the wrong shape" 2 "attn.value_proj.weight" "$cli" golden "$tmp/weight.safetensors"
# a golden whose expected output was altered must fail (exit 1): the comparison is live
check "altered expected output fails" 1 "" "$cli" golden "$tmp/wrong_out.safetensors"
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
